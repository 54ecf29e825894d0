"""Free-space carving against brute-force occupancy of a synthetic depth image."""

from __future__ import annotations

import numpy as np

from backend.planning.freespace import FreeSpace

W, H = 160, 120
K = np.array([[150.0, 0.0, 80.0], [0.0, 150.0, 60.0], [0.0, 0.0, 1.0]])


def tilted_depth() -> np.ndarray:
    """A plane tilted about the camera's y axis (z = 1 + 0.5 x) with a bump and a
    no-data hole, seen by a camera at the origin looking along +z."""
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    xn = (u - K[0, 2]) / K[0, 0]
    D = 1.0 / (1.0 - 0.5 * xn)  # ray (xn, yn, 1)·t on z = 1 + 0.5 x
    D[(u - 50) ** 2 + (v - 40) ** 2 < 100] -= 0.2  # bump toward the camera
    D[(u - 120) ** 2 + (v - 80) ** 2 < 64] = 0.0  # no data
    return D.astype(np.float32)


def brute_occupied(fs: FreeSpace, D: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Occupancy of points (M, 3) (camera = base frame): behind the depth of their
    pixel, clamped to the border past the edge; never behind the camera plane."""
    z = p[:, 2]
    out = np.zeros(len(p), dtype=bool)
    f = z > 1e-6
    u = np.clip(np.rint(K[0, 0] * p[f, 0] / z[f] + K[0, 2]), 0, W - 1).astype(int)
    v = np.clip(np.rint(K[1, 1] * p[f, 1] / z[f] + K[1, 2]), 0, H - 1).astype(int)
    out[f] = z[f] > fs.levels[0][v, u]
    return out


def test_balls_reaching_occupied_space_are_never_passed() -> None:
    D = tilted_depth()
    fs = FreeSpace.from_depth(D, K, np.eye(4))
    rng = np.random.default_rng(0)
    n = 4000
    c = np.column_stack(
        [rng.uniform(-1.5, 1.5, n), rng.uniform(-1.0, 1.0, n), rng.uniform(-0.3, 1.8, n)]
    )
    r = rng.uniform(0.005, 0.15, n)
    hit = fs.hits(c, r)
    # sample each ball densely (surface and inside)
    s = rng.normal(size=(n, 400, 3))
    s /= np.linalg.norm(s, axis=2, keepdims=True)
    s *= rng.random((n, 400, 1)) ** (1 / 3)
    s[:, :100] /= np.linalg.norm(s[:, :100], axis=2, keepdims=True)
    pts = c[:, None] + r[:, None, None] * s
    occ = brute_occupied(fs, D, pts.reshape(-1, 3)).reshape(n, -1).any(axis=1)
    assert occ.sum() > 500 and (~occ).sum() > 500
    assert not np.any(occ & ~hit), "a ball reaching behind the surface was passed as free"
    fp = float((hit & ~occ).sum() / (~occ).sum())
    print(f"free-space carving: {occ.sum()} occupied, false positives {fp:.1%} of free balls")
    assert fp < 0.5


def test_in_front_free_behind_occupied_edge_extended_and_no_data_filled() -> None:
    D = tilted_depth()
    fs = FreeSpace.from_depth(D, K, np.eye(4))
    r = 0.02
    # on the optical axis the plane is at z = 1
    assert not fs.hits(np.array([0.0, 0.0, 0.9]), r)
    assert fs.hits(np.array([0.0, 0.0, 1.0]), r)  # touching the surface
    assert fs.hits(np.array([0.0, 0.0, 1.3]), r)  # behind it
    # past the right edge (x/z ≈ 0.53 at u = W−1) the surface continues at the border's depth
    zb = float(D[60, W - 1])
    assert fs.hits(np.array([1.5 * zb, 0.0, zb + 0.1]), r)
    assert not fs.hits(np.array([1.5 * 0.5, 0.0, 0.5]), r)
    # behind the camera plane: never carved
    assert not fs.hits(np.array([0.0, 0.0, -0.5]), r)
    # the no-data hole is plugged at its rim's depth, not free behind it
    x = np.array([(120 - K[0, 2]) / K[0, 0], (80 - K[1, 2]) / K[1, 1], 1.0])
    zr = float(D[80, 128])
    assert fs.hits(x * (zr + 0.1), 0.005)
    assert not fs.hits(x * (zr - 0.1), 0.005)
    # strict option: no-data rays occupied past the minimum range
    strict = FreeSpace.from_depth(D, K, np.eye(4), no_data_depth_m=0.3)
    assert strict.hits(x * 0.5, 0.005)
