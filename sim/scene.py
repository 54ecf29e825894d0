"""Scenes as YAML: the part, what is stuck on and under it, obstacles, stations, camera noise.

``load_scene("hull_section")`` reads a built-in scene from ``sim/scenes/``; any
path to a ``.yaml`` file works too. Validation errors raise :class:`SceneError`
whose message starts with the dotted field path (``part.params.length: must be > 0``).
The schema is documented in ``docs/scenes.md``.

Frames: ``part.pose`` is ``T_cell_part``; obstacle poses are in the cell frame;
hole, defect, marker and specular positions are in the part frame; station poses
are ``T_part_base`` (the robot base relative to the part).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from backend.core.transforms import make_T, matrix_from_quat_wxyz, rpy_to_matrix

from .errors import SceneError
from .parts import PART_KINDS

Vec3 = tuple[float, float, float]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Pose(_Model):
    """A rigid pose: translation ``xyz`` [m] and either ``rpy`` [rad] or ``wxyz``."""

    xyz: Vec3 = (0.0, 0.0, 0.0)
    rpy: Vec3 | None = None
    wxyz: tuple[float, float, float, float] | None = None

    @model_validator(mode="after")
    def _one_rotation(self) -> Pose:
        if self.rpy is not None and self.wxyz is not None:
            raise ValueError("give either rpy or wxyz, not both")
        if self.wxyz is not None and np.linalg.norm(self.wxyz) < 1e-9:
            raise ValueError("wxyz must be a non-zero quaternion")
        return self

    def matrix(self) -> NDArray[np.float64]:
        """The pose as a (4, 4) transform."""
        if self.wxyz is not None:
            R = matrix_from_quat_wxyz(np.asarray(self.wxyz))
        else:
            R = rpy_to_matrix(self.rpy or (0.0, 0.0, 0.0))
        return make_T(R, self.xyz)


class PartSpec(_Model):
    """The part: its kind, kind-specific ``params``, pose in the cell and paint."""

    kind: str
    params: dict[str, Any] = Field(default_factory=dict)
    pose: Pose = Pose()
    paint_rgb: Vec3 = Field((0.85, 0.85, 0.82))
    speckle: float = Field(0.06, ge=0, le=0.5)
    glossy: bool = False

    @model_validator(mode="after")
    def _known_kind(self) -> PartSpec:
        if self.kind not in PART_KINDS:
            raise ValueError(f"kind must be one of {sorted(PART_KINDS)}, got {self.kind!r}")
        if not all(0.0 <= c <= 1.0 for c in self.paint_rgb):
            raise ValueError("paint_rgb components must lie in [0, 1]")
        return self


class HoleModel(_Model):
    at: Vec3
    radius: float = Field(gt=0)


class DefectModel(_Model):
    kind: Literal["delamination", "disbond", "back_drilled"]
    at: Vec3
    size: tuple[float, float]
    depth: float = Field(gt=0)
    shape: Literal["rect", "disk"] = "rect"
    rotation: float = 0.0

    @model_validator(mode="after")
    def _positive_size(self) -> DefectModel:
        if min(self.size) <= 0:
            raise ValueError("size must be > 0")
        return self


class MarkerModel(_Model):
    payload: str = Field(min_length=1)
    at: Vec3
    size: float = Field(gt=0, description="Side including the 4-module quiet zone [m].")
    rotation: float = 0.0
    up: Vec3 | None = None


class SpecularModel(_Model):
    at: Vec3
    size: tuple[float, float]
    shape: Literal["rect", "disk"] = "rect"


class ObstacleModel(_Model):
    """A box (``size``), cylinder (``radius``, ``height``, axis z) or mesh file (``path``)."""

    name: str
    type: Literal["box", "cylinder", "mesh"]
    pose: Pose = Pose()
    size: Vec3 | None = None
    radius: float | None = Field(None, gt=0)
    height: float | None = Field(None, gt=0)
    path: str | None = None
    scale: float = Field(1.0, gt=0)

    @model_validator(mode="after")
    def _shape_fields(self) -> ObstacleModel:
        if self.type == "box" and (self.size is None or min(self.size) <= 0):
            raise ValueError("a box needs size [x, y, z] > 0")
        if self.type == "cylinder" and (self.radius is None or self.height is None):
            raise ValueError("a cylinder needs radius and height")
        if self.type == "mesh" and not self.path:
            raise ValueError("a mesh obstacle needs path")
        return self


class FloorModel(_Model):
    enabled: bool = True
    z: float = 0.0
    size: float = Field(12.0, gt=0)


class StationModel(_Model):
    """A robot base pose ``T_part_base`` and the default camera view from it."""

    name: str
    pose: Pose
    look_at: Vec3 | None = Field(
        None, description="Point (part frame) the default capture looks at [m]."
    )
    distance: float = Field(0.6, gt=0.2, le=1.5, description="Default camera stand-off [m].")


class CameraModel(_Model):
    """Depth noise settings of the simulated D415."""

    seed: int = 0
    noise_model: Literal["stereo", "radial"] = "stereo"
    subpixel: float = Field(0.08, gt=0, description="Stereo matcher subpixel accuracy [px].")
    radial_sigma: float = Field(0.001, gt=0, description="σ of Eq. 5.2: error std per metre.")


class Scene(_Model):
    """A whole scene file (see ``docs/scenes.md``)."""

    name: str
    description: str = ""
    part: PartSpec
    holes: list[HoleModel] = Field(default_factory=list)
    defects: list[DefectModel] = Field(default_factory=list)
    markers: list[MarkerModel] = Field(default_factory=list)
    specular: list[SpecularModel] = Field(default_factory=list)
    obstacles: list[ObstacleModel] = Field(default_factory=list)
    floor: FloorModel = FloorModel()
    stations: list[StationModel] = Field(min_length=1)
    camera: CameraModel = CameraModel()
    source_dir: str | None = Field(
        None, description="Folder of the file (mesh paths are relative)."
    )

    def part_params(self) -> BaseModel:
        """The part's ``params`` validated against its kind's model."""
        params_model: type[BaseModel] = PART_KINDS[self.part.kind].Params  # type: ignore[attr-defined]
        try:
            return params_model.model_validate(self.part.params)
        except ValidationError as exc:
            raise _scene_error(exc, prefix=("part", "params")) from None

    def station_index(self, station: int | str) -> int:
        """Index of a station given by index or name."""
        if isinstance(station, str) and not station.isdigit():
            names = [s.name for s in self.stations]
            if station not in names:
                raise SceneError(
                    f"station must be one of {names}, got {station!r}", field="station"
                )
            return names.index(station)
        k = int(station)
        if not 0 <= k < len(self.stations):
            raise SceneError(
                f"station must be in 0..{len(self.stations) - 1}, got {k}", field="station"
            )
        return k


_MESSAGES = {
    "greater_than": "must be > {gt}",
    "greater_than_equal": "must be >= {ge}",
    "less_than": "must be < {lt}",
    "less_than_equal": "must be <= {le}",
    "missing": "is required",
    "extra_forbidden": "unknown field",
}


def _scene_error(exc: ValidationError, prefix: tuple[str | int, ...] = ()) -> SceneError:
    err = exc.errors()[0]
    loc = [str(p) for p in (*prefix, *err["loc"])]
    template = _MESSAGES.get(err["type"])
    ctx = err.get("ctx") or {}
    msg = template.format(**ctx) if template else err["msg"].removeprefix("Value error, ")
    field = ".".join(loc)
    return SceneError(f"{field}: {msg}" if field else msg, field=field or None)


def scene_from_dict(data: dict[str, Any], *, source_dir: str | None = None) -> Scene:
    """Validate a scene given as a mapping (as read from YAML).

    Raises:
        SceneError: Naming the first invalid field.
    """
    if not isinstance(data, dict):
        raise SceneError("a scene must be a mapping at the top level")
    if source_dir is not None:
        data = {**data, "source_dir": source_dir}
    try:
        scene = Scene.model_validate(data)
    except ValidationError as exc:
        raise _scene_error(exc) from None
    scene.part_params()
    return scene


def _builtin_dir() -> Path:
    return Path(str(resources.files("sim") / "scenes"))


def list_builtin_scenes() -> list[str]:
    """Names of the scenes shipped in ``sim/scenes/``, sorted."""
    return sorted(p.stem for p in _builtin_dir().glob("*.yaml"))


def load_scene(name_or_path: str | Path) -> Scene:
    """Load a built-in scene by name or any scene YAML file by path.

    Raises:
        SceneError: If the name is unknown, the file is unreadable or a field is invalid.
    """
    path = Path(name_or_path)
    if not path.suffix and not path.exists():
        path = _builtin_dir() / f"{name_or_path}.yaml"
        if not path.exists():
            raise SceneError(
                f"scene must be a file or one of {list_builtin_scenes()}, got {name_or_path!r}",
                field="scene",
            )
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise SceneError(f"cannot read scene {str(path)!r}: {exc}", field="scene") from None
    return scene_from_dict(data, source_dir=str(path.parent.resolve()))
