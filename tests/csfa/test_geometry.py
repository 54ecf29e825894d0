"""CSFA geometry against exact values: Eq. 3.2, Eq. 3.11b, voxels, Gram–Schmidt, quadric."""

from __future__ import annotations

import numpy as np
import pytest

from backend.csfa import (
    CsfaConfig,
    CsfaInputError,
    VoxelSet,
    fit_local,
    normal_from_three,
    predict_neighbour,
    tangent_frame,
    validate,
    voxel_width,
)
from backend.robot import load_tool_calibration


def test_normal_sign_from_tool_axis() -> None:
    q = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    assert np.allclose(normal_from_three(q, [0, 0, -1]), [0, 0, 1])
    assert np.allclose(normal_from_three(q[[0, 2, 1]], [0, 0, -1]), [0, 0, 1])


def test_voxel_width_eq_3_11b() -> None:
    assert voxel_width(0.03, 0.0) == pytest.approx(0.03 / np.sqrt(3))
    assert voxel_width(0.03, 10.0) == pytest.approx(0.03 * np.sqrt(1 - 0.15**2) / np.sqrt(3))
    with pytest.raises(CsfaInputError, match="kappa_max must be in"):
        voxel_width(0.03, 70.0)


def test_voxel_set_hashes_integer_cells() -> None:
    v = VoxelSet(0.01)
    v.add([0.005, 0.005, 0.005])
    assert [0.009, 0.0, 0.001] in v and [0.011, 0.0, 0.0] not in v and [-0.001, 0, 0] not in v


def test_tangent_frame_is_right_handed_and_follows_reference() -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        u, v = tangent_frame(n, [1, 0, 0])
        assert np.allclose(np.cross(u, v), n) and abs(u @ n) < 1e-12
        assert u[0] >= -1e-12  # the reference's side


@pytest.mark.parametrize("R", [0.3, -0.35])
def test_quadric_fit_on_sphere_recovers_point_normal_curvature(R: float) -> None:
    rng = np.random.default_rng(0)
    c = np.array([0.0, 0.0, -R])
    ang = rng.uniform(0, 2 * np.pi, 40)
    rad = rng.uniform(0, 0.06, 40)
    xy = np.stack([rad * np.cos(ang), rad * np.sin(ang)], 1)
    z = np.sign(R) * np.sqrt(R**2 - (xy**2).sum(1)) + c[2]
    hits = np.column_stack([xy, z])
    f = fit_local(hits, [0.0, 0.0, 0.01], [0.05, 0, 1], radius_m=0.07)
    assert abs(np.linalg.norm(f.p - c) - abs(R)) < 2e-5  # on the sphere
    true_n = np.sign(R) * (f.p - c) / np.linalg.norm(f.p - c)
    assert np.degrees(np.arccos(np.clip(f.n @ true_n, -1, 1))) < 0.05
    assert np.allclose(f.shape, np.eye(2) / R, atol=0.05 / abs(R))
    p, _ = predict_neighbour(f, [1, 0, 0], 0.03)
    assert abs(np.linalg.norm(p - c) - abs(R)) < 1e-4


def test_validate_refuses_spacing_below_footprint_and_bad_standoff() -> None:
    tool = load_tool_calibration("cw_probe")
    with pytest.raises(CsfaInputError, match=r"spacing must be >= 0.025 m"):
        validate(CsfaConfig(spacing_m=0.01), tool)
    with pytest.raises(CsfaInputError, match="standoff must lie inside"):
        validate(CsfaConfig(standoff_m=0.008), tool)
    assert validate(CsfaConfig(spacing_m=0.03, kappa_max=0.0), tool) == pytest.approx(
        0.03 / np.sqrt(3)
    )
