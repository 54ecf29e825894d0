"""QR decoding against exact ground truth: random homographies, and the simulated captures."""

from __future__ import annotations

import numpy as np
import pytest

from backend.perception.markers import decode_markers
from sim.marker_images import code_under_homography


def test_random_homographies_decode_with_sub_pixel_corners() -> None:
    rng = np.random.default_rng(11)
    fitted, raw, missed = [], [], 0
    for _ in range(24):
        payload = f"hullscan:test:{rng.integers(0, 10**6)}"
        shot = code_under_homography(rng, payload)
        img, quad = shot.image, shot.corners_px
        found = decode_markers(img)
        assert all(m.payload == payload for m in found), [m.payload for m in found]
        if not found:
            missed += 1
            continue
        assert found[0].refined
        fitted.append(np.linalg.norm(found[0].corners_px - quad, axis=1).max())
        raw.append(
            np.linalg.norm(decode_markers(img, refine=False)[0].corners_px - quad, axis=1).max()
        )
    # measured (seed 11): 0 of 24 missed; worst corner p50 0.05 px, p95 0.36 px, max
    # 0.44 px fitted, against p50 1.3 px for the decoders' own corners
    assert missed <= 1
    assert np.percentile(fitted, 95) < 0.4 and max(fitted) < 0.5, np.round(fitted, 3)
    assert np.median(fitted) < 0.2 * np.median(raw)


@pytest.mark.parametrize(
    ("scene", "station"),
    [("hull_section", 0), ("hull_section", 1), ("hull_section", 2), ("cfrp_plate", 0)],
)
def test_simulated_captures_decode_every_code_in_view(scene: str, station: int) -> None:
    from sim.capture import capture_station
    from sim.scene import load_scene
    from sim.world import World

    cap = capture_station(World(load_scene(scene)), station)
    H, W = cap.depth_m.shape
    T_camera_base = np.linalg.inv(cap.T_base_camera)
    expect = {}
    for m in cap.markers_base:
        p = m.corners_cell @ T_camera_base[:3, :3].T + T_camera_base[:3, 3]
        uv = p @ cap.K.T
        uv = uv[:, :2] / uv[:, 2:]
        side = np.linalg.norm(np.roll(uv, -1, axis=0) - uv, axis=1).min()
        inside = np.all((uv > 2) & (uv < [W - 3, H - 3]))
        if np.all(p[:, 2] > 0) and inside and side > 40:
            expect[m.payload] = uv
    found = {m.payload: m for m in decode_markers(cap.rgb)}
    assert set(expect) <= set(found), (sorted(expect), sorted(found))
    assert set(found) <= {m.payload for m in cap.markers_base}
    for payload, uv in expect.items():
        err = np.linalg.norm(found[payload].corners_px - uv, axis=1)
        # measured: ≤ 0.5 px on flat parts, ≤ 1.4 px for a small code on the curved hull
        assert err.max() < 1.5, (payload, err.round(2))


def test_images_without_codes_give_none() -> None:
    rng = np.random.default_rng(2)
    assert decode_markers(np.zeros((8, 8), dtype=np.uint8)) == ()
    assert decode_markers(rng.integers(0, 256, (240, 320, 3), dtype=np.uint8)) == ()
