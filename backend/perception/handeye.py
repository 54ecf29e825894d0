"""Hand-eye calibration of the tool camera ("eye in hand") from views of a code board.

A *target* is a rigid set of QR codes of known layout: each code's four outer corners
(TL, TR, BR, BL, as :func:`decode_markers` reports them) in the target's frame. In each
view the robot's flange pose ``T_base_flange_k`` comes from forward kinematics and the
target's pose ``T_camera_target_k`` from PnP on every code found (decoded, corner-refined).
With the target fixed in the base frame, ``T_base_flange_k · X · T_camera_target_k`` is
the same for every view; ``cv2.calibrateHandEye`` solves that AX = XB problem for
``X = T_flange_camera`` (Tsai, Park, Daniilidis), and a joint least-squares refinement of
``X`` and ``T_base_target`` on the reprojection error of every corner follows.

:func:`write_tool_calibration` writes a tool calibration file (the schema of
``backend/robot/tools/*.yaml``) with new mounts, atomically, after validating it.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from numpy.typing import NDArray

from backend.core.arrays import F64
from backend.core.errors import InvalidInputError
from backend.core.transforms import invert_T, make_T, matrix_to_rpy, so3_exp, so3_log
from backend.robot import ToolCalibrationError, load_tool_calibration, tool_calibration_path

from .errors import PerceptionError
from .markers import decode_markers

Method = Literal["tsai", "park", "daniilidis"]
METHODS: tuple[Method, ...] = ("tsai", "park", "daniilidis")
MIN_VIEWS = 3
MIN_ROTATION_DEG = 5.0
"""Two view pairs must each turn the flange by at least this much [deg] ..."""
MIN_AXIS_SPREAD_DEG = 10.0
"""... about axes at least this far apart [deg]; else X's rotation is not determined."""


class CalibrationError(PerceptionError, InvalidInputError):
    """A calibration cannot be computed from its input (``field`` names what is wrong)."""


@dataclass(frozen=True)
class HandEyeView:
    """One view of the target.

    Attributes:
        name: Name of the view (a capture directory, an index) used in messages.
        T_base_flange: Flange pose (4, 4) in the robot base frame (forward kinematics).
        image: Colour (H, W, 3) or grey (H, W) uint8 image.
        K: Camera matrix (3, 3) [px] (pinhole; undistorted image).
    """

    name: str
    T_base_flange: F64
    image: NDArray[np.uint8]
    K: F64


@dataclass(frozen=True)
class TargetPose:
    """The target seen in one view.

    Attributes:
        T_camera_target: Target pose (4, 4) in the optical camera frame.
        corners_px: Detected corners (M, 2) [px] of the codes used.
        points_target: The same corners (M, 3) in the target frame [m].
        rms_px: PnP reprojection RMS [px].
    """

    T_camera_target: F64
    corners_px: F64
    points_target: F64
    rms_px: float


@dataclass(frozen=True)
class HandEyeResult:
    """A hand-eye solution.

    Attributes:
        T_flange_camera: The camera's optical frame (4, 4) on the flange.
        T_base_target: The target's pose (4, 4) in the base frame, solved with it.
        method: ``"refined"`` or the ``cv2.calibrateHandEye`` method it came from.
        residuals: Per method (and ``"refined"``): ``(rotation [deg], translation [m])``
            RMS spread of ``T_base_flange · X · T_camera_target`` over the views.
        reprojection_rms_px: Corner reprojection RMS [px] of the refined solution.
    """

    T_flange_camera: F64
    T_base_target: F64
    method: str
    residuals: dict[str, tuple[float, float]]
    reprojection_rms_px: float


def target_pose(
    image: NDArray[np.uint8], K: F64, target: Mapping[str, F64], *, view: str = "view"
) -> TargetPose:
    """Pose of the target in one image from every one of its codes found there.

    Args:
        image: Colour (H, W, 3) or grey (H, W) uint8 image.
        K: Camera matrix (3, 3) [px].
        target: Code payload → its corners (4, 3) in the target frame [m].
        view: Name of the view for messages.

    Raises:
        CalibrationError: No code of the target is found in the image.
    """
    import cv2

    found = [m for m in decode_markers(image) if m.payload in target]
    if not found:
        raise CalibrationError(
            f"{view}: none of the target's {len(target)} codes was found in the image",
            field="views",
        )
    uv = np.concatenate([m.corners_px for m in found]).astype(np.float64)
    P = np.concatenate([np.asarray(target[m.payload], dtype=np.float64) for m in found])
    Km = np.asarray(K, dtype=np.float64)
    ok, rvec, tvec = cv2.solvePnP(P, uv, Km, None, flags=cv2.SOLVEPNP_SQPNP)
    if not ok:
        raise CalibrationError(f"{view}: the target's pose could not be solved", field="views")
    rvec, tvec = cv2.solvePnPRefineLM(P, uv, Km, None, rvec, tvec)
    T = make_T(cv2.Rodrigues(rvec)[0], tvec.ravel())
    proj = cv2.projectPoints(P, rvec, tvec, Km, None)[0].reshape(-1, 2)
    rms = float(np.sqrt(np.mean(np.sum((proj - uv) ** 2, axis=1))))
    return TargetPose(T, uv, P, rms)


def check_motion(T_base_flange: F64, names: Sequence[str] | None = None) -> None:
    """Raise unless the views are enough, and turned enough, to determine the mount.

    Args:
        T_base_flange: Flange poses (N, 4, 4).
        names: View names for messages.

    Raises:
        CalibrationError: Fewer than :data:`MIN_VIEWS` views, or no two relative motions
            turning by ≥ :data:`MIN_ROTATION_DEG` about axes ≥ :data:`MIN_AXIS_SPREAD_DEG` apart.
    """
    T = np.asarray(T_base_flange, dtype=np.float64)
    if len(T) < MIN_VIEWS:
        raise CalibrationError(
            f"hand-eye calibration needs at least {MIN_VIEWS} views; got {len(T)}", field="views"
        )
    w = np.array([so3_log(T[i, :3, :3].T @ T[j, :3, :3]) for i in range(len(T)) for j in range(i)])
    big = w[np.linalg.norm(w, axis=1) >= np.radians(MIN_ROTATION_DEG)]
    axes = big / np.linalg.norm(big, axis=1, keepdims=True) if len(big) else big
    spread = np.abs(np.cross(axes[:, None], axes[None])).max(initial=0.0) if len(big) else 0.0
    if spread < np.sin(np.radians(MIN_AXIS_SPREAD_DEG)):
        largest = float(np.degrees(np.linalg.norm(w, axis=1).max(initial=0.0)))
        which = f" ({', '.join(names)})" if names else ""
        raise CalibrationError(
            f"degenerate views{which}: the flange must turn by at least {MIN_ROTATION_DEG:g}° "
            f"between views about at least two axes {MIN_AXIS_SPREAD_DEG:g}° apart "
            f"(largest turn between two views: {largest:.2f}°)",
            field="views",
        )


def _spread(T_base_flange: F64, X: F64, T_camera_target: F64) -> tuple[F64, tuple[float, float]]:
    """Mean ``T_base_target`` and the RMS rotation [deg] / translation [m] spread about it."""
    Tb = T_base_flange @ X[None] @ T_camera_target
    t_mean = Tb[:, :3, 3].mean(axis=0)
    R0 = Tb[0, :3, :3]
    w_mean = np.mean([so3_log(R0.T @ R) for R in Tb[:, :3, :3]], axis=0)
    R_mean = R0 @ so3_exp(w_mean)
    rot = [np.degrees(np.linalg.norm(so3_log(R_mean.T @ R))) for R in Tb[:, :3, :3]]
    dt = np.linalg.norm(Tb[:, :3, 3] - t_mean, axis=1)
    return make_T(R_mean, t_mean), (
        float(np.sqrt(np.mean(np.square(rot)))),
        float(np.sqrt(np.mean(dt**2))),
    )


def _cv_method(method: Method) -> int:
    import cv2

    return {
        "tsai": cv2.CALIB_HAND_EYE_TSAI,
        "park": cv2.CALIB_HAND_EYE_PARK,
        "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
    }[method]


def solve_hand_eye(
    T_base_flange: F64,
    poses: Sequence[TargetPose],
    K: F64,
    *,
    methods: Sequence[Method] = METHODS,
    refine: bool = True,
) -> HandEyeResult:
    """``T_flange_camera`` from flange poses and the target's pose in each view.

    Args:
        T_base_flange: Flange poses (N, 4, 4).
        poses: The target in each view (N), from :func:`target_pose`.
        K: Camera matrix (3, 3) [px] (for the refinement's reprojection).
        methods: ``cv2.calibrateHandEye`` methods to try; the one with the smallest
            rotation spread starts the refinement.
        refine: Refine X and ``T_base_target`` jointly on every corner's reprojection.
    """
    import cv2

    Tf = np.asarray(T_base_flange, dtype=np.float64)
    Tc = np.stack([p.T_camera_target for p in poses])
    residuals: dict[str, tuple[float, float]] = {}
    best: tuple[float, str, F64, F64] | None = None
    for m in methods:
        R, t = cv2.calibrateHandEye(
            list(Tf[:, :3, :3]), list(Tf[:, :3, 3]), list(Tc[:, :3, :3]), list(Tc[:, :3, 3]),
            method=_cv_method(m),
        )  # fmt: skip
        X = make_T(R, np.ravel(t))
        T_bt, res = _spread(Tf, X, Tc)
        residuals[m] = res
        score = res[0] + np.degrees(res[1] / 0.5)  # 1 mm ≈ 0.11° at the 0.5 m stand-off
        if best is None or score < best[0]:
            best = (score, m, X, T_bt)
    assert best is not None
    _, method, X, T_bt = best
    if refine:
        X, T_bt = _refine(Tf, poses, np.asarray(K, dtype=np.float64), X, T_bt)
        residuals["refined"] = _spread(Tf, X, Tc)[1]
        method = "refined"
    rms = _reprojection_rms(Tf, poses, np.asarray(K, dtype=np.float64), X, T_bt)
    return HandEyeResult(X, T_bt, method, residuals, rms)


def _project(Tf: F64, X: F64, T_bt: F64, p: TargetPose, K: F64) -> F64:
    T_ct = invert_T(Tf @ X) @ T_bt
    P = p.points_target @ T_ct[:3, :3].T + T_ct[:3, 3]
    uvw = P @ K.T
    return uvw[:, :2] / uvw[:, 2:3]


def _reprojection_rms(Tf: F64, poses: Sequence[TargetPose], K: F64, X: F64, T_bt: F64) -> float:
    err = [_project(Tf[k], X, T_bt, p, K) - p.corners_px for k, p in enumerate(poses)]
    return float(np.sqrt(np.mean(np.sum(np.concatenate(err) ** 2, axis=1))))


def _refine(Tf: F64, poses: Sequence[TargetPose], K: F64, X0: F64, T_bt0: F64) -> tuple[F64, F64]:
    from scipy.optimize import least_squares

    def unpack(x: F64) -> tuple[F64, F64]:
        X = X0 @ make_T(so3_exp(x[0:3]), x[3:6])
        T_bt = T_bt0 @ make_T(so3_exp(x[6:9]), x[9:12])
        return X, T_bt

    def fun(x: F64) -> F64:
        X, T_bt = unpack(x)
        return np.concatenate(
            [(_project(Tf[k], X, T_bt, p, K) - p.corners_px).ravel() for k, p in enumerate(poses)]
        )

    sol = least_squares(fun, np.zeros(12), method="lm")
    return unpack(sol.x)


def calibrate_hand_eye(
    views: Sequence[HandEyeView],
    target: Mapping[str, F64],
    *,
    methods: Sequence[Method] = METHODS,
    refine: bool = True,
) -> HandEyeResult:
    """Hand-eye calibration from views of a target (see the module).

    Raises:
        CalibrationError: Too few views, degenerate motion, or a view without the target
            (the message names the view).
    """
    if not target:
        raise CalibrationError("the target has no codes", field="target")
    names = [v.name for v in views]
    Tf: F64 = np.zeros((0, 4, 4))
    if views:
        Tf = np.stack([np.asarray(v.T_base_flange, dtype=np.float64) for v in views])
    check_motion(Tf, names)
    poses = [target_pose(v.image, v.K, target, view=v.name) for v in views]
    return solve_hand_eye(Tf, poses, views[0].K, methods=methods, refine=refine)


def _pose_entry(T: F64) -> dict[str, list[float]]:
    T = np.asarray(T, dtype=np.float64)
    return {
        "xyz": [float(v) for v in T[:3, 3]],
        "rpy": [float(v) for v in matrix_to_rpy(T[:3, :3])],
    }


def write_tool_calibration(
    nominal: str | Path,
    out: str | Path,
    *,
    T_flange_camera: F64 | None = None,
    T_flange_laser: F64 | None = None,
    T_flange_tcp: F64 | None = None,
    note: str = "",
) -> Path:
    """Write a tool calibration file: ``nominal``'s with the given mounts replaced.

    The file is validated (:func:`backend.robot.load_tool_calibration`) before it
    replaces ``out`` atomically; on any error nothing is written.

    Args:
        nominal: Built-in tool name or calibration file the other entries come from.
        out: File to write.
        T_flange_camera: New camera optical frame (4, 4) on the flange.
        T_flange_laser: New laser frames (3, 4, 4) on the flange (beam along +z).
        T_flange_tcp: New tool centre point (4, 4) on the flange.
        note: A comment line written at the top of the file (what measured it).

    Raises:
        CalibrationError: The new file would not be a valid tool calibration.
    """
    src = tool_calibration_path(nominal)
    raw: dict[str, Any] = yaml.safe_load(src.read_text())
    if T_flange_camera is not None:
        raw["camera"] = _pose_entry(T_flange_camera)
    if T_flange_tcp is not None:
        raw["tcp"] = _pose_entry(T_flange_tcp)
    if T_flange_laser is not None:
        raw["lasers"] = [_pose_entry(T) for T in np.asarray(T_flange_laser, dtype=np.float64)]
    head = f"# Tool calibration {raw.get('name', '')} from {src.name}.\n"
    head += "".join(f"# {line}\n" for line in note.splitlines())
    out_p = Path(out)
    out_p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out_p.name}.", suffix=".tmp", dir=out_p.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(head + yaml.safe_dump(raw, sort_keys=False, default_flow_style=None))
        try:
            load_tool_calibration(tmp)
        except ToolCalibrationError as exc:
            raise CalibrationError(
                f"the calibrated tool would not be valid: {exc.message}", field="tool"
            ) from exc
        os.replace(tmp, out_p)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out_p


__all__ = [
    "METHODS",
    "MIN_ROTATION_DEG",
    "MIN_VIEWS",
    "CalibrationError",
    "HandEyeResult",
    "HandEyeView",
    "TargetPose",
    "calibrate_hand_eye",
    "check_motion",
    "solve_hand_eye",
    "target_pose",
    "write_tool_calibration",
]
