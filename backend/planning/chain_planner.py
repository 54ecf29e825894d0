"""The chains-and-transfers search over the kept waypoints (thesis Alg. 3, extended).

Owns :class:`_ChainPlanner` and the :class:`Chain` it produces. From the first waypoint
the operator's strategy picks a start whose approach exists; each chain is checked (every
in-contact step's joint line with the contact patch moving with the tcp; every lift
between segments as a lift–move–descend transfer) and where it breaks Alg. 3 is applied
again to the rest from the free configurations of the next waypoint, joined to the
previous chain by a reconfiguration transfer (backing up to a waypoint where the arm can
lift off when needed). Configurations are (6,) joint angles [rad]; poses (4, 4) T_base_tcp.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F64
from backend.robot import RobotDescription

from .chains import StartCandidate, StepTable, _starts, branch_of, greedy_chains, start_order
from .collision import CollisionChecker
from .motion import step_displacement
from .transfers import STANDOFF_FACTORS, Transfer, TransferKind, connect_lifts, free_lift

START_SKIP = 25
"""First waypoints left out, one by one, when no approach reaches any of their start
configurations, while ``START_BUDGET_S`` lasts: at most this many or half the
waypoints, whichever is more."""
START_BUDGET_S = 6.0
"""Time [s] the search for a first waypoint with an approach may take."""
BACKTRACK = 40
"""Waypoints a chain may give back to end where the arm can lift off for a transfer."""


@dataclass(frozen=True)
class Chain:
    """A run of consecutive kept waypoints planned by one Alg. 3 chain.

    Attributes:
        first: Position of its first waypoint in the kept waypoints.
        count: Number of waypoints.
        branch: IK branch of its first configuration.
        gen_count: GenCount of its start before the chain was checked.
        cost: Summed joint-space step length over its waypoints [rad].
    """

    first: int
    count: int
    branch: int
    gen_count: int
    cost: float


@dataclass
class _Steps:
    """How the executor gets from kept waypoint k − 1 to k (arrays over K, entry 0 unused).

    ``contact``: the step is made in contact (same segment, or a new segment whose start
    lies within the lift gap); the others are line transfers.
    """

    contact: NDArray[np.bool_]
    same_segment: NDArray[np.bool_]


def _classify(
    idx: NDArray[np.int64], seg: NDArray[np.int64], points: F64, lift_gap_m: float
) -> _Steps:
    """How each step between kept waypoints ``idx`` (K,) is made: in contact within a
    raster segment ``seg`` (per raster waypoint) or across a gap of at most ``lift_gap_m``
    [m] between the waypoints ``points`` (M, 3) [m]; the rest are transfers."""
    same = np.r_[False, (np.diff(idx) == 1) & (np.diff(seg[idx]) == 0)]
    gap = np.r_[0.0, np.linalg.norm(np.diff(points[idx], axis=0), axis=1)]
    contact = same | (gap <= lift_gap_m)
    contact[0] = False
    return _Steps(contact=contact, same_segment=same)


class _ChainPlanner:
    """The chains-and-transfers search over the kept waypoints (see the module docstring)."""

    def __init__(
        self,
        *,
        T: F64,
        qs: F64,
        fs: NDArray[np.bool_],
        steps: _Steps,
        checker: CollisionChecker,
        L: float,
        standoff_m: float,
        contact_res: float,
        free_res: float,
        rrt_time_s: float,
        rrt_budget_s: float,
        seed: int,
        robot: RobotDescription,
        speed_scale: float,
    ) -> None:
        self.T, self.qs, self.fs, self.steps = T, qs, fs, steps
        self.checker, self.L, self.robot = checker, L, robot
        self.standoff_m, self.contact_res, self.free_res = standoff_m, contact_res, free_res
        self.rrt_time_s, self.rrt_left_s, self.seed = rrt_time_s, rrt_budget_s, seed
        self.speed_scale = speed_scale
        K = T.shape[0]
        self.table = StepTable.build(qs, fs)
        self.path = np.full((K, 6), np.nan)
        self.dropped = np.zeros(K, dtype=bool)
        self.drop_detail: dict[int, str] = {}
        self.chains: list[Chain] = []
        self.transfers: list[Transfer] = []
        self.candidates: list[StartCandidate] = []
        self.chosen = 0
        self.stats: dict[str, float] = {
            "rrt_calls": 0,
            "transfer_checks": 0,
            "contact_steps": 0,
            "contact_states_checked": 0,
            "backtracked": 0,
        }
        self._lifts: dict[tuple[int, float, bytes], F64 | None] = {}
        self._excluded: dict[int, set[int]] = {}

    # -- transfers ------------------------------------------------------------------
    def _lift(self, k: int, q: F64, factor: float) -> F64 | None:
        """The free lift at waypoint k from configuration q (cached), or None."""
        key = (k, factor, np.round(q, 9).tobytes())
        if key not in self._lifts:
            self._lifts[key] = free_lift(
                self.checker,
                self.T[k],
                q,
                self.standoff_m * factor,
                resolution_rad=self.free_res,
                robot=self.robot,
            )
        return self._lifts[key]

    def _can_lift(self, k: int) -> bool:
        """True when the arm can lift off at kept waypoint k (any standoff factor)."""
        return any(self._lift(k, self.path[k], f) is not None for f in STANDOFF_FACTORS)

    def _transfer(self, a: int, qa: F64, b: int, qb: F64, kind: TransferKind) -> Transfer | None:
        """A checked transfer from waypoint a to b (each factor of the standoff in turn)."""
        for f in STANDOFF_FACTORS:
            up_a = self._lift(a, qa, f)
            if up_a is None:
                continue
            up_b = self._lift(b, qb, f)
            if up_b is None:
                continue
            t = time.perf_counter()
            tr = connect_lifts(
                self.checker,
                up_a,
                up_b,
                before=b,
                kind=kind,
                standoff_m=self.standoff_m * f,
                resolution_rad=self.free_res,
                rrt_time_s=min(self.rrt_time_s, max(self.rrt_left_s, 0.0)),
                seed=self.seed + b,
                robot=self.robot,
                speed_scale=self.speed_scale,
            )
            dt = time.perf_counter() - t
            self.stats["transfer_checks"] += 1
            if dt > 0.05:  # only RRT-Connect takes this long
                self.rrt_left_s -= dt
            if tr is not None:
                self.stats["rrt_calls"] += int(tr.used_rrt)
                return tr
        return None

    def _back_up(self, last: int) -> int:
        """The last waypoint of the current chain where the arm can lift off, looking back
        at most :data:`BACKTRACK` waypoints (not before the chain's first or past a
        transfer); the waypoints after it are un-planned. −1 when there is none."""
        chain = self.chains[-1]
        floor = max(chain.first, last - BACKTRACK)
        floor = max([floor, *(t.before for t in self.transfers if t.before <= last)])
        k = last
        while k >= floor and not self._can_lift(k):
            k -= 1
        if k < floor:
            return -1
        if k < last:
            # the next chain must leave on another branch: this one leads into the dead end
            for j in range(k + 1, last + 1):
                b = branch_of(self.path[j][None], self.qs[j])[0]
                self._excluded[j] = {int(b)} if b >= 0 else set()
            self.path[k + 1 : last + 1] = np.nan
            steps = np.linalg.norm(np.diff(self.path[chain.first : k + 1], axis=0), axis=1)
            self.chains[-1] = Chain(
                chain.first, k + 1 - chain.first, chain.branch, chain.gen_count, float(steps.sum())
            )
            self.stats["backtracked"] += last - k
        return k

    # -- checking a chain ------------------------------------------------------------
    def _contact_steps_free(self, first: int, chain: F64) -> NDArray[np.bool_]:
        """(n,) for each step into chain position j ≥ 1 made in contact: its joint line is
        free (the patch moving with the tcp); True for the other steps.

        A step is cut into ⌈D / margin⌉ equal parts, D the bound on how far any robot
        point moves along it (:func:`~backend.planning.motion.step_displacement`), and the
        states between the parts are checked: both ends of every part are then clear by
        the margin and no point of a part is farther than half the margin from an end.
        """
        n = chain.shape[0]
        ok = np.ones(n, dtype=bool)
        if n < 2:
            return ok
        pos = first + np.arange(1, n)
        contact = self.steps.contact[pos]
        D = step_displacement(self.checker, chain)
        parts = np.maximum(np.ceil(D / self.checker.margin_m).astype(np.int64), 1)
        need = np.nonzero(contact & (parts > 1))[0]
        self.stats["contact_steps"] += int(contact.sum())
        self.stats["contact_states_checked"] += int((parts[need] - 1).sum())
        if need.size == 0:
            return ok
        P = self.T[:, :3, 3]
        k = parts[need]
        owner = np.repeat(need, k - 1)
        frac = (np.arange(owner.size) - np.repeat(np.cumsum(k - 1) - (k - 1), k - 1) + 1) / (
            np.repeat(k, k - 1)
        )
        qa, qb = chain[owner], chain[owner + 1]
        states = qa + frac[:, None] * (qb - qa)
        pa, pb = P[first + owner], P[first + owner + 1]
        patch = pa + frac[:, None] * (pb - pa)
        hit = ~self.checker.free(states, patch_centers=patch)
        ok[np.unique(owner[hit]) + 1] = False
        return ok

    def _verify(self, first: int, chain: F64) -> tuple[int, list[Transfer]]:
        """How many waypoints of a greedy chain hold, and the line transfers inside them."""
        n = chain.shape[0]
        slide_ok = self._contact_steps_free(first, chain)
        out: list[Transfer] = []
        for j in range(1, n):
            k = first + j
            if self.steps.contact[k] and slide_ok[j]:
                continue
            # a lift between segments, or a blocked in-contact step: transfer in the air
            tr = self._transfer(k - 1, chain[j - 1], k, chain[j], "line")
            if tr is None:
                return j, out
            out.append(tr)
        return n, out

    # -- the search ------------------------------------------------------------------
    def _chains_from(
        self, pos: int, ref: F64 | None, canonical: bool
    ) -> tuple[F64, NDArray[np.int64], NDArray[np.int64], F64, F64]:
        """Alg. 3 from kept waypoint ``pos``: its start configurations (S, 6) (nearest
        ``ref``, and canonical ones when ``canonical``), their branches (S,), GenCount
        (S,), Cost (S,) [rad] and chains (S, K − pos, 6) [rad]."""
        fs0 = self.fs[pos].copy()
        for b in self._excluded.get(pos, ()):
            fs0[b] = False
        if not fs0.any():
            z = np.zeros((0, 6))
            e = np.zeros(0, np.int64)
            return z, e, e, np.zeros(0), np.zeros((0, self.T.shape[0] - pos, 6))
        starts, branches = _starts(self.qs[pos], fs0, ref, self.robot, canonical=canonical)
        held = self.steps.contact[pos:].copy()
        held[0] = True
        tab = StepTable(self.table.next[pos:], self.table.delta[pos:], self.table.length[pos:])
        gen, cost, paths = greedy_chains(
            self.qs[pos:], self.fs[pos:], starts, self.L, held=held, robot=self.robot, table=tab
        )
        return starts, branches, gen, cost, paths

    def run(
        self,
        strategy: str,
        q_current: F64 | None,
        accept_start: Callable[[F64, F64], bool] | None,
    ) -> None:
        """Plan every kept waypoint: chains, the transfers between them, drops.

        Args:
            strategy: The operator's start strategy for the first chain.
            q_current: (6,) the configuration now [rad], or None.
            accept_start: Accepts a first configuration (6,) and pose (4, 4), or None.
        """
        K = self.T.shape[0]
        pos = 0
        last = -1  # position of the last planned waypoint
        skipped = 0  # first waypoints left out because no approach reaches them
        t_start = time.perf_counter()
        while pos < K:
            first_chain = last < 0
            ref = q_current if first_chain else self.path[last]
            starts, branches, gen, cost, paths = self._chains_from(pos, ref, first_chain)
            if starts.shape[0] == 0:
                self.dropped[pos] = True
                self.drop_detail[pos] = (
                    "reachable only on an IK branch that leads into a dead end (the arm "
                    "cannot lift off before that chain breaks)"
                )
                pos += 1
                continue
            cands = [
                StartCandidate(starts[k], int(branches[k]), int(gen[k]), float(cost[k]))
                for k in range(starts.shape[0])
            ]
            if first_chain:
                order = start_order(cands, strategy, q_current)
                chosen = None
                for c in order:
                    if accept_start is None or accept_start(starts[c], self.T[pos]):
                        chosen = int(c)
                        break
                    if time.perf_counter() - t_start > START_BUDGET_S:
                        break
                if (
                    chosen is None
                    and pos + 1 < K
                    and time.perf_counter() - t_start < START_BUDGET_S
                    and skipped < max(START_SKIP, K // 2)
                ):
                    # no approach reaches this waypoint: start the scan at a later one
                    skipped += 1
                    self.dropped[pos] = True
                    self.drop_detail[pos] = (
                        "no approach from the capture configuration reaches any of its "
                        "configurations (the scan starts at a later waypoint)"
                    )
                    pos += 1
                    continue
                if chosen is None:
                    chosen = int(order[0])  # no approach: the plan says so, the scan refuses it
                self.candidates, self.chosen = cands, chosen
            else:
                src = last if self._can_lift(last) else self._back_up(last)
                if src < 0:
                    # the arm cannot leave the chain: nothing after it is reachable from here
                    for k in range(pos, K):
                        self.dropped[k] = True
                        self.drop_detail[k] = (
                            f"the arm cannot lift off near kept waypoint {last} to reach it"
                        )
                    break
                if src != last:
                    last, pos = src, src + 1
                    continue  # plan the next chain from the waypoint after src
                order = start_order(cands, "longest", ref)
                chosen = None
                for c in order[:4]:
                    tr = self._transfer(last, self.path[last], pos, starts[c], "reconfiguration")
                    if tr is not None:
                        self.transfers.append(tr)
                        chosen = int(c)
                        break
                if chosen is None:
                    self.dropped[pos] = True
                    self.drop_detail[pos] = (
                        "no collision-free transfer from the previous waypoint reaches any "
                        "of its configurations"
                    )
                    pos += 1
                    continue
            n = int(gen[chosen])
            chain = paths[chosen, :n]
            n_ok, line_transfers = self._verify(pos, chain)
            self.path[pos : pos + n_ok] = chain[:n_ok]
            self.transfers.extend(line_transfers)
            steps = np.linalg.norm(np.diff(chain[:n_ok], axis=0), axis=1)
            self.chains.append(Chain(pos, n_ok, int(branches[chosen]), n, float(steps.sum())))
            last = pos + n_ok - 1
            pos += n_ok
