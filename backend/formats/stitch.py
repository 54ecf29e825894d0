"""The ``stitch.json`` document model: every station's base in one reference frame.

Written by ``hullscan stitch`` and the ``stitch`` job (``backend.stitching``). ``reference``
is the central station (identity pose); ``stations`` holds each linked station's base pose
``T_ref_base`` (``p_ref = T_ref_base @ p_base``) with its 1σ from the pose graph; ``links``
every code seen from two stations (``p_a = T_a_b @ p_b``); ``unlinked`` what could not be
placed, naming the stations.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field, field_validator

from ._document import Document

STITCH_FORMAT: Literal["hullscan.stitch"] = "hullscan.stitch"
STITCH_VERSION: Literal[1] = 1

Matrix4 = list[list[float]]


def _rigid(T: Matrix4) -> Matrix4:
    a = np.asarray(T, dtype=np.float64)
    if a.shape != (4, 4):
        raise ValueError(f"must be a 4x4 matrix, got shape {a.shape}")
    R = a[:3, :3]
    if not np.allclose(a[3], [0, 0, 0, 1], atol=1e-9) or not np.allclose(
        R.T @ R, np.eye(3), atol=1e-6
    ):
        raise ValueError("must be a rigid transform (orthonormal rotation, last row 0 0 0 1)")
    if np.linalg.det(R) < 0:
        raise ValueError("must be a rotation, not a reflection")
    return T


class StitchStation(Document):
    """One placed station."""

    station: str = Field(min_length=1, max_length=128)
    T_ref_base: Matrix4 = Field(description="Base pose in the reference base frame.")
    sigma_t_m: float = Field(
        ge=0, description="1σ of the base's position [m] (pose graph; 0 from a spanning tree)."
    )
    sigma_r_rad: float = Field(
        ge=0, description="1σ of the rotation [rad] (pose graph; 0 from a spanning tree)."
    )
    captures: list[str] = Field(default_factory=list, description="The captures it came from.")

    _T = field_validator("T_ref_base")(_rigid)


class StitchLink(Document):
    """One code seen from stations a and b."""

    a: str = Field(min_length=1, max_length=128)
    b: str = Field(min_length=1, max_length=128)
    marker: str = Field(min_length=1, description="The code's payload.")
    method: Literal["thesis", "pnp", "plane"]
    T_a_b: Matrix4 = Field(description="Base b's pose in base a's frame.")
    sigma_t_m: float = Field(ge=0, description="Expected position error [m].")
    sigma_r_rad: float = Field(ge=0, description="Expected rotation error [rad].")
    ssim: float | None = Field(None, description="The homography's SSIM (thesis method).")
    range_m: float = Field(gt=0, description="The farther sighting's range [m].")
    in_tree: bool = Field(description="Whether the spanning tree used it.")

    _T = field_validator("T_a_b")(_rigid)


class StitchUnlinked(Document):
    """Stations (or one capture) that could not be placed, and why."""

    stations: list[str] = Field(min_length=1)
    reason: str


class StitchDocument(Document):
    """``stitch.json``, version 1."""

    format: Literal["hullscan.stitch"] = STITCH_FORMAT
    version: Literal[1] = STITCH_VERSION
    reference: str = Field(min_length=1, max_length=128)
    method: Literal["thesis", "pnp", "plane"]
    optimiser: Literal["spanning_tree", "pose_graph"]
    stations: list[StitchStation] = Field(min_length=1)
    links: list[StitchLink]
    unlinked: list[StitchUnlinked]
    notes: list[str] = Field(default_factory=list, description="What was left out, and why.")

    @field_validator("stations")
    @classmethod
    def _unique(cls, stations: list[StitchStation]) -> list[StitchStation]:
        names = [s.station for s in stations]
        if len(set(names)) != len(names):
            raise ValueError("each station may appear once")
        return stations
