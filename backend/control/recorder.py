"""Recording of a scan at the control rate, and the A-scans fired along it."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F64
from backend.hardware import AScan, LaserReading, RobotState

STAGES: tuple[str, ...] = ("approach", "couple", "settle", "scan", "transfer", "retract")
"""Stage codes stored in ``telemetry['stage']`` (index into this tuple)."""


@dataclass
class Recorder:
    """Collects one row per control period and one entry per A-scan.

    Rows: t (s), q (6), T_base_tcp (4×4), wrench (6, tcp frame), laser points (3×3, base
    frame, NaN without return), contact flag, current waypoint index, stage code, the
    commanded twist (6, base frame), and the controller's own compute time per loop (s).
    """

    rows: dict[str, list[Any]] = field(
        default_factory=lambda: {
            k: []
            for k in (
                "t",
                "q",
                "T_base_tcp",
                "wrench",
                "laser_points",
                "contact",
                "waypoint",
                "stage",
                "twist",
                "loop_compute_s",
            )
        }
    )
    ascans: list[F64] = field(default_factory=list)
    ascan_pose: list[F64] = field(default_factory=list)
    ascan_t: list[float] = field(default_factory=list)
    ascan_waypoint: list[int] = field(default_factory=list)
    ascan_segment: list[int] = field(default_factory=list)
    sample_rate_hz: float = float("nan")
    frequency_hz: float = float("nan")
    t_offset_s: float = 0.0
    """Added to every recorded time [s]: a resumed scan's cell starts its clock at zero, its
    rows follow the interrupted attempt's."""

    def add(
        self,
        state: RobotState,
        laser: LaserReading | None,
        *,
        contact: bool,
        waypoint: int,
        stage: str,
        twist: F64,
        compute_s: float,
    ) -> None:
        """Record one control period."""
        r = self.rows
        T = state.T_base_tcp
        if laser is None:
            pts = np.full((3, 3), np.nan)
        else:
            pts = laser.points_tcp @ T[:3, :3].T + T[:3, 3]
        r["t"].append(state.t_s + self.t_offset_s)
        r["q"].append(state.q)
        r["T_base_tcp"].append(T)
        r["wrench"].append(state.wrench_tcp)
        r["laser_points"].append(pts)
        r["contact"].append(contact)
        r["waypoint"].append(waypoint)
        r["stage"].append(STAGES.index(stage))
        r["twist"].append(twist)
        r["loop_compute_s"].append(compute_s)

    def add_ascan(self, scan: AScan, *, t_s: float, waypoint: int, segment: int) -> None:
        """Record one A-scan with its pose."""
        self.ascans.append(np.asarray(scan.samples, dtype=np.float32))
        self.ascan_pose.append(np.asarray(scan.T_base_tcp, dtype=np.float64))
        self.ascan_t.append(t_s + self.t_offset_s)
        self.ascan_waypoint.append(waypoint)
        self.ascan_segment.append(segment)
        self.sample_rate_hz = float(scan.sample_rate_hz)
        self.frequency_hz = float(scan.frequency_hz)

    def __len__(self) -> int:
        return len(self.rows["t"])

    def extend(self, telemetry: dict[str, NDArray[Any]], ascans: dict[str, NDArray[Any]]) -> None:
        """Append rows and A-scans recorded before (arrays as :meth:`telemetry` and
        :meth:`ascan_arrays` give them; times are taken as they are, without the offset)."""
        n = len(telemetry["t"])
        for k, rows in self.rows.items():
            rows.extend(list(np.asarray(telemetry[k])[:n]))
        m = len(ascans.get("t", ()))
        if m == 0:
            return
        samples = np.asarray(ascans["samples"], dtype=np.float32)
        self.ascans.extend(list(samples))
        self.ascan_pose.extend(list(np.asarray(ascans["T_base_tcp"], dtype=np.float64)))
        self.ascan_t.extend(float(t) for t in ascans["t"])
        self.ascan_waypoint.extend(int(w) for w in ascans["waypoint"])
        self.ascan_segment.extend(int(g) for g in ascans["segment"])
        self.sample_rate_hz = float(ascans["sample_rate_hz"])
        self.frequency_hz = float(ascans["frequency_hz"])

    def since(
        self, row: int, ascan: int
    ) -> tuple[dict[str, NDArray[Any]], dict[str, NDArray[Any]]]:
        """Telemetry arrays of the rows from ``row`` on and A-scan arrays from ``ascan`` on."""
        tel = {k: v[row:] for k, v in self.telemetry().items()}
        asc = self.ascan_arrays()
        out = {
            k: (v[ascan:] if k not in ("sample_rate_hz", "frequency_hz") else v)
            for k, v in asc.items()
        }
        return tel, out

    def telemetry(self) -> dict[str, NDArray[Any]]:
        """Arrays: t (N,), q (N, 6), T_base_tcp (N, 4, 4), wrench (N, 6), laser_points
        (N, 3, 3), contact (N,) bool, waypoint (N,) int, stage (N,) int, twist (N, 6),
        loop_compute_s (N,)."""
        r = self.rows
        n = len(self)
        shapes = {
            "q": (6,),
            "T_base_tcp": (4, 4),
            "wrench": (6,),
            "laser_points": (3, 3),
            "twist": (6,),
        }
        out: dict[str, NDArray[Any]] = {}
        for k, v in r.items():
            if k in shapes:
                out[k] = np.asarray(v, dtype=np.float64).reshape((n, *shapes[k]))
            elif k == "contact":
                out[k] = np.asarray(v, dtype=bool).reshape(n)
            elif k in ("waypoint", "stage"):
                out[k] = np.asarray(v, dtype=np.int64).reshape(n)
            else:
                out[k] = np.asarray(v, dtype=np.float64).reshape(n)
        return out

    def ascan_arrays(self) -> dict[str, NDArray[Any]]:
        """samples (M, S) float32, T_base_tcp (M, 4, 4), t (M,), waypoint (M,), segment (M,)."""
        m = len(self.ascans)
        s = self.ascans[0].shape[0] if m else 0
        return {
            "samples": np.asarray(self.ascans, dtype=np.float32).reshape(m, s),
            "T_base_tcp": np.asarray(self.ascan_pose, dtype=np.float64).reshape(m, 4, 4),
            "t": np.asarray(self.ascan_t, dtype=np.float64),
            "waypoint": np.asarray(self.ascan_waypoint, dtype=np.int64),
            "segment": np.asarray(self.ascan_segment, dtype=np.int64),
            "sample_rate_hz": np.asarray(self.sample_rate_hz),
            "frequency_hz": np.asarray(self.frequency_hz),
        }
