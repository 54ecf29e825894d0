"""Fixed display scales of the NDT maps: one colour range and unit per quantity.

Every view of a map — the C-scan PNGs, the twin's vertex colours, the operator page's
colour bar and the report — colours a quantity on the same fixed range, so one colour
means one value across scans (a per-scan percentile range would not). The range is the
default of :data:`SCALES`; a user sets another with ``scale_for(kind, vmin=..., vmax=...)``
(``scales`` of ``write_scan_dir`` / the ``regate`` job), which is recorded with the map.

| kind | quantity | file unit | shown as | default range |
| --- | --- | --- | --- | --- |
| amplitude | defect-gate peak | % FSH | % FSH | 0–100 |
| backwall | back-wall peak | % FSH | % FSH | 0–100 |
| thickness | depth of the first echo (remaining wall) | m | mm | 0–15 |
| tof | first echo after the front wall | s | µs | 0–12 |
| offset | probe–surface couplant film | m | mm | 0–1.5 |
| friction | μ = F_t/F_n, a dimensionless coefficient | 1 | μ (-) | 0–0.5 |
| friction_relative | μ / its raster line's median | 1 | - | 0.5–1.5 |
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike

from .errors import NdtError


@dataclass(frozen=True)
class Scale:
    """How a quantity is shown.

    Attributes:
        kind: Map kind.
        title: Plot title.
        unit: Unit of the values in the files.
        display_unit: Unit shown on axes and colour bars.
        factor: File value × factor = shown value.
        vmin: Shown value of the first colour (display units).
        vmax: Shown value of the last colour (display units), > vmin.
    """

    kind: str
    title: str
    unit: str
    display_unit: str
    factor: float
    vmin: float
    vmax: float

    @property
    def range_si(self) -> tuple[float, float]:
        """(vmin, vmax) in file units."""
        return self.vmin / self.factor, self.vmax / self.factor


SCALES: dict[str, Scale] = {
    s.kind: s
    for s in (
        Scale("amplitude", "UT defect-gate amplitude", "%FSH", "% FSH", 1.0, 0.0, 100.0),
        Scale("backwall", "UT back-wall amplitude", "%FSH", "% FSH", 1.0, 0.0, 100.0),
        Scale("thickness", "UT remaining thickness (first echo)", "m", "mm", 1e3, 0.0, 15.0),
        Scale("tof", "UT first-echo time after front wall", "s", "us", 1e6, 0.0, 12.0),
        Scale("offset", "probe-surface offset", "m", "mm", 1e3, 0.0, 1.5),
        Scale("friction", "friction coefficient mu (dimensionless)", "1", "mu (-)", 1.0, 0.0, 0.5),
        Scale("friction_relative", "friction / its line's median", "1", "(-)", 1.0, 0.5, 1.5),
    )
}


def scale_for(kind: str, *, vmin: float | None = None, vmax: float | None = None) -> Scale:
    """The display scale of a map kind, optionally with a user range (display units).

    Raises:
        NdtError: An unknown kind or an empty range.
    """
    s = SCALES.get(kind.removeprefix("cscan_"))
    if s is None:
        raise NdtError(f"no display scale for map {kind!r}; known: {sorted(SCALES)}", field="kind")
    s = replace(
        s,
        vmin=s.vmin if vmin is None else float(vmin),
        vmax=s.vmax if vmax is None else float(vmax),
    )
    if not s.vmax > s.vmin:
        raise NdtError(
            f"scale of {kind!r}: vmax ({s.vmax}) must be > vmin ({s.vmin})", field=f"scales.{kind}"
        )
    return s


def colour_range(kind: str, values: ArrayLike) -> tuple[float, float]:
    """The colour range [SI units] of a map or layer of ``kind``: its fixed scale in
    :data:`SCALES`; a kind without one spans the 1st–99th percentile of the finite values
    (0–1 when there are none)."""
    if kind in SCALES:
        return SCALES[kind].range_si
    v = np.asarray(values, dtype=np.float64)
    fin = v[np.isfinite(v)]
    if not fin.size:
        return 0.0, 1.0
    return float(np.percentile(fin, 1)), float(np.percentile(fin, 99))
