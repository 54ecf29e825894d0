"""Flange tool calibration: frames, probe, lasers and collision bodies, read from YAML.

The file is validated with pydantic (it comes from disk); the result is a frozen
:class:`ToolCalibration` of plain arrays. Poses are written ``{xyz: [m], rpy: [rad]}``
(URDF roll-pitch-yaw) relative to a ``parent`` frame (default ``flange``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from backend.core.arrays import F64
from backend.core.transforms import make_T, rpy_to_matrix

from .errors import ToolCalibrationError

TOOLS_DIR = Path(__file__).parent / "tools"
BUILTIN_TOOLS: tuple[str, ...] = ("cw_probe", "tap_tester")

Vec3 = tuple[float, float, float]
Positive = Annotated[float, Field(gt=0)]
ParentFrame = Literal["flange", "ft", "tcp", "camera", "laser_0", "laser_1", "laser_2"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class PoseModel(_Strict):
    xyz: Vec3
    rpy: Vec3 = (0.0, 0.0, 0.0)


class BodyModel(_Strict):
    name: str = Field(min_length=1)
    parent: ParentFrame = "flange"
    pose: PoseModel
    half_extents: tuple[Positive, Positive, Positive]
    rgba: tuple[float, float, float, float] = (0.6, 0.6, 0.65, 1.0)


class ProbeModel(_Strict):
    face_size: tuple[Positive, Positive]
    height: Positive
    mass: Positive
    stiffness: Positive
    damping: Annotated[float, Field(ge=0)]
    travel: Positive
    rest_offset: Annotated[float, Field(ge=0)]


class LaserSpecModel(_Strict):
    range: Positive
    range_tolerance: Positive
    accuracy: Positive


class ToolFileModel(_Strict):
    name: str = Field(min_length=1)
    description: str = ""
    mass: Positive
    com: Vec3
    ft: PoseModel
    tcp: PoseModel
    camera: PoseModel
    lasers: list[PoseModel] = Field(min_length=3, max_length=3)
    laser: LaserSpecModel
    probe: ProbeModel
    bodies: list[BodyModel] = Field(default_factory=list)

    @field_validator("bodies")
    @classmethod
    def _unique_names(cls, v: list[BodyModel]) -> list[BodyModel]:
        names = [b.name for b in v]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup or "probe_face" in names or "probe_body" in names:
            raise ValueError(
                f"body names must be unique and not 'probe_face'/'probe_body'; got {dup or names}"
            )
        return v


def _T(pose: PoseModel) -> F64:
    return make_T(rpy_to_matrix(pose.rpy), pose.xyz)


def _ro(a: F64) -> F64:
    a = np.array(a, dtype=np.float64)
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class ToolBox:
    """A box-shaped tool body.

    Attributes:
        name: Body name.
        T_flange_box: Box centre pose (4, 4) in the flange frame.
        half_extents: Half sizes (3,) along the box axes [m].
        rgba: Display colour.
    """

    name: str
    T_flange_box: F64
    half_extents: F64
    rgba: tuple[float, float, float, float] = (0.6, 0.6, 0.65, 1.0)


@dataclass(frozen=True, eq=False)
class ToolCalibration:
    """Calibrated geometry of one flange tool (all poses in the flange frame, SI units).

    Attributes:
        name: Tool name.
        T_flange_tcp: Probe contact centre (4, 4) at the nominal working compression;
            z along the probe axis, into the part.
        T_flange_camera: Camera optical frame (4, 4): z forward, x right, y down.
        T_flange_laser: Laser frames (3, 4, 4); each beam leaves the origin along +z.
        T_flange_ft: Force/torque sensor measuring frame (4, 4).
        mass: Mass of the rigid tool (everything but the sprung probe) [kg].
        com_flange: Its centre of mass (3,) in the flange frame [m].
        probe_face_size: Contact face width along tcp x and y (2,) [m].
        probe_height: Height of the sprung probe body along tcp z [m].
        probe_mass: Sprung mass [kg].
        probe_stiffness: Spring rate along tcp z [N/m].
        probe_damping: Spring damping [N·s/m].
        probe_travel: Compression travel from rest to the hard stop [m].
        probe_rest_offset: How far the uncompressed face stands beyond the tcp [m]; the
            nominal contact force is ``probe_stiffness · probe_rest_offset``.
        laser_range: Nominal laser distance [m]; laser_range_tolerance: half-width of the
            measuring window [m]; laser_accuracy: 1σ range noise [m].
        bodies: Rigid tool bodies (boxes), without the sprung probe.
        source: File the calibration was read from.
    """

    name: str
    T_flange_tcp: F64
    T_flange_camera: F64
    T_flange_laser: F64
    T_flange_ft: F64
    mass: float
    com_flange: F64
    probe_face_size: F64
    probe_height: float
    probe_mass: float
    probe_stiffness: float
    probe_damping: float
    probe_travel: float
    probe_rest_offset: float
    laser_range: float
    laser_range_tolerance: float
    laser_accuracy: float
    bodies: tuple[ToolBox, ...]
    source: Path

    @property
    def nominal_force(self) -> float:
        """Spring force [N] with the face at the tcp (compressed by ``probe_rest_offset``)."""
        return self.probe_stiffness * self.probe_rest_offset

    @property
    def frames(self) -> dict[str, F64]:
        """Named tool frames (4, 4) in the flange frame."""
        out = {"ft": self.T_flange_ft, "tcp": self.T_flange_tcp, "camera": self.T_flange_camera}
        for i, T in enumerate(self.T_flange_laser):
            out[f"laser_{i}"] = T
        return out

    def probe_box(self) -> ToolBox:
        """The sprung probe body above the face at nominal compression (face excluded)."""
        face_t = min(0.004, 0.25 * self.probe_height)
        hz = 0.5 * (self.probe_height - face_t)
        T = self.T_flange_tcp @ make_T(np.eye(3), [0.0, 0.0, -face_t - hz])
        hx, hy = 0.5 * self.probe_face_size
        return ToolBox("probe_body", _ro(T), _ro(np.array([hx, hy, hz])), (0.9, 0.75, 0.2, 1.0))

    def face_box(self) -> ToolBox:
        """The probe's contact face (thin box just behind the tcp) at nominal compression."""
        face_t = min(0.004, 0.25 * self.probe_height)
        T = self.T_flange_tcp @ make_T(np.eye(3), [0.0, 0.0, -0.5 * face_t])
        hx, hy = 0.5 * self.probe_face_size
        return ToolBox(
            "probe_face", _ro(T), _ro(np.array([hx, hy, 0.5 * face_t])), (0.2, 0.2, 0.2, 1.0)
        )


def tool_boxes(tool: ToolCalibration) -> list[ToolBox]:
    """Collision boxes of the tool for planning: rigid bodies plus the probe body.

    The probe's contact face is excluded (it is meant to touch the part).
    """
    return [*tool.bodies, tool.probe_box()]


def tool_calibration_path(name_or_path: str | Path) -> Path:
    """Path of a built-in tool (``cw_probe``, ``tap_tester``) or of a calibration file."""
    s = str(name_or_path)
    if s in BUILTIN_TOOLS:
        return TOOLS_DIR / f"{s}.yaml"
    p = Path(s)
    if not p.is_file():
        raise ToolCalibrationError(
            f"tool calibration {s!r} is neither a built-in tool ({', '.join(BUILTIN_TOOLS)}) "
            "nor an existing file",
            field="tool",
        )
    return p


def _format_loc(loc: tuple[int | str, ...]) -> str:
    return ".".join(str(x) for x in loc) or "<root>"


def load_tool_calibration(name_or_path: str | Path) -> ToolCalibration:
    """Read and validate a tool calibration file.

    Args:
        name_or_path: Built-in tool name (``cw_probe``, ``tap_tester``) or a YAML path.

    Raises:
        ToolCalibrationError: The file is missing, is not YAML, fails validation (the
            message and ``field`` name the offending entry) or is inconsistent (lasers that
            would not see the surface with the probe in contact).
    """
    path = tool_calibration_path(name_or_path)
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ToolCalibrationError(f"{path}: not valid YAML: {exc}") from exc
    try:
        m = ToolFileModel.model_validate(raw)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = _format_loc(tuple(err["loc"]))
        more = f" (and {exc.error_count() - 1} more)" if exc.error_count() > 1 else ""
        raise ToolCalibrationError(f"{path}: {loc}: {err['msg']}{more}", field=loc) from exc

    if m.probe.rest_offset > m.probe.travel:
        raise ToolCalibrationError(
            f"{path}: probe.rest_offset ({m.probe.rest_offset} m) must not exceed "
            f"probe.travel ({m.probe.travel} m)",
            field="probe.rest_offset",
        )
    frames: dict[str, F64] = {"flange": np.eye(4)}
    frames["ft"] = _T(m.ft)
    frames["tcp"] = _T(m.tcp)
    frames["camera"] = _T(m.camera)
    lasers = np.stack([_T(p) for p in m.lasers])
    for i, T in enumerate(lasers):
        frames[f"laser_{i}"] = T
    _check_lasers(path, lasers, frames["tcp"], m.laser)

    bodies = tuple(
        ToolBox(b.name, _ro(frames[b.parent] @ _T(b.pose)), _ro(np.array(b.half_extents)), b.rgba)
        for b in m.bodies
    )
    return ToolCalibration(
        name=m.name,
        T_flange_tcp=_ro(frames["tcp"]),
        T_flange_camera=_ro(frames["camera"]),
        T_flange_laser=_ro(lasers),
        T_flange_ft=_ro(frames["ft"]),
        mass=m.mass,
        com_flange=_ro(np.array(m.com)),
        probe_face_size=_ro(np.array(m.probe.face_size)),
        probe_height=m.probe.height,
        probe_mass=m.probe.mass,
        probe_stiffness=m.probe.stiffness,
        probe_damping=m.probe.damping,
        probe_travel=m.probe.travel,
        probe_rest_offset=m.probe.rest_offset,
        laser_range=m.laser.range,
        laser_range_tolerance=m.laser.range_tolerance,
        laser_accuracy=m.laser.accuracy,
        bodies=bodies,
        source=path,
    )


def _check_lasers(path: Path, lasers: F64, T_flange_tcp: F64, spec: LaserSpecModel) -> None:
    """Each beam must meet the contact plane (tcp xy-plane) inside the laser's window."""
    n = T_flange_tcp[:3, 2]
    o = T_flange_tcp[:3, 3]
    lo, hi = spec.range - spec.range_tolerance, spec.range + spec.range_tolerance
    for i, T in enumerate(lasers):
        d = T[:3, 2]
        denom = float(d @ n)
        if denom <= 1e-6:
            raise ToolCalibrationError(
                f"{path}: lasers.{i}: beam does not point toward the contact plane "
                "(its z axis must have a positive component along tcp z)",
                field=f"lasers.{i}.rpy",
            )
        t = float((o - T[:3, 3]) @ n) / denom
        if not lo <= t <= hi:
            raise ToolCalibrationError(
                f"{path}: lasers.{i}: with the probe in contact the surface is {t:.4f} m from "
                f"the laser; it must be within the measuring window [{lo:.4f}, {hi:.4f}] m",
                field=f"lasers.{i}.xyz",
            )
