"""Shared synthetic scene for the planning tests: a hull patch with a port hole."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from backend.perception.capture import Capture
from backend.perception.cloud import PixelCloud, cloud_from_capture, project_to_pixels
from backend.perception.roi import Roi
from tests.perception.synthetic import HullScene, SyntheticCapture, robot_capture

HOLE = (0.0, 0.35, 0.08)  # port hole (y, z, radius) on the hull [m]
ROI_HOLE_RADIUS = 0.11  # the operator's inner polygon, drawn a little outside the hole


@dataclass
class HullCase:
    scene: HullScene
    capture: Capture
    synthetic: SyntheticCapture
    cloud: PixelCloud
    roi: Roi
    hole_polygon_px: np.ndarray


def roi_on_surface(
    scene: HullScene, cloud: PixelCloud, y: tuple[float, float], z: tuple[float, float]
) -> np.ndarray:
    """Pixel polygon of the surface patch y0..y1 × z0..z1 (its outline, densely sampled)."""
    ys = np.linspace(y[0], y[1], 30)
    zs = np.linspace(z[0], z[1], 15)
    edge_y = np.r_[ys, np.full(15, y[1]), ys[::-1], np.full(15, y[0])]
    edge_z = np.r_[np.full(30, z[0]), zs, np.full(30, z[1]), zs[::-1]]
    return project_to_pixels(cloud, scene.surface(edge_y, edge_z))


def make_case(scene: HullScene, *, seed: int = 0) -> HullCase:
    cap, syn = robot_capture(scene, seed=seed)
    cloud = cloud_from_capture(cap)
    outer = roi_on_surface(scene, cloud, (-0.5, 0.5), (0.1, 0.6))
    a = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    hole = project_to_pixels(
        cloud,
        scene.surface(HOLE[0] + ROI_HOLE_RADIUS * np.cos(a), HOLE[1] + ROI_HOLE_RADIUS * np.sin(a)),
    )
    return HullCase(scene, cap, syn, cloud, Roi((outer, hole)), hole)


@pytest.fixture(scope="session")
def hull_case() -> HullCase:
    return make_case(HullScene(holes=[HOLE], post=(1.0, -0.8, 0.05, 0.6)))
