"""The ``camera.json`` document model: intrinsics, poses and where the robot stood.

``camera.json`` is one of the three files of a capture (docs/capture-format.md): the colour
and depth images' size and intrinsics ``K`` [px], the depth scale [m per unit], the camera
pose in the robot base frame, and optionally the flange pose, the capture configuration and
the joint path the robot took to reach it (whose swept volume the planner knows is free).
Keys beyond these (scene, station, ...) are kept as metadata. Written by the simulator and
any driver, read by ``backend.perception.capture.parse_camera_json``.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator

from backend.robot import UR10E

PATH_RANGE_TOL = 1e-9
"""How far [rad] a row of ``joint_path_to_capture`` may lie outside the joint ranges."""
PATH_END_TOL = 1e-9
"""How far [rad] the path's last row may differ from ``joint_positions``."""


Matrix4 = list[list[float]]


class CameraDocument(BaseModel):
    """``camera.json`` (docs/capture-format.md); unknown keys are kept as metadata."""

    model_config = ConfigDict(extra="allow")

    width: int = Field(gt=0, le=16384)
    height: int = Field(gt=0, le=16384)
    K: list[list[float]]
    depth_scale: float = Field(gt=0, le=1.0, description="Metres per depth unit.")
    T_base_camera: Matrix4
    T_base_flange: Matrix4 | None = None
    joint_positions: list[float] | None = None
    scene: str | None = None
    station: int | None = None
    joint_path_to_capture: list[list[float]] | None = Field(
        None,
        description="Configurations [rad] the robot moved through, in order, to reach the "
        "capture configuration (a joint-space polyline, the last row is joint_positions); "
        "the volume the robot swept along it is known to be free.",
    )

    @field_validator("K")
    @classmethod
    def _check_K(cls, K: list[list[float]]) -> list[list[float]]:
        a = np.asarray(K, dtype=float)
        if a.shape != (3, 3) or not np.all(np.isfinite(a)):
            raise ValueError("must be a finite 3x3 matrix")
        if a[0, 0] <= 0 or a[1, 1] <= 0:
            raise ValueError(f"focal lengths fx, fy must be > 0 (got {a[0, 0]}, {a[1, 1]})")
        if not np.allclose(a[2], [0.0, 0.0, 1.0]) or abs(a[1, 0]) > 0:
            raise ValueError("must be upper triangular with last row [0, 0, 1]")
        return K

    @field_validator("T_base_camera", "T_base_flange")
    @classmethod
    def _check_rigid(cls, T: Matrix4 | None) -> Matrix4 | None:
        if T is None:
            return T
        a = np.asarray(T, dtype=float)
        if a.shape != (4, 4) or not np.all(np.isfinite(a)):
            raise ValueError("must be a finite 4x4 matrix")
        R = a[:3, :3]
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise ValueError("rotation part is not a proper rotation matrix")
        if not np.allclose(a[3], [0.0, 0.0, 0.0, 1.0]):
            raise ValueError("last row must be [0, 0, 0, 1]")
        return T

    @field_validator("joint_positions")
    @classmethod
    def _check_q(cls, q: list[float] | None) -> list[float] | None:
        if q is not None and (len(q) != 6 or not np.all(np.isfinite(q))):
            raise ValueError("must be 6 finite joint angles [rad]")
        return q

    @field_validator("joint_path_to_capture")
    @classmethod
    def _check_path(
        cls, path: list[list[float]] | None, info: ValidationInfo
    ) -> list[list[float]] | None:
        if path is None:
            return path
        rows = np.asarray(path, dtype=float) if all(len(r) == 6 for r in path) else None
        if rows is None or rows.ndim != 2 or rows.shape[0] < 1:
            raise ValueError("must be a list of one or more rows of 6 joint angles [rad]")
        if not np.all(np.isfinite(rows)):
            raise ValueError("must hold finite joint angles [rad]")
        lo, hi = UR10E.q_min - PATH_RANGE_TOL, UR10E.q_max + PATH_RANGE_TOL
        bad = np.argwhere((rows < lo) | (rows > hi))
        if len(bad):
            i, j = (int(v) for v in bad[0])
            raise ValueError(
                f"row {i}: {UR10E.joint_names[j]} = {rows[i, j]:.6g} rad lies outside its range "
                f"[{UR10E.q_min[j]:.6g}, {UR10E.q_max[j]:.6g}] rad"
            )
        q = info.data.get("joint_positions")
        if q is None:
            raise ValueError("needs joint_positions (its last row is the capture configuration)")
        if np.abs(rows[-1] - np.asarray(q)).max() > PATH_END_TOL:
            raise ValueError(
                f"last row {np.round(rows[-1], 6).tolist()} must equal joint_positions "
                f"{np.round(q, 6).tolist()} (to {PATH_END_TOL:g} rad)"
            )
        return path
