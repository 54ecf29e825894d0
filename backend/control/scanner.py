"""The contact-scan loop (thesis Alg. 4, SPEC §5.6) over the hardware Protocols.

Stages: approach (the plan's joint path, then a joint move to a standoff above the
first waypoint), couple (force-guarded along the first normal), settle (PI to the
target force), scan (per waypoint: PI normal force on the dominant axis + laser-plane
orientation correction + tangent-plane velocity toward the waypoint), transfer (lift,
move over the next segment's start and re-couple where a segment starts far from the
last one) and retract. Every period is recorded; A-scans are fired every
``ut_spacing_m`` of travel in contact. A protective stop (over-force, contact lost
past the timeout, joint/speed limit) decelerates, retracts along the normal and ends
the run with its reason; the data recorded so far is kept.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from backend.core.transforms import so3_log
from backend.hardware import LaserArray, LaserReading, Robot, RobotState, UltrasonicProbe
from backend.robot import UR10E, ik_tcp, load_tool_calibration, nearest_solution

from .acquisition import TriggeredProbe
from .errors import ControlError, ProtectiveStopError
from .force import ForceGains, PIState, compliant_velocity, normal_force_n, pi_force_step
from .laser_filter import LaserPlaneFilter, angle_between
from .orientation import (
    damped_angular_velocity,
    laser_plane_normal_tcp,
    normal_correction,
)
from .plan import ScanPlan
from .recorder import Recorder
from .safety import SafetyLimits, check_limits
from .timing import LoopTimer
from .translation import along_track_distance, tangent_velocity, waypoint_reached

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class ScanConfig:
    """Scan execution parameters (SI).

    Attributes:
        speed_m_s: Target tcp speed s [m/s] (SPEC: up to 0.03).
        stop_radius_m: Waypoint stop radius r [m].
        standoff_m: Approach/transfer standoff above the surface [m].
        couple_speed_m_s: Force-guarded coupling speed [m/s].
        couple_threshold_n: Force that ends the coupling move [N].
        couple_max_travel_m: Coupling gives up after this travel [m].
        settle_tolerance_n: Settle ends when within this of the target...
        settle_hold_s: ...for this long [s].
        settle_timeout_s: Longest settle [s].
        force: PI force gains and target.
        safety: Protective-stop limits.
        orientation_gain: Damping factor of ω̂ (thesis 0.5).
        laser_jump_deg: Laser-plane normals that jump more than this from the last
            accepted one are ignored until confirmed (``LaserPlaneFilter``) [deg].
        hold_fallback_deg: While the orientation is held (fewer than 3 plausible laser
            returns), steer toward the plan's tool axis once farther than this [deg].
        max_angular_rate_rad_s: Angular speed limit [rad/s].
        ut_spacing_m: Fire the UT probe every this much travel in contact [m].
        lift_gap_m: Segment starts farther than this from the last waypoint are
            reached by lifting off and re-coupling [m].
        free_speed_m_s: Speed of free Cartesian moves [m/s].
        approach_tolerance_rad: Joint-space tolerance of approach waypoints [rad].
        transfer_tolerance_rad: Largest joint deviation from a planned transfer's first
            configuration after the lift [rad]: in contact the tool turns onto the surface
            normal the lasers measure, a few degrees from the planned one (the cloud's
            normal estimate), and the force control moves it along its axis.
        max_stage_s: Time limit of any single motion stage [s] (simulated time).
        check_every: Periods between calls of the cancellation check.
    """

    speed_m_s: float = 0.03
    stop_radius_m: float = 0.001
    standoff_m: float = 0.02
    couple_speed_m_s: float = 0.01
    couple_threshold_n: float = 10.0
    couple_max_travel_m: float = 0.08
    settle_tolerance_n: float = 2.0
    settle_hold_s: float = 0.1
    settle_timeout_s: float = 2.0
    force: ForceGains = field(default_factory=ForceGains)
    safety: SafetyLimits = field(default_factory=SafetyLimits)
    orientation_gain: float = 0.5
    laser_jump_deg: float = 1.0
    hold_fallback_deg: float = 2.0
    max_angular_rate_rad_s: float = 1.0
    ut_spacing_m: float = 0.003
    lift_gap_m: float = 0.03
    free_speed_m_s: float = 0.1
    approach_tolerance_rad: float = 1e-3
    transfer_tolerance_rad: float = 0.15
    max_stage_s: float = 60.0
    check_every: int = 50


@dataclass
class ScanResult:
    """What a run produced.

    Attributes:
        recorder: Telemetry and A-scans.
        completed: Every waypoint was visited without a protective stop.
        stop_reason: Machine-readable reason of a protective stop, else None.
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


ProgressFn = Callable[[int, int, str], None]
StateFn = Callable[[RobotState, float], None]


class ContactScanner:
    """Runs a :class:`ScanPlan` on a Robot with lasers and (optionally) a UT probe.

    Args:
        robot: The arm (its ``wrench_tcp`` is the F/T reading).
        lasers: The three laser distance sensors.
        probe: UT probe fired along the path, or None.
        config: Parameters.
        tool: Tool calibration name (for the IK of the standoff pose).
        on_progress: Called with (waypoint index, waypoint count, stage) on changes.
        on_state: Called every period with the state and the pressing force [N].
        check: Called every ``config.check_every`` periods; an exception it raises
            retracts the tool and propagates (job cancellation).
    """

    def __init__(
        self,
        robot: Robot,
        lasers: LaserArray,
        probe: UltrasonicProbe | None = None,
        *,
        config: ScanConfig | None = None,
        tool: str = "cw_probe",
        on_progress: ProgressFn | None = None,
        on_state: StateFn | None = None,
        check: Callable[[], None] | None = None,
    ) -> None:
        self.robot = robot
        self.lasers = lasers
        self.probe = probe
        self.cfg = config or ScanConfig()
        self.tool = load_tool_calibration(tool)
        self.on_progress = on_progress
        self.on_state = on_state
        self.check = check
        self.timer = LoopTimer(robot.control_period_s)
        self.rec = Recorder()
        self._pi = PIState()
        self._lost_s = 0.0
        self._wp = 0
        self._seg = 0
        self._n = 0
        self._stage = "approach"
        self._last_fire: F64 | None = None
        self._cycles = 0
        self._laser: LaserReading | None = None
        self._triggered = isinstance(probe, TriggeredProbe)
        self._filter = LaserPlaneFilter(math.radians(self.cfg.laser_jump_deg))
        self._plan: ScanPlan | None = None
        self._shots: list[tuple[float, int, int]] = []

    # --- public -----------------------------------------------------------------------
    def run(self, plan: ScanPlan) -> ScanResult:
        """Execute the plan; protective stops end it early (see :class:`ScanResult`)."""
        t0 = time.perf_counter()
        self._n = len(plan)
        self._plan = plan
        reached = np.zeros(len(plan), dtype=bool)
        reason = message = None
        try:
            self._approach(plan)
            self._couple(plan, 0)
            self._settle()
            for i in range(len(plan)):
                if i > 0 and plan.transfers is not None:
                    # the planner's decision: a checked transfer, else a step in contact
                    if i in plan.transfers:
                        self._planned_transfer(plan, i, plan.transfers[i])
                elif i > 0 and plan.segment[i] != plan.segment[i - 1]:
                    gap = float(np.linalg.norm(plan.points_base[i] - plan.points_base[i - 1]))
                    if gap > self.cfg.lift_gap_m:
                        self._transfer(plan, i)
                self._goto_waypoint(plan, i)
                reached[i] = True
        except ProtectiveStopError as stop:
            reason, message = stop.reason, stop.message
            self._safe_retract()
        except BaseException:
            self._safe_retract()
            self._collect_shots()
            raise
        else:
            self._retract()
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

    # --- one period -------------------------------------------------------------------
    def _progress(self, stage: str) -> None:
        if stage != self._stage:
            self._stage = stage
            if self.on_progress is not None:
                self.on_progress(self._wp, self._n, stage)

    def _step(self, twist: F64 | None, *, compute_s: float, guard: str = "free") -> RobotState:
        """Send a twist (None: keep the last command), wait a period, read, record, check.

        ``guard``: ``"free"`` checks over-force only; ``"contact"`` all limits.
        """
        prev = self.robot.state()
        if twist is not None:
            self.robot.command_tcp_velocity(twist)
        s = self.robot.sync()
        self.timer.add(s.t_s - prev.t_s)
        self._laser = self.lasers.read()
        f = normal_force_n(s.wrench_tcp)
        contact = f > self.cfg.safety.contact_force_n
        self._lost_s = 0.0 if contact else self._lost_s + (s.t_s - prev.t_s)
        self.rec.add(
            s,
            self._laser,
            contact=contact,
            waypoint=self._wp,
            stage=self._stage,
            twist=np.zeros(6) if twist is None else twist,
            compute_s=compute_s,
        )
        if self.on_state is not None:
            self.on_state(s, f)
        self._cycles += 1
        if self.check is not None and self._cycles % self.cfg.check_every == 0:
            self.check()
        lim = self.cfg.safety
        if guard == "contact":
            v = (s.T_base_tcp[:3, 3] - prev.T_base_tcp[:3, 3]) / max(s.t_s - prev.t_s, 1e-9)
            hit = check_limits(
                force_n=f,
                q=s.q,
                qd=s.qd,
                tcp_speed_m_s=math.sqrt(float(np.dot(v, v))),
                lost_for_s=self._lost_s,
                limits=lim,
            )
            if hit is not None:
                raise ProtectiveStopError(*hit)
        elif guard == "free" and f > lim.max_force_n:
            raise ProtectiveStopError(
                "over_force", f"force {f:.1f} N above the limit {lim.max_force_n:g} N"
            )
        return s

    def _orientation_rate(self, s: RobotState) -> F64:
        """ω̂ from the laser plane and the plan's yaw; with fewer than three plausible
        returns the normal is held unless the tool is more than ``hold_fallback_deg`` off
        the plan's tool axis.

        The lasers fix the tool axis; the turn about it follows the plan's tool x (the
        pose the planner checked), so the tool does not drift in yaw along a sweep.
        """
        R = s.T_base_tcp[:3, :3]
        n_tcp = None if self._laser is None else laser_plane_normal_tcp(self._laser.points_tcp)
        if n_tcp is not None and not self._filter.accept(R @ n_tcp):
            n_tcp = None
        if n_tcp is None:
            n_plan = self._planned_normal()
            if n_plan is not None and angle_between(R[:, 2], -n_plan) > math.radians(
                self.cfg.hold_fallback_deg
            ):
                n_tcp = R.T @ n_plan
        w = np.zeros(3) if n_tcp is None else normal_correction(R, n_tcp)
        w = w + self._yaw_error(R) * R[:, 2]
        if not w.any():
            return w
        return damped_angular_velocity(
            w,
            self.timer.mean_s,
            self.timer.std_s,
            gain=self.cfg.orientation_gain,
            max_rate_rad_s=self.cfg.max_angular_rate_rad_s,
        )

    def _yaw_error(self, R: F64) -> float:
        """Turn [rad] about the current tool z from its x to the plan's tool x for the
        current waypoint. Only for plans whose in-contact steps the planner checked
        (version 2: continuous yaw along the snake); 0 for others, which hold the yaw."""
        p = self._plan
        if p is None or p.tool_poses is None or p.transfers is None or self._wp >= len(p):
            return 0.0
        z = R[:, 2]
        xp = p.tool_poses[self._wp][:3, 0]
        xp = xp - float(np.dot(xp, z)) * z
        if float(np.dot(xp, xp)) < 1e-12:
            return 0.0
        x = R[:, 0]
        return math.atan2(float(np.dot(z, np.cross(x, xp))), float(np.dot(x, xp)))

    def _planned_normal(self) -> F64 | None:
        """Outward normal (3,) the plan gives for the current waypoint (tool poses first)."""
        p = self._plan
        if p is None or self._wp >= len(p):
            return None
        if p.tool_poses is not None:
            return -p.tool_poses[self._wp][:3, 2]
        return p.normals_base[self._wp]

    def _force_velocity(self, s: RobotState) -> F64:
        f = normal_force_n(s.wrench_tcp)
        v, self._pi = pi_force_step(f, self._pi, self.timer.mean_s, self.cfg.force)
        return compliant_velocity(v, s.T_base_tcp[:3, 2])

    def _maybe_fire(self, s: RobotState) -> None:
        if self.probe is None or normal_force_n(s.wrench_tcp) <= self.cfg.safety.contact_force_n:
            return
        p = s.T_base_tcp[:3, 3]
        if (
            self._last_fire is not None
            and float(np.dot(p - self._last_fire, p - self._last_fire)) < self.cfg.ut_spacing_m**2
        ):
            return
        self._last_fire = p.copy()
        if self._triggered:
            self.probe.trigger()  # type: ignore[attr-defined]
            self._shots.append((s.t_s, self._wp, self._seg))
        else:
            self.rec.add_ascan(self.probe.fire(), t_s=s.t_s, waypoint=self._wp, segment=self._seg)

    def _collect_shots(self) -> None:
        """Read the acquisition buffer of a triggered probe into the recorder."""
        if not self._triggered or not self._shots:
            return
        scans = self.probe.collect()  # type: ignore[union-attr]
        if len(scans) != len(self._shots):
            raise ControlError(
                f"the probe returned {len(scans)} A-scans for {len(self._shots)} triggers"
            )
        for a, (t, wp, seg) in zip(scans, self._shots, strict=True):
            self.rec.add_ascan(a, t_s=t, waypoint=wp, segment=seg)
        self._shots = []

    # --- stages -----------------------------------------------------------------------
    def _target_pose(self, plan: ScanPlan, i: int, standoff: float) -> F64:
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

    def _joint_move(self, q: F64) -> None:
        """Joint-space line to ``q``, streamed as a trapezoidal-velocity set-point.

        Uses half the joint speed and acceleration limits, so the servo tracks the
        set-point closely and stops at the goal without overshoot.
        """
        q0 = self.robot.state().q.copy()
        dq = np.asarray(q, dtype=np.float64) - q0
        v = 0.5 * UR10E.v_max
        a = 0.5 * UR10E.a_max
        # Per joint: time of a trapezoid (or triangle) profile; all joints share the slowest.
        d = np.abs(dq)
        t_tri = 2.0 * np.sqrt(d / a)
        t_trap = d / v + v / a
        T = float(np.max(np.where(d < v * v / a, t_tri, t_trap), initial=0.0))
        period = self.robot.control_period_s
        n = max(1, int(np.ceil(T / period)))
        tau = np.arange(1, n + 1) / n
        # Smoothstep profile in [0, 1] with zero end velocities (C¹), scaled to the slowest joint.
        prof = tau * tau * (3.0 - 2.0 * tau)
        for u in prof:
            self.robot.command_joint_positions(q0 + u * dq)
            self._step(None, compute_s=0.0)
        t_end = self.robot.state().t_s + 2.0
        while True:
            s = self._step(None, compute_s=0.0)
            if np.max(np.abs(s.q - q)) < self.cfg.approach_tolerance_rad:
                return
            if s.t_s > t_end:
                raise ProtectiveStopError("timeout", "approach did not reach its configuration")

    def _follow(self, path: F64, times: F64, scale: float) -> None:
        """Stream a planned, timed joint path (its synchronised trapezoids), then wait
        until the arm is at its last vertex."""
        from backend.planning.motion import sample_trajectory

        period = self.robot.control_period_s
        t = np.arange(1, int(np.ceil(times[-1] / period)) + 1) * period
        for q in sample_trajectory(path, times, t, scale=scale):
            self.robot.command_joint_positions(q)
            self._step(None, compute_s=0.0)
        self.robot.command_joint_positions(path[-1])
        self._settle_at(path[-1])

    def _settle_at(self, q: F64) -> None:
        t_end = self.robot.state().t_s + 2.0
        while True:
            s = self._step(None, compute_s=0.0)
            if np.max(np.abs(s.q - q)) < self.cfg.approach_tolerance_rad:
                return
            if s.t_s > t_end:
                raise ProtectiveStopError(
                    "timeout", "the arm did not reach the planned configuration"
                )

    def _check_at(self, q: F64, what: str, tolerance_rad: float) -> None:
        """Refuse to go on when the arm is not where the plan's next motion starts."""
        now = self.robot.state().q
        dev = float(np.max(np.abs(now - q)))
        if dev > tolerance_rad:
            raise ProtectiveStopError(
                "deviation",
                f"the arm is {dev:.3f} rad from where the plan's {what} starts "
                f"(tolerance {tolerance_rad:g} rad); it was checked from there only",
            )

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

    def _free_move(self, T_target: F64) -> None:
        """Cartesian P-move to a pose (free space), over-force guarded."""
        t_end = self.robot.state().t_s + self.cfg.max_stage_s
        while True:
            s = self.robot.state()
            c0 = time.perf_counter()
            dp = T_target[:3, 3] - s.T_base_tcp[:3, 3]
            w = so3_log(T_target[:3, :3] @ s.T_base_tcp[:3, :3].T)
            if np.linalg.norm(dp) < 2e-4 and np.linalg.norm(w) < 2e-3:
                return
            v = 5.0 * dp
            vn = math.sqrt(float(np.dot(v, v)))
            if vn > self.cfg.free_speed_m_s:
                v *= self.cfg.free_speed_m_s / vn
            wr = 5.0 * w
            wn = float(np.linalg.norm(wr))
            if wn > 0.5:
                wr *= 0.5 / wn
            self._step(np.concatenate([v, wr]), compute_s=time.perf_counter() - c0)
            if s.t_s > t_end:
                raise ProtectiveStopError("timeout", "free move did not reach its pose")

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

    def _planned_transfer(self, plan: ScanPlan, i: int, tr: Any) -> None:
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

    def _retract_motion(self) -> None:
        lim = self.cfg.safety
        s = self.robot.state()
        z = s.T_base_tcp[:3, 2].copy()
        n = max(1, round(lim.retract_m / lim.retract_speed_m_s / self.robot.control_period_s))
        twist = np.concatenate([-lim.retract_speed_m_s * z, np.zeros(3)])
        for _ in range(n):
            self._step(twist, compute_s=0.0, guard="none")
        self.robot.stop()
        for _ in range(int(0.5 / self.robot.control_period_s)):
            s = self._step(None, compute_s=0.0, guard="none")
            if np.max(np.abs(s.qd)) < 1e-4:
                break

    def _safe_retract(self) -> None:
        """Protective stop: decelerate to rest, then retract along the normal."""
        self._stage = "retract"
        self.robot.stop()
        saved, self.check = self.check, None
        try:
            for _ in range(int(1.0 / self.robot.control_period_s)):
                s = self._step(None, compute_s=0.0, guard="none")
                if np.max(np.abs(s.qd)) < 1e-4:
                    break
            self._retract_motion()
        finally:
            self.check = saved

    @property
    def stats(self) -> dict[str, Any]:
        """Loop-time statistics of the simulated control periods [s]."""
        return {"loop_mean_s": self.timer.mean_s, "loop_std_s": self.timer.std_s}
