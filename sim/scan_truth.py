"""Ground truth of a scan in the simulated cell: the probe contact and the acceptance numbers.

What only the simulator knows, for tests, benchmarks and examples to compare a scan with:
:class:`ContactTruth` (the true probe contact, ``SimCell.contact()``), :class:`TruthLog`
(that contact after every control period), :func:`roi_true_surface` (the true surface
the operator's ROI selects) and :func:`truth_metrics` (contact held, force, normal error
and ROI coverage of a run).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from backend.core.transforms import transform_points
from backend.hardware import RobotState

if TYPE_CHECKING:
    from .cell import SimCell

from backend.core.arrays import F64


@dataclass(frozen=True)
class ContactTruth:
    """Ground truth of the probe contact after the last control period (base frame).

    Attributes:
        in_contact: The face touches the part.
        normal_force_n: Normal force [N].
        point_base: Centre of pressure (3,) [m]; NaN when not in contact.
        normal_base: Outward surface normal (3,) there; NaN when not in contact.
        compression_m: Spring compression [m] (≤ 0: free).
    """

    in_contact: bool
    normal_force_n: float
    point_base: F64
    normal_base: F64
    compression_m: float


class TruthLog:
    """Ground-truth contact after every control period (a ``SimRobot`` sync callback).

    Attributes:
        in_contact: Per period, the face touches the part.
        normal_force_n: Per period, the true normal force [N].
    """

    def __init__(self, cell: SimCell) -> None:
        self._pc = cell.physics
        self.in_contact: list[bool] = []
        self.normal_force_n: list[float] = []
        cell.sim_robot.add_sync_callback(self._on_sync)

    def _on_sync(self, state: RobotState) -> None:
        cs = self._pc.contact_state(collisions=False)
        self.in_contact.append(bool(cs.in_contact))
        self.normal_force_n.append(float(cs.normal_force_n))


def roi_true_surface(cell: SimCell, capture: Any, polygon_px: F64, stride_px: int = 3) -> F64:
    """The true part surface (M, 3) [m, base frame] the operator's ROI polygon selects.

    Every ``stride_px``-th pixel inside the polygon is cast from the capture's camera onto
    the true scene; hits on the part are kept (what the operator saw and selected).

    Args:
        cell: The cell at the capture's station.
        capture: The ``sim.capture.Capture`` the ROI was drawn on (``K``, ``depth_m``,
            ``T_base_camera``).
        polygon_px: ROI polygon (P, 2) [px].
        stride_px: Pixel stride of the sampling.
    """
    from backend.perception import Roi

    K = np.asarray(capture.K, dtype=np.float64)
    H, W = capture.depth_m.shape
    mask = Roi((np.asarray(polygon_px, dtype=np.float64),)).mask(W, H)
    vi, ui = np.nonzero(mask[::stride_px, ::stride_px])
    u, v = ui * stride_px + 0.5, vi * stride_px + 0.5
    rays_cam = np.column_stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones(len(u))])
    rays_cam /= np.linalg.norm(rays_cam, axis=1, keepdims=True)
    T_cell_cam = cell.world.T_cell_base[cell.station] @ np.asarray(capture.T_base_camera)
    d = rays_cam @ T_cell_cam[:3, :3].T
    o = np.broadcast_to(T_cell_cam[:3, 3], d.shape)
    hits = cell.world.cast(np.ascontiguousarray(o), np.ascontiguousarray(d))
    ok = (hits.geometry == 0) & np.isfinite(hits.t)
    p_cell = o[ok] + hits.t[ok, None] * d[ok]
    return transform_points(cell.world.T_base_cell(cell.station), p_cell)


def truth_metrics(
    cell: SimCell,
    telemetry: dict[str, Any],
    truth: TruthLog,
    roi_surface_base: F64 | None = None,
) -> dict[str, float]:
    """Acceptance numbers of a scan against the simulated ground truth.

    Args:
        cell: The cell the scan ran in.
        telemetry: ``Recorder.telemetry()`` of the run (rows aligned with ``truth``).
        truth: The ground-truth log recorded during the run.
        roi_surface_base: True surface points (M, 3) of the planned ROI, for coverage.

    Returns:
        ``contact_held_fraction`` (of the scan path length, true contact at both ends of
        each step), ``force_true_mean_n``/``force_true_std_n`` and ``force_ft_mean_n``/
        ``force_ft_std_n`` over the scan stage, ``normal_error_true_deg_p95``/``_max``
        (tool z against the true normal at the tcp), ``roi_covered_fraction`` (ROI
        surface within half the probe face of the contact path) and
        ``path_length_m``.
    """
    scan = np.asarray(telemetry["stage"]) == 3
    n = len(scan)
    ic = np.asarray(truth.in_contact[-n:], dtype=bool)
    fn = np.asarray(truth.normal_force_n[-n:], dtype=np.float64)
    T = np.asarray(telemetry["T_base_tcp"])
    p = T[scan, :3, 3]
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    c = ic[scan]
    both = c[1:] & c[:-1]
    # Steps between scan rows of different stages (a transfer) are not path.
    idx = np.flatnonzero(scan)
    contiguous = np.diff(idx) == 1
    total = float(seg[contiguous].sum())
    held = float(seg[contiguous & both].sum())
    z = T[scan, :3, 2]
    nt = cell.true_normals_base(p)
    err = np.degrees(np.arccos(np.clip(-(z * nt).sum(axis=1), -1.0, 1.0)))
    f_ft = -np.asarray(telemetry["wrench"])[scan, 2]
    out = {
        "path_length_m": total,
        "contact_held_fraction": held / total if total > 0 else float("nan"),
        "force_true_mean_n": float(fn[scan].mean()),
        "force_true_std_n": float(fn[scan].std()),
        "force_ft_mean_n": float(f_ft.mean()),
        "force_ft_std_n": float(f_ft.std()),
        "normal_error_true_deg_p95": float(np.percentile(err, 95)),
        "normal_error_true_deg_max": float(err.max()),
    }
    if roi_surface_base is not None and len(roi_surface_base):
        from scipy.spatial import cKDTree

        path = p[c]
        d, _ = cKDTree(path).query(roi_surface_base)
        half = 0.5 * float(min(cell.tool.probe_face_size))
        out["roi_covered_fraction"] = float((d <= half).mean())
        out["roi_points"] = float(len(roi_surface_base))
    return out


__all__ = ["ContactTruth", "TruthLog", "roi_true_surface", "truth_metrics"]
