"""The gate set of a scan's C-scans: gates (start, width, threshold), calibration, checks.

Every map a scan directory holds is made with one :class:`GateSet`, recorded with the map
(``gates`` in each ``cscan_*.npz`` and ``gates.json``) so it can be re-applied to the stored
A-scans (the ``regate`` job) without rescanning. A gate left ``None`` is resolved from the
A-scans by the rule in its docstring; the recorded set is always the resolved one.

Amplitudes are in percent of full screen height (% FSH) at a gain: a raw envelope of 1.0
reads 100 % FSH at 0 dB, and the gain is set so the reference echo (the median back-wall
or front-wall echo over the scan, or a reference reflector's amplitude) reads
``reference_fsh`` (80 % FSH by default).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from backend.core.arrays import F64

from .errors import NdtError

GATE_NAMES = ("interface", "backwall", "defect", "thickness")


@dataclass(frozen=True)
class Gate:
    """One time gate.

    Attributes:
        start_s: Start [s]: after firing for the interface gate, after the front-wall echo
            (interface-triggered) for the others.
        width_s: Length [s], > 0.
        threshold: Detection threshold, ``None`` = the gate's largest peak. The interface
            gate's is a fraction of each A-scan's largest echo in the gate (first echo
            above it); the thickness gate's is in % FSH (first echo above it); the defect
            gate's is its alarm level in % FSH (indications); the back-wall gate has none.
    """

    start_s: float
    width_s: float
    threshold: float | None = None

    @property
    def end_s(self) -> float:
        """End of the gate [s], ``start_s + width_s``."""
        return self.start_s + self.width_s


RECORDED_KEYS = ("material", "velocity_m_s", "delay_path_m", "couplant_velocity_m_s")
"""Keys of ``gates.json`` that record the scan's setting, not a gate: the material is chosen
separately (``material=``), the rest follow from it and the probe."""


@dataclass(frozen=True)
class GateSet:
    """The gates and calibration of a scan's UT maps.

    Attributes:
        interface: Front-wall gate; auto: from ``search_start_s`` to the record end, first
            echo above half the gate's peak.
        backwall: Back-wall gate (peak; the ``backwall`` map); auto: ``guard_s`` after the
            front wall up to ``max_depth_s`` or 0.9 × the median front-wall time (before
            the first wedge reverberation), whichever is earlier.
        defect: Defect gate (peak; the ``amplitude`` map; its threshold is the level above
            which the map calls an indication); auto: ``guard_s`` after the front wall to
            ``guard_s`` before the median back wall, threshold half ``reference_fsh``.
        thickness: First-echo gate (the ``tof`` and ``thickness`` maps); auto: ``guard_s``
            after the front wall to ``guard_s`` past the median back wall, threshold half
            the median back-wall amplitude (40 % FSH with the default calibration).
        search_start_s: Start of the automatic interface gate [s] (skips the main bang).
        guard_s: Gap kept after the front wall and before the back wall [s].
        max_depth_s: Longest automatic back-wall gate [s].
        reference: The echo set to ``reference_fsh``: the median ``backwall`` or
            ``frontwall`` peak, or a ``reflector`` of ``reference_amplitude``.
        reference_fsh: Screen height of the reference echo [% FSH].
        reference_amplitude: Raw envelope amplitude of the reference echo (required for
            ``reflector``; recorded once resolved).
        gain_db: Gain [dB]; ``None``: set from the reference.
    """

    interface: Gate | None = None
    backwall: Gate | None = None
    defect: Gate | None = None
    thickness: Gate | None = None
    search_start_s: float = 2e-6
    guard_s: float = 0.6e-6
    max_depth_s: float = 12e-6
    reference: Literal["backwall", "frontwall", "reflector"] = "backwall"
    reference_fsh: float = 80.0
    reference_amplitude: float | None = None
    gain_db: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready document (``gates.json``)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, doc: dict[str, Any]) -> GateSet:
        """Read :meth:`to_dict`'s document (gates may be partial: missing = auto). A
        ``gates.json`` as a scan wrote it is accepted: its recorded-only keys
        (:data:`RECORDED_KEYS`: material, velocity, delay line) are ignored.

        Raises:
            NdtError: Unknown keys or malformed gates.
        """
        known = set(cls.__dataclass_fields__)
        doc = {k: v for k, v in doc.items() if k not in RECORDED_KEYS}
        extra = set(doc) - known
        if extra:
            raise NdtError(
                f"unknown gate-set keys {sorted(extra)}; allowed: {sorted(known)}", field="gates"
            )
        kw: dict[str, Any] = dict(doc)
        for name in GATE_NAMES:
            g = kw.get(name)
            if g is None:
                continue
            if not isinstance(g, dict) or not {"start_s", "width_s"} <= set(g) <= _GATE_KEYS:
                raise NdtError(
                    f"gate {name!r} must be {{start_s, width_s, threshold?}}, got {g!r}",
                    field=f"gates.{name}",
                )
            thr = g.get("threshold")
            kw[name] = Gate(
                _number(g["start_s"], f"{name}.start_s"),
                _number(g["width_s"], f"{name}.width_s"),
                None if thr is None else _number(thr, f"{name}.threshold"),
            )
        for key in ("search_start_s", "guard_s", "max_depth_s", "reference_fsh"):
            if key in kw:
                kw[key] = _number(kw[key], key)
        for key in ("reference_amplitude", "gain_db"):
            if kw.get(key) is not None:
                kw[key] = _number(kw[key], key)
        if kw.get("reference", "backwall") not in _REFERENCES:
            raise NdtError(
                f"reference must be one of {', '.join(_REFERENCES)}, got {kw['reference']!r}",
                field="gates.reference",
            )
        return cls(**kw)

    def with_gates(self, **gates: Gate | None) -> GateSet:
        """A copy with some gates replaced."""
        return replace(self, **gates)  # type: ignore[arg-type]


_GATE_KEYS = {"start_s", "width_s", "threshold"}
_REFERENCES = ("backwall", "frontwall", "reflector")


def _number(v: Any, name: str) -> float:
    """A finite float from a gate-set value, else an ``NdtError`` naming it."""
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise NdtError(f"gates.{name} must be a finite number, got {v!r}", field=f"gates.{name}")
    return float(v)


def gain_to_fsh(raw: ArrayLike, gain_db: float) -> F64:
    """Screen height [% FSH] of raw envelope amplitudes at ``gain_db``: 100·a·10^(g/20)."""
    out: F64 = np.asarray(raw, dtype=np.float64) * (100.0 * 10.0 ** (gain_db / 20.0))
    return out


def calibrated_gain_db(reference_amplitude: float, reference_fsh: float = 80.0) -> float:
    """Gain [dB] that shows a raw ``reference_amplitude`` at ``reference_fsh`` % FSH.

    Raises:
        NdtError: A non-positive or non-finite reference or screen height.
    """
    if not (math.isfinite(reference_amplitude) and reference_amplitude > 0.0):
        raise NdtError(
            f"reference amplitude must be a finite value > 0, got {reference_amplitude}",
            field="reference_amplitude",
        )
    if not 0.0 < reference_fsh <= 100.0:
        raise NdtError(
            f"reference_fsh must be in (0, 100] % FSH, got {reference_fsh}", field="reference_fsh"
        )
    return 20.0 * math.log10(reference_fsh / 100.0 / reference_amplitude)


def check_gate(
    name: str, g: Gate, *, record_s: float, trigger_s: float = 0.0, triggered: bool = True
) -> None:
    """Refuse a gate that is empty or lies (partly) outside the A-scan window.

    Args:
        name: Gate name (for the message).
        g: The gate.
        record_s: A-scan record length [s].
        trigger_s: Median front-wall time [s] (where triggered gates start from).
        triggered: The gate follows the front wall.

    Raises:
        NdtError: Naming the gate, its window and the allowed one.
    """
    base = trigger_s if triggered else 0.0
    lo, hi = base + g.start_s, base + g.end_s
    rel = "after the front wall" if triggered else "after firing"
    allowed = f"[{-base * 1e6:.2f}, {(record_s - base) * 1e6:.2f}] us {rel}"
    if not (math.isfinite(g.start_s) and math.isfinite(g.width_s)) or g.width_s <= 0.0:
        raise NdtError(
            f"gate {name!r} needs a finite start and a width > 0, got start "
            f"{g.start_s * 1e6:.3f} us, width {g.width_s * 1e6:.3f} us",
            field=f"gates.{name}",
        )
    if lo < 0.0 or hi > record_s + 1e-12:
        raise NdtError(
            f"gate {name!r} ({g.start_s * 1e6:.2f}-{g.end_s * 1e6:.2f} us {rel}) lies outside "
            f"the A-scan window; allowed {allowed} (record {record_s * 1e6:.2f} us"
            + (f", median front wall at {base * 1e6:.2f} us)" if triggered else ")"),
            field=f"gates.{name}",
        )
    if g.threshold is not None and not (math.isfinite(g.threshold) and g.threshold > 0.0):
        raise NdtError(
            f"gate {name!r} threshold must be > 0 (or null for peak), got {g.threshold}",
            field=f"gates.{name}.threshold",
        )
