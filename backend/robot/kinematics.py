"""Forward kinematics (vectorised DH) and the pinocchio model of arm + tool.

``fk`` and ``link_poses`` are plain numpy on batches of configurations; ``RobotModel``
wraps pinocchio built from :func:`backend.robot.urdf.urdf_string` for tool frames and
Jacobians.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from backend.core.arrays import F64

from .description import UR10E, RobotDescription
from .errors import RobotError, UnknownFrameError
from .tool import ToolCalibration, load_tool_calibration


def _as_batch(q: ArrayLike) -> F64:
    q = np.asarray(q, dtype=np.float64)
    if q.ndim == 1:
        q = q[None]
    if q.ndim != 2 or q.shape[1] != 6:
        raise RobotError(f"joint configurations must have shape (6,) or (N, 6), got {q.shape}")
    return q


def _dh_batch(theta: F64, d: float, a: float, alpha: float) -> F64:
    """Standard DH transforms (N, 4, 4) for joint angles (N,)."""
    c, s = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(alpha), np.sin(alpha)
    T = np.zeros((theta.shape[0], 4, 4))
    T[:, 0, 0], T[:, 0, 1], T[:, 0, 2], T[:, 0, 3] = c, -s * ca, s * sa, a * c
    T[:, 1, 0], T[:, 1, 1], T[:, 1, 2], T[:, 1, 3] = s, c * ca, -c * sa, a * s
    T[:, 2, 1], T[:, 2, 2], T[:, 2, 3] = sa, ca, d
    T[:, 3, 3] = 1.0
    return T


def fk(q: ArrayLike, robot: RobotDescription = UR10E) -> F64:
    """Flange poses from joint angles by the DH chain.

    Args:
        q: Joint angles (N, 6) or (6,) [rad].
        robot: Arm description.

    Returns:
        ``T_base_flange`` (N, 4, 4) (N = 1 for a single configuration).
    """
    qb = _as_batch(q)
    T = _dh_batch(qb[:, 0], robot.d[0], robot.a[0], robot.alpha[0])
    for i in range(1, 6):
        T = T @ _dh_batch(qb[:, i], robot.d[i], robot.a[i], robot.alpha[i])
    return T


def link_poses(q: ArrayLike, robot: RobotDescription = UR10E) -> F64:
    """Poses of the link frames ``L_0 … L_6`` (base … wrist_3_link) in the base frame.

    These are the frames :func:`backend.robot.description.collision_capsules` uses.

    Args:
        q: Joint angles (N, 6) or (6,) [rad].
        robot: Arm description.

    Returns:
        ``T_base_link`` (N, 7, 4, 4) in the order of ``robot.link_names``.
    """
    qb = _as_batch(q)
    n = qb.shape[0]
    out = np.empty((n, 7, 4, 4))
    out[:, 0] = np.eye(4)
    T_F = np.broadcast_to(np.eye(4), (n, 4, 4))  # DH frame F_{i-1}
    for i in range(6):
        # L_i = F_{i-1} · Tz(d_i) Rz(θ_i); F_i = L_i · Tx(a_i) Rx(α_i)
        Rz = _dh_batch(qb[:, i], robot.d[i], 0.0, 0.0)
        out[:, i + 1] = T_F @ Rz
        T_F = out[:, i + 1] @ robot.link_to_dh(i)
    return out


class RobotModel:
    """Pinocchio model of the arm with a tool: frame poses and Jacobians.

    Frames: every URDF link (``base``, ``shoulder_link`` …, ``flange``, ``tool``, ``ft``,
    ``tcp``, ``camera``, ``laser_0`` … ``laser_2``).

    Args:
        tool: Tool calibration or its name/path (see :func:`load_tool_calibration`).
        robot: Arm description.
    """

    def __init__(
        self, tool: ToolCalibration | str = "cw_probe", robot: RobotDescription = UR10E
    ) -> None:
        import pinocchio as pin

        from .urdf import urdf_string

        self.tool = tool if isinstance(tool, ToolCalibration) else load_tool_calibration(tool)
        self.robot = robot
        self._pin: Any = pin
        self.model = pin.buildModelFromXML(urdf_string(self.tool, robot=robot))
        self.data = self.model.createData()
        self._frame_ids = {
            f.name: i for i, f in enumerate(self.model.frames) if f.type == pin.FrameType.BODY
        }

    @property
    def frame_names(self) -> tuple[str, ...]:
        """Names accepted by :meth:`frame_pose` and :meth:`jacobian`."""
        return tuple(self._frame_ids)

    def _fid(self, frame: str) -> int:
        try:
            return self._frame_ids[frame]
        except KeyError:
            raise UnknownFrameError(
                f"unknown frame {frame!r}; known frames: {', '.join(self.frame_names)}",
                field="frame",
            ) from None

    def _q(self, q: ArrayLike) -> F64:
        qa = np.asarray(q, dtype=np.float64)
        if qa.shape != (6,):
            raise RobotError(f"q must have shape (6,), got {qa.shape}", field="q")
        return qa

    def frame_pose(self, q: ArrayLike, frame: str = "flange") -> F64:
        """Pose ``T_base_frame`` (4, 4) of a frame at joint angles ``q`` (6,) [rad]."""
        pin = self._pin
        fid = self._fid(frame)
        pin.framesForwardKinematics(self.model, self.data, self._q(q))
        return np.array(self.data.oMf[fid].homogeneous)

    def jacobian(self, q: ArrayLike, frame: str = "flange") -> F64:
        """Geometric Jacobian (6, 6) of a frame, ``[v; ω] = J q̇``.

        ``v`` is the velocity of the frame origin and ``ω`` the angular velocity, both in
        base-frame axes (pinocchio's LOCAL_WORLD_ALIGNED) [m/s, rad/s per rad/s].
        """
        pin = self._pin
        fid = self._fid(frame)
        qa = self._q(q)
        pin.computeJointJacobians(self.model, self.data, qa)
        pin.updateFramePlacements(self.model, self.data)
        return np.array(
            pin.getFrameJacobian(self.model, self.data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        )
