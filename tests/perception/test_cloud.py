"""Back-projection with pixels kept, and normals, against a ray-cast ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from backend.perception.cloud import backproject, estimate_normals, project_to_pixels
from backend.perception.errors import PerceptionError
from tests.perception.synthetic import HullScene, distance_to_part, render


@pytest.fixture(scope="module")
def scene_capture():  # type: ignore[no-untyped-def]
    s = HullScene()
    return s, render(
        s, eye=(0.5, 0.0, 0.45), target=(1.3, 0.0, 0.35), width=640, height=360, noise=False
    )


def test_noise_free_points_lie_on_the_surface_and_keep_pixels(scene_capture) -> None:  # type: ignore[no-untyped-def]
    s, c = scene_capture
    cloud = backproject(c.depth_m, c.K, c.T_base_camera)
    part = cloud.in_mask(c.part_hit)
    d = distance_to_part(s, cloud.points[part])
    assert d.max() < 2e-5  # float32 depth only
    # pixel map round trip and the proxy hash q = u + v * x_max
    assert np.array_equal(
        cloud.index[cloud.pixels[:, 1], cloud.pixels[:, 0]], np.arange(len(cloud))
    )
    q = cloud.keys()
    assert np.array_equal(q % 640, cloud.pixels[:, 0]) and np.array_equal(
        q // 640, cloud.pixels[:, 1]
    )
    assert np.allclose(project_to_pixels(cloud, cloud.points), cloud.pixels, atol=1e-6)
    # dropped pixels and a subset keep the structure
    sub = cloud.subset(cloud.points[:, 2] > 0.3)
    assert np.array_equal(sub.index[sub.pixels[:, 1], sub.pixels[:, 0]], np.arange(len(sub)))


def test_normals_toward_camera_and_accurate() -> None:
    s = HullScene()
    c = render(s, eye=(0.5, 0.0, 0.45), target=(1.3, 0.0, 0.35), width=640, height=360, seed=1)
    cloud = backproject(c.depth_m, c.K, c.T_base_camera)
    idx = np.nonzero(cloud.in_mask(c.part_hit))[0][::200]
    est = estimate_normals(cloud, 0.0125, idx)
    ok = np.isfinite(est.normals[:, 0])
    assert ok.mean() > 0.95
    P = cloud.points[idx][ok]
    eps = 1e-5
    dy = (s.surface(P[:, 1] + eps, P[:, 2]) - s.surface(P[:, 1] - eps, P[:, 2])) / (2 * eps)
    dz = (s.surface(P[:, 1], P[:, 2] + eps) - s.surface(P[:, 1], P[:, 2] - eps)) / (2 * eps)
    n = np.cross(dy, dz)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    n *= np.sign(n[:, :1]) * -1
    cos = np.einsum("ij,ij->i", n, est.normals[ok])
    # oriented toward the camera (−x) and accurate; the few worst sit at the image border
    assert np.all(cos > 0)
    assert np.percentile(cos, 99) > np.cos(np.radians(5.0))
    assert np.median(cos) > np.cos(np.radians(1.0))
    # the plane fit's centroid is closer to the surface than the raw noisy point
    d_raw = distance_to_part(s, P)
    d_fit = distance_to_part(s, est.centroids[ok])
    assert np.median(d_fit) < 0.5 * np.median(d_raw)


def test_bad_inputs() -> None:
    with pytest.raises(PerceptionError, match="depth image must be"):
        backproject(np.zeros(5), np.eye(3), np.eye(4))
    with pytest.raises(PerceptionError, match="mask must have shape"):
        backproject(np.ones((4, 4)), np.eye(3), np.eye(4), mask=np.ones((3, 3), bool))


def test_closed_form_normal_matches_eigh() -> None:
    """The closed-form smallest eigenvector agrees with eigh up to sign, on seeded
    scatter matrices of flat, curved and degenerate (rank-1, isotropic) patches."""
    from backend.perception.cloud import _smallest_eigenvector

    rng = np.random.default_rng(7)
    scale = rng.uniform(0.0, 1.0, (3000, 1, 3)) ** 3 * np.array([1.0, 1.0, 0.1])
    A = rng.normal(size=(3000, 3, 40)) * scale.transpose(0, 2, 1)
    C = A @ A.transpose(0, 2, 1)
    C[:10] = np.einsum("mi,mj->mij", *(2 * [rng.normal(size=(10, 3))]))  # rank 1
    C[10:20] = np.eye(3) * rng.uniform(0.1, 1.0, (10, 1, 1))  # all equal
    v = _smallest_eigenvector(C)
    w = np.linalg.eigh(C)[1][:, :, 0]
    assert np.allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-12)
    # An eigenvector of the smallest eigenvalue; for distinct eigenvalues, eigh's.
    lam = np.linalg.eigvalsh(C)
    resid = np.linalg.norm(np.einsum("mij,mj->mi", C, v) - lam[:, :1] * v, axis=1)
    assert np.all(resid <= 1e-12 * np.maximum(lam[:, 2], 1e-300))
    distinct = lam[:, 1] - lam[:, 0] > 1e-3 * lam[:, 2]
    cos = np.abs(np.einsum("mk,mk->m", v, w))[distinct]
    assert distinct.sum() > 2000 and np.all(1.0 - cos < 1e-14)
