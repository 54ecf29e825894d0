"""Stitch a part's stations into one frame from their captures (SPEC §5.10, thesis ch. 5).

:func:`stitch_captures` reads every code of every capture (:func:`backend.perception.decode_markers`),
estimates the codes' poses, links the stations that saw a code in common
(:mod:`backend.stitching.links`) and solves the frame graph
(:mod:`backend.stitching.pose_graph`). :func:`stitch_document` turns the result into
``stitch.json`` (:class:`backend.formats.StitchDocument`).

Nothing is dropped silently: a capture with no readable code, a code seen from one station
only and a failed link are notes; stations outside the reference's component are
``unlinked`` entries naming them. Captures whose codes name two different parts are an
error.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

from backend.formats import StitchDocument, StitchLink, StitchStation, StitchUnlinked

from .errors import StitchingError
from .links import (
    BEST,
    METHODS,
    Link,
    Method,
    StationCapture,
    best_sightings,
    sightings,
    station_links,
)
from .pose_graph import FrameGraph, solve_frame_graph


@dataclass(frozen=True)
class Stitch:
    """What :func:`stitch_captures` found.

    Attributes:
        method: The link method used.
        graph: Poses and components (:class:`backend.stitching.pose_graph.FrameGraph`).
        links: Every link.
        notes: Captures without codes, codes seen once, links that failed.
        captures_of: Per station the names of its captures.
        pose_graph: Whether the pose graph refined the spanning tree.
    """

    method: Method
    graph: FrameGraph
    links: list[Link]
    notes: list[str]
    captures_of: dict[str, list[str]]
    pose_graph: bool


def part_of(payload: str) -> str | None:
    """The part a hullscan payload (``hullscan:<part>:<code>``) names, else None."""
    bits = payload.split(":")
    return bits[1] if len(bits) >= 3 and bits[0] == "hullscan" and bits[1] else None


def _size_lookup(code_size_m: float | Mapping[str, float]) -> Callable[[str], float]:
    if isinstance(code_size_m, Mapping):
        sizes = dict(code_size_m)

        def size(payload: str) -> float:
            if payload not in sizes:
                raise StitchingError(f"no code size given for code {payload!r}")
            return float(sizes[payload])

        return size
    if not code_size_m > 0:
        raise StitchingError(f"the code size must be > 0 m, got {code_size_m}")
    return lambda _payload: float(code_size_m)


def stitch_captures(
    captures: Sequence[StationCapture],
    *,
    code_size_m: float | Mapping[str, float],
    method: Method | str = "best",
    pose_graph: bool = True,
) -> Stitch:
    """Every station's base pose in the central station's frame.

    Args:
        captures: Captures of one part from one or more stations (several per station:
            the work-area capture and code captures).
        code_size_m: Side of the codes' module grid [m], one for all or per payload.
        method: ``thesis`` (masked SIFT + weighted SVD), ``pnp`` (IPPE-square), ``plane``
            (depth-plane normal + corners + code size) or ``best`` (``plane``).
        pose_graph: Refine the spanning tree by the pose graph over all links.

    Raises:
        StitchingError: No captures, an unknown method, codes of two parts, or no code
            seen from two stations.
    """
    if not captures:
        raise StitchingError("no captures to stitch")
    m = BEST if method == "best" else method
    if m not in METHODS:
        raise StitchingError(f"unknown method {method!r}; use one of thesis, pnp, plane, best")
    from backend.perception import decode_markers

    size = _size_lookup(code_size_m)
    decoded = [[(d.payload, d.corners_px) for d in decode_markers(c.rgb)] for c in captures]
    notes = [
        f"capture {c.name!r} (station {c.station}): no readable code"
        for c, codes in zip(captures, decoded, strict=True)
        if not codes
    ]
    parts: dict[str, list[str]] = {}
    for c, codes in zip(captures, decoded, strict=True):
        for payload, _ in codes:
            p = part_of(payload)
            if p is not None:
                parts.setdefault(p, []).append(c.name)
    if len(parts) > 1:
        shown = "; ".join(f"{p!r} in {sorted(set(n))}" for p, n in sorted(parts.items()))
        raise StitchingError(f"the captures show codes of {len(parts)} parts: {shown}")
    found = sightings(captures, size, m, decoded)
    best = best_sightings(captures, found)
    for payload, by_station in sorted(best.items()):
        if len(by_station) == 1:
            notes.append(f"code {payload!r} seen from station {next(iter(by_station))} only")
    links, link_notes = station_links(captures, best, m)
    notes += link_notes
    stations = sorted({c.station for c in captures})
    if not links:
        raise StitchingError(
            f"no code is seen from two stations (stations {', '.join(stations)}); take code "
            "captures of a code between each pair of neighbouring stations"
        )
    captures_of: dict[str, list[str]] = {}
    for c in captures:
        captures_of.setdefault(c.station, []).append(c.name)
    graph = solve_frame_graph(stations, links, graph=pose_graph)
    return Stitch(m, graph, links, notes, captures_of, pose_graph)


def stitch_document(result: Stitch) -> StitchDocument:
    """``stitch.json`` of a stitch."""
    g = result.graph
    tree = {id(link) for link in g.tree_links}
    stations = [
        StitchStation(
            station=s,
            T_ref_base=g.T_ref_base[s].tolist(),
            sigma_t_m=g.sigma[s][0],
            sigma_r_rad=g.sigma[s][1],
            captures=result.captures_of.get(s, []),
        )
        for s in sorted(g.T_ref_base)
    ]
    links = [
        StitchLink(
            a=link.a,
            b=link.b,
            marker=link.marker,
            method=link.method,
            T_a_b=link.T_a_b.tolist(),
            sigma_t_m=link.sigma_t_m,
            sigma_r_rad=link.sigma_r_rad,
            ssim=link.ssim,
            range_m=link.range_m,
            in_tree=id(link) in tree,
        )
        for link in result.links
    ]
    unlinked = [
        StitchUnlinked(
            stations=comp,
            reason=f"no chain of shared codes to the reference station {g.reference}",
        )
        for comp in g.components
        if g.reference not in comp
    ]
    return StitchDocument(
        reference=g.reference,
        method=result.method,
        optimiser="pose_graph" if result.pose_graph and len(g.T_ref_base) > 1 else "spanning_tree",
        stations=stations,
        links=links,
        unlinked=unlinked,
        notes=result.notes,
    )


__all__ = ["Stitch", "part_of", "stitch_captures", "stitch_document"]
