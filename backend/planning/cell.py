"""The cell description document (``cell.yaml`` / ``cell.json``): what a station knows
about its surroundings besides the camera's capture.

All coordinates are in the station's robot base frame (z up, the robot standing on the
plane z = ``mount_z_m``), in metres and radians. The schema is in docs/collision.md.
Used by every reader and writer; no planning algorithm is imported here.

- ``mount_z_m``: the plane the robot stands on (a table top, a platform, a pedestal's
  top).
- ``floor_z_m``: the floor (or a deck) under everything; below it is solid. None: the
  lowest horizontal surface the capture saw at or below the mounting plane, if any.
- ``unseen``: ``"free"`` (default): space the camera did not see (out of its view, not
  behind the continuation of what it saw) is the robot's work zone, kept clear by the
  cell; ``"occupied"``: only seen or declared-free space is free.
- ``below_mount``: ``"unseen"`` (default): the rule above holds below the mounting plane
  too; ``"seen_only"``: below it only what the camera saw free is free (a table or
  platform of unknown extent around the robot).
- ``continuation_m``: how far past the image's edge a seen surface is assumed to continue
  (the part is larger than the view): along the plane of the last seen strip or at the
  border's depth, whichever is nearer the camera.
- ``robot_zone_free``: the space the base and shoulder links sweep as joint 1 turns is
  the robot's own and free (default True), and the surfaces the camera saw are not
  continued past the image's edge into the vertical cylinder of ``robot_zone_radius_m``
  about the base axis (the robot stands there, not the part).
- ``free_zones``: boxes and cylinders known to be free (e.g. a guarded work zone);
  they override every unseen-space rule, never a seen surface or a fixture.
- ``fixtures``: known solid bodies (boxes, cylinders, a table top, a platform): always
  occupied, with the planner's margin, seen or not.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from backend.core.arrays import F64
from backend.core.transforms import rpy_to_matrix

from .errors import PlanInputError

Vec3 = tuple[float, float, float]
Vec2 = tuple[float, float]


class _Model(BaseModel):
    # unknown keys are errors (a misspelt field must not silently take its default), and
    # so are inf and nan (a fixture "of infinite size" is no geometry the planner can use)
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class BoxShape(_Model):
    """A box: centre, full side lengths along its axes, orientation."""

    type: Literal["box"] = "box"
    center: Vec3 = Field(description="Centre in the base frame [m].")
    size: tuple[Annotated[float, Field(gt=0)], ...] = Field(
        min_length=3, max_length=3, description="Full side lengths x, y, z [m]."
    )
    rpy: Vec3 = Field((0.0, 0.0, 0.0), description="Roll, pitch, yaw of the box's axes [rad].")


class CylinderShape(_Model):
    """A cylinder: centre, radius, height along its (rotated) z axis."""

    type: Literal["cylinder"] = "cylinder"
    center: Vec3 = Field(description="Centre in the base frame [m].")
    radius: float = Field(gt=0, description="Radius [m].")
    height: float = Field(gt=0, description="Full height along the axis [m].")
    rpy: Vec3 = Field((0.0, 0.0, 0.0), description="Orientation of the axis (z) [rad].")


class TableTop(_Model):
    """A table top: a horizontal slab whose upper face is at ``top_z``."""

    type: Literal["table"] = "table"
    top_z: float = Field(description="Height of the top face [m].")
    center_xy: Vec2 = Field(description="Centre of the top in x, y [m].")
    size_xy: tuple[Annotated[float, Field(gt=0)], ...] = Field(
        min_length=2, max_length=2, description="Side lengths in x, y [m]."
    )
    thickness: float = Field(0.05, gt=0, description="Slab thickness [m].")
    yaw: float = Field(0.0, description="Rotation about z [rad].")


class Platform(_Model):
    """A platform or pedestal: a box from ``bottom_z`` up to ``top_z``."""

    type: Literal["platform"] = "platform"
    top_z: float = Field(0.0, description="Height of the top face [m] (the robot's: 0).")
    bottom_z: float = Field(description="Height of the bottom face (the floor) [m].")
    center_xy: Vec2 = Field((0.0, 0.0), description="Centre in x, y [m].")
    size_xy: tuple[Annotated[float, Field(gt=0)], ...] = Field(
        min_length=2, max_length=2, description="Side lengths in x, y [m]."
    )
    yaw: float = Field(0.0, description="Rotation about z [rad].")

    @model_validator(mode="after")
    def _top_above_bottom(self) -> Platform:
        if self.top_z <= self.bottom_z:
            raise ValueError(f"top_z ({self.top_z} m) must be above bottom_z ({self.bottom_z} m)")
        return self


Zone = Annotated[BoxShape | CylinderShape, Field(discriminator="type")]
Fixture = Annotated[BoxShape | CylinderShape | TableTop | Platform, Field(discriminator="type")]


class CellDescription(_Model):
    """A station's cell: mounting plane, unseen-space policy, free zones, fixtures."""

    version: Literal[1] = 1
    frame: Literal["base"] = Field("base", description="Every coordinate is in the base frame.")
    mount_z_m: float = Field(0.0, description="Height of the plane the robot stands on [m].")
    floor_z_m: float | None = Field(
        None, description="Height of the floor [m]; None: the lowest seen horizontal surface."
    )
    unseen: Literal["free", "occupied"] = Field(
        "free", description="Space the camera did not see (out of view, not in a shadow)."
    )
    below_mount: Literal["unseen", "seen_only"] = Field(
        "unseen", description="Below the mounting plane: the unseen rule, or only seen space."
    )
    continuation_m: float = Field(
        0.3,
        ge=0,
        description="How far past the image's edge the seen surface is assumed to continue [m].",
    )
    continuation_shell_m: float | None = Field(
        None, gt=0, description="Thickness of the continued surface [m]; None: solid."
    )
    robot_zone_free: bool = Field(
        True, description="The space the base and shoulder links sweep about joint 1 is free."
    )
    robot_zone_radius_m: float = Field(
        0.4,
        ge=0,
        description="Seen surfaces are not continued past the image's edge into this "
        "vertical cylinder about the base axis [m].",
    )
    free_zones: list[Zone] = Field(default_factory=list)
    fixtures: list[Fixture] = Field(default_factory=list)

    def boxes(self, which: Literal["free_zones", "fixtures"]) -> tuple[F64, F64]:
        """The boxes among ``which`` as poses (B, 4, 4) in the base frame and half sides (B, 3).

        Table tops and platforms are boxes.
        """
        T, h = [], []
        for s in getattr(self, which):
            if isinstance(s, BoxShape):
                T.append(_pose(s.center, rpy_to_matrix(s.rpy)))
                h.append(0.5 * np.asarray(s.size))
            elif isinstance(s, TableTop):
                c = (*s.center_xy, s.top_z - 0.5 * s.thickness)
                T.append(_pose(c, rpy_to_matrix((0.0, 0.0, s.yaw))))
                h.append(0.5 * np.array([*s.size_xy, s.thickness]))
            elif isinstance(s, Platform):
                c = (*s.center_xy, 0.5 * (s.top_z + s.bottom_z))
                T.append(_pose(c, rpy_to_matrix((0.0, 0.0, s.yaw))))
                h.append(0.5 * np.array([*s.size_xy, s.top_z - s.bottom_z]))
        return np.array(T).reshape(-1, 4, 4), np.array(h).reshape(-1, 3)

    def cylinders(self, which: Literal["free_zones", "fixtures"]) -> tuple[F64, F64]:
        """The cylinders among ``which``: poses (C, 4, 4) and ``[radius, half height]`` (C, 2)."""
        T, rh = [], []
        for s in getattr(self, which):
            if isinstance(s, CylinderShape):
                T.append(_pose(s.center, rpy_to_matrix(s.rpy)))
                rh.append([s.radius, 0.5 * s.height])
        return np.array(T).reshape(-1, 4, 4), np.array(rh).reshape(-1, 2)


def _pose(c: tuple[float, ...], R: F64) -> F64:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = c
    return T


def parse_cell(data: object, *, source: str = "cell") -> CellDescription:
    """Validate a cell document (the parsed YAML or JSON: a mapping).

    Args:
        data: The document.
        source: What to call it in the message (``"cell file 'x.yaml'"``).

    Raises:
        PlanInputError: If a field is invalid; the message names the field (dotted path,
            ``fixtures.0.box.size.0``) and what is allowed, ``field`` is ``cell.<path>``.
    """
    try:
        return CellDescription.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(x) for x in err["loc"])
        raise PlanInputError(
            f"{source}: {loc or 'the document'}: {err['msg']}",
            field=f"cell.{loc}" if loc else "cell",
        ) from None


def load_cell(path: str | Path) -> CellDescription:
    """Read a ``cell.yaml`` / ``cell.json`` file (``.json``: JSON, otherwise YAML).

    Raises:
        PlanInputError: If the file is unreadable or a field is invalid (the message
            names the field and what is allowed).
    """
    p = Path(path)
    try:
        text = p.read_text()
        data = json.loads(text) if p.suffix.lower() == ".json" else yaml.safe_load(text)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, yaml.YAMLError) as exc:
        raise PlanInputError(f"cannot read cell file {str(p)!r}: {exc}", field="cell") from None
    return parse_cell(data, source=f"cell file {str(p)!r}")
