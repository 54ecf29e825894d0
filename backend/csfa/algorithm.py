"""The complete-surface-finding algorithm (thesis ch. 3, Alg. 2) over the hardware Protocols.

A flood fill lifted onto the surface: from one surface point, pop the last open point;
if an admissible configuration reaches it (IK, joint ranges, collision rule) move there
at the laser stand-off, read the three lasers, and when all three see the surface record
the point, the normal (Eq. 3.2, refined by a local quadric over nearby hits) and the time;
mark its voxel (Eq. 3.11b) visited and push the four neighbours ``P ± λ·t`` of the
Gram–Schmidt tangent frame that are not visited. The robot rules of ch. 3.4.1 choose
which open point to take (:func:`_choose`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from backend.core.arrays import F64
from backend.core.transforms import transform_points
from backend.hardware import LaserArray, Robot, RobotState
from backend.robot import UR10E, ToolCalibration, fk

from .config import CsfaConfig, CsfaResult, StopReason, laser_radius, validate
from .errors import CsfaError, CsfaInputError
from .geometry import (
    LocalFit,
    VoxelSet,
    fit_local,
    normal_from_three,
    predict_neighbour,
    tangent_frame,
)
from .motion import (
    ConfigFilter,
    blend_to,
    choose_configurations,
    move_joints,
    safe_path,
    tool_pose,
    travel,
)

ProgressFn = Callable[[int, int, float], None]
"""``(points found, open points, simulated time [s])`` after every visit."""


@dataclass(eq=False)
class _Open:
    p: F64
    n: F64
    travel: F64
    parent: LocalFit | None = None
    step: F64 | None = None
    half: bool = False


@dataclass
class _State:
    robot: Robot
    lasers: LaserArray
    tool: ToolCalibration
    cfg: CsfaConfig
    free: ConfigFilter | None
    visited: VoxelSet
    failed_set: VoxelSet
    hits: list[F64] = field(default_factory=list)
    rows: list[tuple[F64, F64, float, F64, F64]] = field(default_factory=list)
    failed: int = 0
    unreachable: int = 0
    safe_moves: int = 0
    last_dq: F64 | None = None

    @property
    def all_hits(self) -> F64:
        return np.concatenate(self.hits) if self.hits else np.zeros((0, 3))


def _read(st: _State) -> F64 | None:
    """Mean of ``reads`` laser reads at rest: hits (3, 3) [m, base], None unless all see."""
    acc = []
    for _ in range(st.cfg.reads):
        r = st.lasers.read()
        if not bool(np.all(r.valid)):
            return None
        acc.append(r.points_tcp)
        st.robot.sync()
    T = st.robot.state().T_base_tcp
    return transform_points(T, np.mean(acc, axis=0))


def _measure(st: _State, T: F64, *, partial: bool = False) -> tuple[F64, LocalFit] | None:
    """Read at the current pose ``T``; on a partial reading shift along the tool axis once
    to centre the lasers' window. Returns the hits and the local fit, or None.

    ``partial``: the reading at ``T`` is already known to be partial (read on the move):
    go straight to the shifted readings."""
    hits = None if partial else _read(st)
    if hits is None:
        r = st.lasers.read()
        v = r.valid
        nominal = st.tool.laser_range + st.cfg.standoff_m
        shifts = [float(np.mean(r.distances_m[v])) - nominal] if v.any() else [-0.003, 0.003]
        for s in shifts:
            T2 = T.copy()
            T2[:3, 3] += s * T[:3, 2]
            c = choose_configurations(T2, st.robot.state().q, st.tool, free=st.free)
            if not np.isfinite(c.motion[0]):
                continue
            move_joints(st.robot, c.q[0])
            hits = _read(st)
            if hits is not None:
                T = T2
                break
    if hits is None:
        return None
    return hits, _fit(st, hits, T)


def _measure_on_move(st: _State, q: F64, T_target: F64) -> tuple[F64, LocalFit] | None:
    """Blend onto ``q`` (the configuration of ``T_target``) without stopping, reading the
    lasers in the last ``reads`` control periods of the approach, each read placed by the
    tcp pose of its own period (the motion compensated). A partial reading on the point
    goes to :func:`_measure`'s shifted readings at rest; one lost only on the way in is
    read again at rest on the point."""
    s = st.robot.state()
    dq = q - s.q
    step = float(np.linalg.norm(T_target[:3, 3] - s.T_base_tcp[:3, 3]))
    v = np.zeros(6)
    prev, st.last_dq = st.last_dq, dq
    along = prev is not None and float(dq @ prev) > 0.9 * np.linalg.norm(dq) * np.linalg.norm(prev)
    if along and 1e-6 < step <= st.cfg.blend_max_step * st.cfg.spacing_m:
        # on a raster row (this step continues the last): pass at the cruise speed along
        # it, as the next step will likely continue it too, no joint faster than it can
        # brake in ``pass_brake_s``
        v_lim = st.cfg.pass_brake_s * UR10E.a_max
        v = dq * min(st.cfg.pass_speed_m_s / step, float(np.min(v_lim / (np.abs(dq) + 1e-12))))
    reads: list[F64] = []
    ok = [True]

    def on_sync(left: int, state: RobotState) -> None:
        if left < st.cfg.reads and ok[0]:
            r = st.lasers.read()
            ok[0] = bool(np.all(r.valid))
            if ok[0]:
                reads.append(transform_points(state.T_base_tcp, r.points_tcp))

    end, _ = blend_to(st.robot, q, v, on_sync=on_sync)
    if not ok[0] or len(reads) < st.cfg.reads:
        if bool(np.all(st.lasers.read().valid)):  # lost only on the way in: read at rest
            move_joints(st.robot, q)
            return _measure(st, st.robot.state().T_base_tcp)
        st.robot.stop()  # brake unless a retry moves the arm
        return _measure(st, end.T_base_tcp, partial=True)
    hits = np.mean(reads, axis=0)
    return hits, _fit(st, hits, end.T_base_tcp)


def _fit(st: _State, hits: F64, T: F64) -> LocalFit:
    """Eq. 3.2 over the three hits read at tcp pose ``T``, then the local quadric."""
    z = T[:3, 2]
    n3 = normal_from_three(hits, z)
    # Eq. 3.2's plane under the tool, then the quadric over this and nearby readings
    foot = T[:3, 3] + z * float((hits.mean(axis=0) - T[:3, 3]) @ z)
    radius = st.cfg.fit_radius_m or st.cfg.spacing_m + laser_radius(st.tool) + 0.005
    pool = np.concatenate([st.all_hits, hits])
    return fit_local(pool, foot, n3, radius_m=radius, reference=st.cfg.reference)


def _retry_curved(st: _State, o: _Open) -> tuple[F64, LocalFit] | None:
    """A failed visit with part of the surface in view, predicted from a fit that could not
    see the curvature across the step (hits along one line): guess a normal curvature of
    ±0.7·κ_max along the step and measure again at each guess."""
    if o.parent is None or o.step is None or not bool(np.any(st.lasers.read().valid)):
        return None
    f, d, lam = o.parent, o.step, st.cfg.spacing_m
    for kappa in (0.7 * st.cfg.kappa_max, -0.7 * st.cfg.kappa_max):
        p = f.p + lam * d - 0.5 * kappa * lam * lam * f.n
        n = f.n + kappa * lam * d
        T = tool_pose(p, n, o.travel, st.cfg.standoff_m)
        c = choose_configurations(T, st.robot.state().q, st.tool, free=st.free)
        if not np.isfinite(c.motion[0]):
            continue
        move_joints(st.robot, c.q[0])
        got = _measure(st, st.robot.state().T_base_tcp)
        if got is not None:
            return got
    return None


def _record(st: _State, hits: F64, fit: LocalFit) -> list[_Open]:
    """Record a found point and return its unvisited neighbours in push order."""
    state = st.robot.state()
    st.rows.append((fit.p, fit.n, float(state.t_s), hits, state.q.copy()))
    st.hits.append(hits)
    st.visited.add(fit.p)
    u, v = tangent_frame(fit.n, st.cfg.reference)
    out = []
    # pushed last = popped first: +u is the preferred (raster) direction, then −u, then rows
    for d in (-v, v, -u, u):
        p, n = predict_neighbour(fit, d, st.cfg.spacing_m)
        if p not in st.visited and p not in st.failed_set:
            # tool x stays on the reference: a step never spins the wrist
            out.append(_Open(p, n, np.asarray(st.cfg.reference, dtype=np.float64), fit, d))
    return out


def _choose(st: _State, open_list: list[_Open]) -> tuple[_Open, F64, bool] | None:
    """Ch. 3.4.1: from the top of the stack down, the first open point whose smallest joint
    motion is within the limit (the others stay: pushed back); when only large motions
    remain, the smallest, travelled through a safe point. Visited points and points no
    admissible configuration reaches leave the list. Returns (point, q, via_safe_point)."""
    while open_list:
        window: list[_Open] = []
        i = len(open_list) - 1
        while i >= 0 and len(window) < st.cfg.lookahead:
            o = open_list[i]
            if not o.half and (o.p in st.visited or o.p in st.failed_set):
                del open_list[i]
            else:
                window.append(o)
            i -= 1
        if not window:
            continue
        T = np.stack([tool_pose(o.p, o.n, o.travel, st.cfg.standoff_m) for o in window])
        c = choose_configurations(T, st.robot.state().q, st.tool, free=st.free)
        reachable = np.isfinite(c.motion)
        for o, ok in zip(window, reachable, strict=True):
            if not ok:
                open_list.remove(o)
                st.unreachable += 1
        small = np.flatnonzero(reachable & (c.motion <= st.cfg.max_joint_step_rad))
        if small.size:
            j = int(small[0])
        elif reachable.any():
            j = int(np.argmin(c.motion))
        else:
            continue
        open_list.remove(window[j])
        return window[j], c.q[j], small.size == 0
    return None


def _go(st: _State, q: F64, T_target: F64, via_safe: bool) -> None:
    """Move to ``q`` (the configuration of ``T_target``), through a safe point if asked."""
    if via_safe:
        s = st.robot.state()
        path = safe_path(
            s.q, s.T_base_tcp, T_target, st.tool, height_m=st.cfg.safe_height_m, free=st.free
        )
        if path is not None:
            st.safe_moves += 1
            travel(st.robot, path)
            return
    move_joints(st.robot, q)


def _start(st: _State, p0: F64, n0: F64) -> tuple[F64, LocalFit]:
    """Reach the operator's start point from above, measure, align with the measured normal
    and measure again."""
    T = tool_pose(p0, n0, st.cfg.reference, st.cfg.standoff_m)
    c = choose_configurations(T, st.robot.state().q, st.tool, free=st.free)
    if not np.isfinite(c.motion[0]):
        raise CsfaInputError(
            f"start point {np.round(p0, 4).tolist()} is out of reach: no admissible "
            "configuration puts the tool on it along the given normal",
            field="start_point",
        )
    _go(st, c.q[0], T, via_safe=True)
    got = None
    for _ in range(3):
        got = _measure(st, st.robot.state().T_base_tcp)
        if got is None:
            break
        T = tool_pose(got[1].p, got[1].n, st.cfg.reference, st.cfg.standoff_m)
        c = choose_configurations(T, st.robot.state().q, st.tool, free=st.free)
        if not np.isfinite(c.motion[0]):
            break
        move_joints(st.robot, c.q[0])
    if got is None:
        raise CsfaInputError(
            f"start point {np.round(p0, 4).tolist()} is off the part: the lasers see no "
            f"surface within {st.tool.laser_range_tolerance * 1e3:.0f} mm of their "
            f"{st.tool.laser_range * 1e3:.0f} mm range there",
            field="start_point",
        )
    return got


def run_csfa(
    robot: Robot,
    lasers: LaserArray,
    tool: ToolCalibration,
    start_point: ArrayLike,
    *,
    start_normal: ArrayLike = (0.0, 0.0, 1.0),
    config: CsfaConfig | None = None,
    free: ConfigFilter | None = None,
    on_progress: ProgressFn | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> CsfaResult:
    """Discover the reachable surface from one point (Alg. 2 with the ch. 3.4.1 rules).

    Args:
        robot: The arm (joint position commands; its controller time is the clock).
        lasers: The tool's three lasers.
        tool: Tool calibration (tcp, lasers, probe face).
        start_point: The operator's first surface point (3,) [m, base].
        start_normal: Approximate outward normal there (3,) (the approach direction).
        config: Settings.
        free: Collision rule on configurations (e.g. robot + tool against the known cell).
        on_progress: Called after every visit.
        should_stop: Polled after every visit; True ends the run as ``cancelled``.

    Returns:
        The points found. A run whose lasers lose the surface stops there
        (``surface_lost``), lifts the tool off and keeps what it found.

    Raises:
        CsfaInputError: Bad settings, or a start point out of reach or off the part.
    """
    cfg = config or CsfaConfig()
    w = validate(cfg, tool)
    st = _State(robot, lasers, tool, cfg, free, VoxelSet(w), VoxelSet(w))
    p0 = np.asarray(start_point, dtype=np.float64)
    n0 = np.asarray(start_normal, dtype=np.float64)
    hits, fit = _start(st, p0, n0 / np.linalg.norm(n0))
    open_list = _record(st, hits, fit)
    reason: StopReason = "complete"
    streak = 0
    while True:
        if len(st.rows) >= cfg.max_points:
            reason = "max_points"
            break
        if robot.state().t_s >= cfg.max_sim_time_s:
            reason = "max_time"
            break
        if should_stop is not None and should_stop():
            reason = "cancelled"
            break
        pick = _choose(st, open_list)
        if pick is None:
            break
        o, q, via_safe = pick
        T = tool_pose(o.p, o.n, o.travel, cfg.standoff_m)
        if cfg.measure_on_move and not via_safe:
            got = _measure_on_move(st, q, T)
        else:
            _go(st, q, T, via_safe)
            got = _measure(st, robot.state().T_base_tcp)
        if got is None:
            got = _retry_curved(st, o)
        if got is None:
            st.failed += 1
            st.failed_set.add(o.p)
            if o.parent is not None and o.step is not None and not o.half:
                # the edge is within a step: try half a step (skirts edges and holes at λ/2)
                p, n = predict_neighbour(o.parent, o.step, 0.5 * cfg.spacing_m)
                near = np.min(np.linalg.norm(np.array([r[0] for r in st.rows]) - p, axis=1))
                if near > 0.4 * cfg.spacing_m:
                    open_list.append(_Open(p, n, o.travel, o.parent, o.step, half=True))
            streak += 1
            if streak >= cfg.lost_after and not _still_sees(st):
                reason = "surface_lost"
                break
            streak = 0 if streak >= cfg.lost_after else streak
        else:
            streak = 0
            found = _record(st, *got)
            if not o.half:  # a half step fills in at an edge; its neighbours are the grid's
                open_list.extend(found)
        if on_progress is not None:
            on_progress(len(st.rows), len(open_list), float(robot.state().t_s))
    _lift_off(st)
    return _result(st, reason, w)


def _still_sees(st: _State) -> bool:
    """Go back to the last found point's recorded pose and read: False when the lasers see
    nothing where they saw the surface before."""
    q = st.rows[-1][4]
    s = st.robot.state()
    T = fk(q)[0] @ st.tool.T_flange_tcp
    far = float(np.max(np.abs(q - s.q))) > st.cfg.max_joint_step_rad
    _go(st, q, T, via_safe=far)
    return _read(st) is not None


def _lift_off(st: _State) -> None:
    """Stop and lift the tool off along its axis (the safe end of every run)."""
    st.robot.stop()
    for _ in range(50):
        st.robot.sync()
    s = st.robot.state()
    T = s.T_base_tcp.copy()
    T[:3, 3] -= st.cfg.safe_height_m * T[:3, 2]
    c = choose_configurations(T, s.q, st.tool, free=st.free)
    if np.isfinite(c.motion[0]):
        try:
            move_joints(st.robot, c.q[0])
        except CsfaError:
            st.robot.stop()


def _result(st: _State, reason: StopReason, w: float) -> CsfaResult:
    rows = st.rows
    return CsfaResult(
        p=np.array([r[0] for r in rows]).reshape(-1, 3),
        n=np.array([r[1] for r in rows]).reshape(-1, 3),
        t=np.array([r[2] for r in rows], dtype=np.float64),
        hits=np.array([r[3] for r in rows]).reshape(-1, 3, 3),
        q=np.array([r[4] for r in rows]).reshape(-1, 6),
        stopped_because=reason,
        sim_time_s=float(st.robot.state().t_s),
        voxel_m=w,
        spacing_m=st.cfg.spacing_m,
        failed=st.failed,
        unreachable=st.unreachable,
        safe_moves=st.safe_moves,
    )


def refine(result: CsfaResult, *, radius_m: float, reference: ArrayLike = (1, 0, 0)) -> CsfaResult:
    """Refit every point's position and normal to the quadric over all hits around it
    (both sides of the fill, not only the hits found before it)."""
    if len(result.p) == 0:
        return result
    pool = result.hits.reshape(-1, 3)
    p, n = result.p.copy(), result.n.copy()
    for i in range(len(p)):
        f = fit_local(pool, p[i], n[i], radius_m=radius_m, reference=reference)
        f = fit_local(pool, f.p, f.n, radius_m=radius_m, reference=reference)
        p[i], n[i] = f.p, f.n
    return CsfaResult(**{**result.__dict__, "p": p, "n": n})
