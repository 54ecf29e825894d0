"""The stages of a contact scan (thesis Alg. 4, SPEC §5.6) over the hardware Protocols.

Stages: approach (the plan's joint path, then a joint move to a standoff above the
first waypoint), couple (force-guarded along the first normal), settle (PI to the
target force), scan (per waypoint: PI normal force on the dominant axis + laser-plane
orientation correction + tangent-plane velocity toward the waypoint), transfer (lift,
move over the next segment's start and re-couple where a segment starts far from the
last one) and retract. Every period is recorded; A-scans are fired every
``ut_spacing_m`` of travel in contact. A protective stop (over-force, contact lost
past the timeout, joint/speed limit) decelerates, retracts along the normal and ends
the run with its reason; the data recorded so far is kept. A stop of the robot's own
controller (:class:`~backend.hardware.RobotStopError`: protective or emergency stop) ends
the run with its reason and no retract (the stopped arm takes no motion). Each control period, and the
free motions built from periods, are :class:`~backend.control.loop.ControlLoop`'s.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F64
from backend.hardware import HardwareError, RobotStopError
from backend.robot import ik_tcp, nearest_solution

from .checkpoint import ResumeFrom, SegmentCheckpoint, segment_standoff_m, segment_starts
from .errors import ControlError, ProtectiveStopError
from .force import PIState, normal_force_n
from .loop import ControlLoop
from .plan import PlannedTransfer, ScanPlan
from .recorder import Recorder
from .translation import along_track_distance, tangent_velocity, waypoint_reached


@dataclass
class ScanResult:
    """What a run produced.

    Attributes:
        recorder: Telemetry and A-scans.
        completed: Every waypoint was visited without a protective stop.
        stop_reason: Machine-readable reason of a protective stop, else None
            (``"protective_stop"`` / ``"emergency_stop"`` when the robot's controller
            stopped the arm).
        stop_message: Human-readable reason, else None.
        reached: (N,) True for each waypoint reached in contact.
        wall_time_s: Wall-clock duration of the run [s].
        plan: The executed plan.
    """

    recorder: Recorder
    completed: bool
    stop_reason: str | None
    stop_message: str | None
    reached: NDArray[np.bool_]
    wall_time_s: float
    plan: ScanPlan


class ContactScanner(ControlLoop):
    """Runs a :class:`ScanPlan` on a Robot with lasers and (optionally) a UT probe.

    Takes the arguments of :class:`~backend.control.loop.ControlLoop`: the robot, the
    lasers, the probe (or None), and keyword-only ``config``, ``tool``, ``on_progress``,
    ``on_state`` and ``check``.
    """

    def run(
        self,
        plan: ScanPlan,
        *,
        resume: ResumeFrom | None = None,
        on_segment: Callable[[SegmentCheckpoint], None] | None = None,
    ) -> ScanResult:
        """Execute the plan; protective stops end it early (see :class:`ScanResult`).

        Args:
            plan: The plan.
            resume: Continue an interrupted scan: retract from wherever the arm is, take
                the checked motion to the first incomplete segment, go on from there; the
                recording starts with the completed segments' (``resume.recorder``).
            on_segment: Called when a segment's (contact run's) last waypoint is reached,
                with what was recorded since the previous call (see
                :mod:`backend.control.checkpoint`); the scan goes on when it returns.
        """
        t0 = time.perf_counter()
        self._n = len(plan)
        self._plan = plan
        starts = segment_starts(plan, lift_gap_m=self.cfg.lift_gap_m)
        last_of = {b - 1: k - 1 for k, b in enumerate(starts) if k > 0}
        last_of[len(plan) - 1] = len(starts) - 1
        reached = np.zeros(len(plan), dtype=bool)
        first = 0
        if resume is not None:
            self.rec = resume.recorder
            first = resume.first_waypoint
            reached[:first] = True
        self._mark = (len(self.rec), len(self.rec.ascans))
        reason = message = None
        try:
            if resume is None:
                self._approach(plan)
                self._couple(plan, 0)
                self._settle()
            else:
                self._resume_to(plan, resume)
            for i in range(first, len(plan)):
                if i > first and plan.transfers is not None:
                    # the planner's decision: a checked transfer, else a step in contact
                    if i in plan.transfers:
                        self._planned_transfer(plan, i, plan.transfers[i])
                elif i > first and plan.segment[i] != plan.segment[i - 1]:
                    gap = float(np.linalg.norm(plan.points_base[i] - plan.points_base[i - 1]))
                    if gap > self.cfg.lift_gap_m:
                        self._transfer(plan, i)
                self._goto_waypoint(plan, i)
                reached[i] = True
                if on_segment is not None and i in last_of:
                    self._checkpoint(on_segment, last_of[i], i + 1)
        except RobotStopError as stop:
            # The controller stopped the arm itself: it takes no motion until an operator
            # clears the stop, so there is nothing to retract through.
            reason, message = stop.reason, stop.message
        except ProtectiveStopError as stop:
            reason, message = stop.reason, stop.message
            if not self._clear:
                try:
                    self._safe_retract()
                except RobotStopError as robot_stop:
                    message = f"{message}; then, while retracting: {robot_stop.message}"
        except BaseException:
            if not self._clear:
                # a dead link or a stopped arm: the original error is the one to raise
                with contextlib.suppress(HardwareError):
                    self._safe_retract()
            self._collect_shots()
            raise
        else:
            if first < len(plan):
                self._retract()  # (a resume with every segment done has retracted already)
        self._collect_shots()
        return ScanResult(
            recorder=self.rec,
            completed=reason is None,
            stop_reason=reason,
            stop_message=message,
            reached=reached,
            wall_time_s=time.perf_counter() - t0,
            plan=plan,
        )

    # --- segments and resuming -------------------------------------------------------
    def _checkpoint(
        self, on_segment: Callable[[SegmentCheckpoint], None], segment: int, next_wp: int
    ) -> None:
        """Hand what was recorded since the last checkpoint to ``on_segment``."""
        self._collect_shots()  # this segment's A-scans out of the acquisition buffer
        tel, asc = self.rec.since(*self._mark)
        self._mark = (len(self.rec), len(self.rec.ascans))
        s = self.robot.state()
        t = float(s.t_s + self.rec.t_offset_s)
        f = normal_force_n(s.wrench_tcp)
        on_segment(SegmentCheckpoint(segment, next_wp, tel, asc, s.q.copy(), t, f))

    def _resume_to(self, plan: ScanPlan, r: ResumeFrom) -> None:
        """Retract clear of the surface, then the checked motion to the standoff above the
        resumed segment's first waypoint, couple and settle there."""
        b = r.first_waypoint
        self._wp = min(b, len(plan) - 1)
        self._stage = "approach"
        self._progress("retract")
        self.resume_lift_m = self._lift_clear(segment_standoff_m(plan, b, self.cfg.standoff_m))
        if b >= len(plan):
            return
        self._progress("approach")
        self._clear = True  # retracted and at rest: a failure to plan leaves it there
        path, times = r.motion(self.robot.state().q.copy())
        self._clear = False
        self._check_at(path[0], f"resume motion to waypoint {b}", self.cfg.approach_tolerance_rad)
        self._follow(path, times, plan.speed_scale)
        self._couple(plan, b)
        self._settle()

    def _lift_clear(self, standoff_m: float) -> float:
        """Back off along the tool axis until the tcp is ``standoff_m`` clear of the surface
        (the nearest laser return; in contact: all of it); no return means farther than
        the lasers reach, so no lift. Unguarded, like a protective retract: the arm may
        start pressed onto the part. Returns the lift [m]."""
        s = self.robot.state()
        hits = self.lasers.read().points_tcp[:, 2]
        hits = hits[np.isfinite(hits)]
        clearance = float(hits.min()) if hits.size else standoff_m
        if normal_force_n(s.wrench_tcp) > self.cfg.safety.contact_force_n:
            clearance = 0.0
        lift = float(np.clip(standoff_m - clearance, 0.0, standoff_m))
        speed = self.cfg.safety.retract_speed_m_s
        if lift > 1e-4:
            twist = np.concatenate([-speed * s.T_base_tcp[:3, 2], np.zeros(3)])
            for _ in range(max(1, round(lift / speed / self.robot.control_period_s))):
                self._step(twist, compute_s=0.0, guard="none")
        self.robot.stop()
        for _ in range(int(0.5 / self.robot.control_period_s)):
            if np.max(np.abs(self._step(None, compute_s=0.0, guard="none").qd)) < 1e-4:
                break
        return lift

    # --- stages -----------------------------------------------------------------------
    def _target_pose(self, plan: ScanPlan, i: int, standoff: float) -> F64:
        """Tool pose T_base_tcp (4, 4) ``standoff`` [m] back along the tool z from waypoint
        ``i``: the plan's tool pose, else the waypoint's normal with the current tool x."""
        T: F64
        if plan.tool_poses is not None:
            T = plan.tool_poses[i].copy()
        else:
            z = -plan.normals_base[i]
            R_r = self.robot.state().T_base_tcp[:3, :3]
            x = R_r[:, 0] - np.dot(R_r[:, 0], z) * z
            if np.linalg.norm(x) < 1e-6:
                x = np.cross(z, [0.0, 0.0, 1.0])
            x /= np.linalg.norm(x)
            T = np.eye(4)
            T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
            T[:3, 3] = plan.points_base[i]
        T[:3, 3] = plan.points_base[i] - standoff * T[:3, 2]
        return T

    def _approach(self, plan: ScanPlan) -> None:
        self._progress("approach")
        if plan.approach_times is not None and len(plan.approach):
            # a planned approach: from where the robot is, along the checked path, timed
            self._check_at(plan.approach[0], "approach", self.cfg.approach_tolerance_rad * 10)
            self._follow(plan.approach, plan.approach_times, plan.speed_scale)
            if plan.standoff_m is not None:
                return  # it ends at the standoff above waypoint 0; coupling follows
        else:
            for q in plan.approach:
                self._joint_move(np.asarray(q))
        T = self._target_pose(plan, 0, self.cfg.standoff_m)
        sol = ik_tcp(T, self.tool).q[0]
        q = nearest_solution(sol, self.robot.state().q)
        if not np.all(np.isfinite(q)):
            raise ControlError(
                f"standoff pose above the first waypoint {plan.points_base[0].round(3).tolist()} "
                "is unreachable"
            )
        self._joint_move(q)

    def _couple(self, plan: ScanPlan, i: int) -> None:
        """Force-guarded move along the waypoint's inward normal until the threshold."""
        self._progress("couple")
        self._filter.reset()
        d = -plan.normals_base[i]
        p0 = self.robot.state().T_base_tcp[:3, 3].copy()
        while True:
            s = self.robot.state()
            c0 = time.perf_counter()
            if normal_force_n(s.wrench_tcp) >= self.cfg.couple_threshold_n:
                break
            if np.linalg.norm(s.T_base_tcp[:3, 3] - p0) > self.cfg.couple_max_travel_m:
                raise ProtectiveStopError(
                    "coupling_failed",
                    f"no contact within {self.cfg.couple_max_travel_m * 1e3:.0f} mm of travel "
                    f"along the normal of waypoint {i}",
                )
            twist = np.concatenate([self.cfg.couple_speed_m_s * d, self._orientation_rate(s)])
            self._step(twist, compute_s=time.perf_counter() - c0)
        self._pi = PIState()
        self._lost_s = 0.0

    def _settle(self) -> None:
        """PI to the target force in place, with orientation correction."""
        self._progress("settle")
        held = 0.0
        t_end = self.robot.state().t_s + self.cfg.settle_timeout_s
        while held < self.cfg.settle_hold_s:
            s = self.robot.state()
            c0 = time.perf_counter()
            twist = np.concatenate([self._force_velocity(s), self._orientation_rate(s)])
            s = self._step(twist, compute_s=time.perf_counter() - c0, guard="contact")
            err = abs(normal_force_n(s.wrench_tcp) - self.cfg.force.target_n)
            held = held + self.timer.mean_s if err < self.cfg.settle_tolerance_n else 0.0
            if s.t_s > t_end:
                return  # go on scanning; the force statistics will show it

    def _goto_waypoint(self, plan: ScanPlan, i: int) -> None:
        self._wp, self._seg = i, int(plan.segment[i])
        self._stage = "scan"
        if self.on_progress is not None:
            self.on_progress(i, self._n, "scan")
        target = plan.points_base[i]
        last_v: F64 | None = None
        t_end = self.robot.state().t_s + self.cfg.max_stage_s
        while True:
            s = self.robot.state()
            c0 = time.perf_counter()
            p = s.T_base_tcp[:3, 3]
            step = tangent_velocity(
                p,
                target,
                s.T_base_tcp[:3, :3],
                speed_m_s=self.cfg.speed_m_s,
                loop_mean_s=self.timer.mean_s,
            )
            along = along_track_distance(p, target, last_v) if last_v is not None else np.inf
            if waypoint_reached(step.distance_m, along, self.cfg.stop_radius_m):
                return
            twist = np.concatenate(
                [step.velocity + self._force_velocity(s), self._orientation_rate(s)]
            )
            last_v = step.velocity
            s = self._step(twist, compute_s=time.perf_counter() - c0, guard="contact")
            self._maybe_fire(s)
            if s.t_s > t_end:
                raise ProtectiveStopError("timeout", f"waypoint {i} not reached in time")

    def _lift(self, standoff_m: float | None = None) -> None:
        """Move back along tool z by the standoff (free, over-force guarded)."""
        self._progress("transfer")
        s = self.robot.state()
        T = s.T_base_tcp.copy()
        T[:3, 3] -= (self.cfg.standoff_m if standoff_m is None else standoff_m) * T[:3, 2]
        self._free_move(T)

    def _planned_transfer(self, plan: ScanPlan, i: int, tr: PlannedTransfer) -> None:
        """The planner's transfer into waypoint i: lift by its standoff, its timed joint
        path (from the lifted configuration it was checked from), couple and settle."""
        self._lift(tr.standoff_m)
        self._wp = i
        self._check_at(tr.path[0], f"transfer to waypoint {i}", self.cfg.transfer_tolerance_rad)
        self._joint_move(tr.path[0])
        self._follow(tr.path, tr.times, plan.speed_scale)
        self._couple(plan, i)
        self._settle()

    def _transfer(self, plan: ScanPlan, i: int) -> None:
        """Lift, move over the next segment's start, couple and settle.

        The move is a joint move to the standoff configuration on the branch of the
        plan's configuration for waypoint ``i`` (the planner changes the tool's yaw by up
        to π between lines; a Cartesian move would take that through ``log`` near π);
        a plan without configurations (or an unreachable standoff) moves in Cartesian space.
        """
        self._lift()
        self._wp = i
        T = self._target_pose(plan, i, self.cfg.standoff_m)
        q = np.full(6, np.nan)
        if plan.joint_path is not None:
            q = nearest_solution(ik_tcp(T, self.tool).q[0], plan.joint_path[i])
        if np.all(np.isfinite(q)):
            self._joint_move(q)
        else:
            self._free_move(T)
        self._couple(plan, i)
        self._settle()

    def _retract(self) -> None:
        """Normal end: retract along tool z to the standoff, then stop."""
        self._progress("retract")
        self._retract_motion()
