"""The frame graph against exact ground truth: spanning tree, pose graph, components."""

from __future__ import annotations

import numpy as np
import pytest

from backend.core.transforms import invert_T, so3_exp
from backend.formats import StitchDocument
from backend.stitching import Link, stitch_document
from backend.stitching.pose_graph import LEVER_M, central_station, components
from backend.stitching.pose_graph import solve_frame_graph as solve
from backend.stitching.stitch import Stitch

WORK_POINT = np.array([LEVER_M, 0.0, 0.0, 1.0])


def _random_T(rng: np.random.Generator, t_scale: float, r_scale: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = so3_exp(rng.normal(scale=r_scale, size=3))
    T[:3, 3] = rng.normal(scale=t_scale, size=3)
    return T


def _hull_side(n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """True base poses of ``n`` stations 1.1 m apart along a gently curving side."""
    poses = {}
    for i in range(n):
        T = np.eye(4)
        yaw = 0.03 * i + rng.normal(scale=0.01)
        T[:3, :3] = so3_exp(np.array([0.0, 0.0, yaw]))
        T[:3, 3] = [1.1 * i, 0.02 * i * i, rng.normal(scale=0.01)]
        poses[str(i)] = T
    return poses


def _links(
    truth: dict[str, np.ndarray],
    pairs: list[tuple[int, int]],
    rng: np.random.Generator,
    sigma_t: float,
    sigma_r: float,
) -> list[Link]:
    out = []
    for a, b in pairs:
        T_true = invert_T(truth[str(a)]) @ truth[str(b)]
        noise = _random_T(rng, sigma_t, sigma_r)
        out.append(
            Link(str(a), str(b), f"M{a}-{b}", "plane", T_true @ noise, sigma_t, sigma_r, None, 0.5)
        )
    return out


def _worst_error(truth: dict[str, np.ndarray], poses: dict[str, np.ndarray], ref: str) -> float:
    T_ref = invert_T(truth[ref])
    return max(float(np.linalg.norm((poses[s] - T_ref @ truth[s]) @ WORK_POINT)) for s in poses)


def test_noise_free_links_place_every_station_exactly() -> None:
    rng = np.random.default_rng(0)
    truth = _hull_side(6, rng)
    pairs = [(i, i + 1) for i in range(5)] + [(i, i + 2) for i in range(4)]
    links = _links(truth, pairs, rng, 0.0, 0.0)
    for link in links:
        object.__setattr__(link, "sigma_t_m", 1e-3)
        object.__setattr__(link, "sigma_r_rad", 1e-3)
    g = solve(list(truth), links)
    assert g.reference in ("2", "3")  # the middle of the chain
    assert _worst_error(truth, g.T_ref_base, g.reference) < 1e-9
    assert _worst_error(truth, g.tree_poses, g.reference) < 1e-9


def test_the_pose_graph_beats_the_spanning_tree_on_a_15_station_side() -> None:
    """Monte Carlo, seeded: thesis-grade links, a chain plus i -> i+2 skip links."""
    rng = np.random.default_rng(1)
    tree_err, graph_err = [], []
    for _ in range(20):
        truth = _hull_side(15, rng)
        pairs = [(i, i + 1) for i in range(14)] + [(i, i + 2) for i in range(13)]
        links = _links(truth, pairs, rng, 0.0025, 0.005)
        g = solve(list(truth), links)
        tree_err.append(_worst_error(truth, g.tree_poses, g.reference))
        graph_err.append(_worst_error(truth, g.T_ref_base, g.reference))
    tree, graph = float(np.median(tree_err)), float(np.median(graph_err))
    # measured: tree 0.0705 m, graph 0.0392 m median worst-station error
    assert graph < 0.6 * tree, (tree, graph)
    assert graph < 0.043, (tree, graph)


def test_a_bad_link_loses_its_pull_under_the_robust_kernel() -> None:
    rng = np.random.default_rng(2)
    truth = _hull_side(5, rng)
    pairs = [(i, i + 1) for i in range(4)] + [(i, i + 2) for i in range(3)]
    links = _links(truth, pairs, rng, 0.0007, 0.0012)
    bad = links[5]  # 1 -> 3, 50 mm off
    T = bad.T_a_b.copy()
    T[:3, 3] += [0.0, 0.05, 0.0]
    links[5] = Link(bad.a, bad.b, bad.marker, "plane", T, bad.sigma_t_m, bad.sigma_r_rad, None, 0.5)
    g = solve(list(truth), links)
    # measured: 1.8 mm worst-station error (Cauchy), 9.5 mm with Huber, 10.5 mm least squares
    assert _worst_error(truth, g.T_ref_base, g.reference) < 0.0022


def test_stations_without_a_shared_code_are_unlinked_by_name() -> None:
    rng = np.random.default_rng(3)
    truth = _hull_side(5, rng)
    links = _links(truth, [(0, 1), (1, 2), (3, 4)], rng, 0.0007, 0.0012)
    stations = list(truth)
    assert components(stations, links) == [["0", "1", "2"], ["3", "4"]]
    assert central_station(stations, links) == "1"
    g = solve(stations, links)
    assert sorted(g.T_ref_base) == ["0", "1", "2"]
    doc = stitch_document(Stitch("plane", g, links, [], {}, True))
    assert [u.stations for u in doc.unlinked] == [["3", "4"]]
    assert "reference station 1" in doc.unlinked[0].reason
    StitchDocument.model_validate_json(doc.model_dump_json())  # round trip


def test_the_document_refuses_what_is_not_a_rigid_transform() -> None:
    good = {
        "reference": "0",
        "method": "plane",
        "optimiser": "pose_graph",
        "stations": [
            {"station": "0", "T_ref_base": np.eye(4).tolist(), "sigma_t_m": 0.0, "sigma_r_rad": 0.0}
        ],
        "links": [],
        "unlinked": [],
    }
    StitchDocument.model_validate(good)
    scaled = np.eye(4)
    scaled[0, 0] = 1.01
    bad = {**good, "stations": [{**good["stations"][0], "T_ref_base": scaled.tolist()}]}
    with pytest.raises(ValueError, match="rigid"):
        StitchDocument.model_validate(bad)
    twice = {**good, "stations": good["stations"] * 2}
    with pytest.raises(ValueError, match="once"):
        StitchDocument.model_validate(twice)


def test_a_links_sigma_grows_with_the_turn_between_its_two_shots() -> None:
    from backend.stitching.links import HAND_EYE_SIGMA, LINK_SIGMA, link_sigma

    base = LINK_SIGMA["plane"]
    assert link_sigma("plane", 0.5) == pytest.approx(base)
    assert link_sigma("plane", 1.0) == pytest.approx((4 * base[0], 2 * base[1]))
    assert link_sigma("plane", 0.5, np.eye(4)) == pytest.approx(base)
    turned = np.eye(4)
    turned[:3, :3] = so3_exp(np.array([0.0, 0.0, np.pi]))  # a half turn: chord 2
    st, sr = link_sigma("plane", 0.5, turned)
    assert sr == pytest.approx(np.hypot(base[1], 2 * HAND_EYE_SIGMA[1]))
    assert st == pytest.approx(np.hypot(base[0], 2 * HAND_EYE_SIGMA[0]))
