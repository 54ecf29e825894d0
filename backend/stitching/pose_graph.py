"""The frame graph: stations as nodes, links as edges, one reference frame (SPEC §5.10).

The thesis's way (ch. 5.3) is a spanning tree: every edge weighted by its link's expected
error, the *central* station is the one whose summed path cost to all others is least,
and each station's pose is the chain of links along its cheapest path from the centre.
Beyond it, every link enters a pose graph (gtsam: one ``BetweenFactorPose3`` per link
with the link's σ, a Cauchy kernel against a bad link, the centre held fixed), solved by
Levenberg–Marquardt from the tree's poses; the marginals give each station's σ.

Edge cost: the variance the link adds at a work point ``LEVER_M`` away,
``σ_t² + (LEVER_M · σ_r)²`` — rotation error times the lever arm dominates.
"""

from __future__ import annotations

import heapq
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from backend.core.arrays import F64
from backend.core.transforms import invert_T

from .links import Link

LEVER_M = 0.8
"""Lever arm [m] at which link and station errors are weighed (the work area's distance)."""
CAUCHY_K = 2.3849
"""Cauchy kernel scale in σ (95 % efficiency on Gaussian errors). A redescending kernel: a
link tens of σ off (a misread code, a code that moved) loses its pull, where Huber's
would still drag the graph by millimetres."""


@dataclass(frozen=True)
class FrameGraph:
    """Station poses in the reference frame.

    Attributes:
        reference: The central station (identity pose).
        T_ref_base: Per linked station its base pose (4, 4) in the reference base frame.
        tree_poses: The same from the spanning tree alone.
        sigma: Per linked station (position [m], rotation [rad]) 1σ from the marginals
            (zero for the reference).
        components: Every connected component as a sorted list of stations, the
            reference's first.
        tree_links: The links the spanning tree used.
    """

    reference: str
    T_ref_base: dict[str, F64]
    tree_poses: dict[str, F64]
    sigma: dict[str, tuple[float, float]]
    components: list[list[str]]
    tree_links: list[Link]


def link_covariance(link: Link) -> F64:
    """(6, 6) covariance of a link in gtsam's tangent space at base b ([rotation, position]).

    The link's σ are stated at the code (``code_b``): there the errors of position and
    rotation are independent; at b's origin the rotation error moves the position by the
    lever from the code, which the adjoint of the code's pose carries over.
    """
    import gtsam

    sr, st = link.sigma_r_rad, link.sigma_t_m
    cov = np.diag([sr * sr] * 3 + [st * st] * 3)
    if link.code_b is None:
        return cov
    T_b_code = np.eye(4)
    T_b_code[:3, 3] = link.code_b
    ad = np.asarray(gtsam.Pose3(T_b_code).AdjointMap())
    return np.asarray(ad @ cov @ ad.T)


def edge_cost(link: Link) -> float:
    """Variance [m²] a link adds at ``LEVER_M``."""
    return link.sigma_t_m**2 + (LEVER_M * link.sigma_r_rad) ** 2


def _adjacency(stations: Sequence[str], links: Sequence[Link]) -> dict[str, list[Link]]:
    adj: dict[str, list[Link]] = {s: [] for s in stations}
    for link in links:
        adj[link.a].append(link)
        adj[link.b].append(link)
    return adj


def _dijkstra(adj: dict[str, list[Link]], src: str) -> tuple[dict[str, float], dict[str, Link]]:
    dist, via = {src: 0.0}, {}
    heap = [(0.0, src)]
    while heap:
        d, u = heapq.heappop(heap)
        if d > dist[u]:
            continue
        for link in adj[u]:
            v = link.b if link.a == u else link.a
            nd = d + edge_cost(link)
            if nd < dist.get(v, np.inf):
                dist[v], via[v] = nd, link
                heapq.heappush(heap, (nd, v))
    return dist, via


def components(stations: Sequence[str], links: Sequence[Link]) -> list[list[str]]:
    """Connected components, largest first (ties: by their first station's name)."""
    adj = _adjacency(stations, links)
    seen: set[str] = set()
    out = []
    for s in sorted(stations):
        if s in seen:
            continue
        comp = sorted(_dijkstra(adj, s)[0])
        seen.update(comp)
        out.append(comp)
    return sorted(out, key=lambda c: (-len(c), c[0]))


def central_station(stations: Sequence[str], links: Sequence[Link]) -> str:
    """The station of the largest component whose summed path cost to the others is least."""
    adj = _adjacency(stations, links)
    comp = components(stations, links)[0]
    return min(comp, key=lambda s: (sum(_dijkstra(adj, s)[0].values()), s))


def spanning_tree(
    stations: Sequence[str], links: Sequence[Link], reference: str
) -> tuple[dict[str, F64], list[Link]]:
    """Poses (4, 4) in the reference frame along each station's cheapest path, and the links used."""
    adj = _adjacency(stations, links)
    dist, via = _dijkstra(adj, reference)
    poses = {reference: np.eye(4)}
    for s in sorted(dist, key=dist.__getitem__):
        if s == reference:
            continue
        link = via[s]
        if link.a in poses and link.b == s:
            poses[s] = poses[link.a] @ link.T_a_b
        else:
            poses[s] = poses[link.b] @ invert_T(link.T_a_b)
    return poses, [via[s] for s in sorted(via)]


def optimise(
    poses: dict[str, F64], links: Sequence[Link], reference: str
) -> tuple[dict[str, F64], dict[str, tuple[float, float]]]:
    """The pose graph over ``poses``' stations from those poses; the optimum and each σ."""
    import gtsam

    keys = {s: i for i, s in enumerate(sorted(poses))}
    graph = gtsam.NonlinearFactorGraph()
    kernel = gtsam.noiseModel.mEstimator.Cauchy.Create(CAUCHY_K)
    for link in links:
        if link.a not in keys or link.b not in keys:
            continue
        noise = gtsam.noiseModel.Gaussian.Covariance(link_covariance(link))
        robust = gtsam.noiseModel.Robust.Create(kernel, noise)
        graph.add(
            gtsam.BetweenFactorPose3(keys[link.a], keys[link.b], gtsam.Pose3(link.T_a_b), robust)
        )
    anchor = gtsam.noiseModel.Isotropic.Sigma(6, 1e-9)
    graph.add(gtsam.PriorFactorPose3(keys[reference], gtsam.Pose3(np.eye(4)), anchor))
    initial = gtsam.Values()
    for s, k in keys.items():
        initial.insert(k, gtsam.Pose3(poses[s]))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(100)
    result = gtsam.LevenbergMarquardtOptimizer(graph, initial, params).optimize()
    out = {s: np.asarray(result.atPose3(k).matrix(), dtype=np.float64) for s, k in keys.items()}
    marginals = gtsam.Marginals(graph, result)
    sigma = {}
    for s, k in keys.items():
        cov = np.asarray(marginals.marginalCovariance(k))
        sigma[s] = (
            float(np.sqrt(max(np.trace(cov[3:, 3:]), 0.0))),
            float(np.sqrt(max(np.trace(cov[:3, :3]), 0.0))),
        )
    return out, sigma


def solve_frame_graph(
    stations: Sequence[str], links: Sequence[Link], *, graph: bool = True
) -> FrameGraph:
    """Reference, spanning tree and (``graph``) the pose-graph optimum of the linked stations.

    Stations outside the reference's component get no pose; they are listed in
    ``components``.
    """
    reference = central_station(stations, links)
    tree, used = spanning_tree(stations, links, reference)
    if graph and len(tree) > 1:
        poses, sigma = optimise(tree, links, reference)
    else:
        poses = dict(tree)
        sigma = {s: (0.0, 0.0) for s in tree}  # no graph, no marginals
    comps = components(stations, links)
    comps.sort(key=lambda c: reference not in c)
    return FrameGraph(reference, poses, tree, sigma, comps, used)


__all__ = [
    "CAUCHY_K",
    "LEVER_M",
    "FrameGraph",
    "central_station",
    "components",
    "edge_cost",
    "link_covariance",
    "optimise",
    "solve_frame_graph",
    "spanning_tree",
]
