"""Tap scans: every waypoint of a plan is a tap point (thesis ch. 6, SPEC §5.11).

From the capture configuration the executor follows the plan's approach to the standoff
above the first waypoint, then per tap point: descend along the tool axis (the plan's
tool pose, normal to the surface) until the housing touches, settle on the hold force,
tap (force f(t) and sound s(t) from the :class:`~backend.hardware.TapTester`), lift, and
hop to the next point — a short lift of ``hop_m`` and a joint move to the pose that far
above it, or, where the plan lists a transfer, the planned transfer (lift by its standoff,
its checked joint path). After the last tap the tool retracts along its axis.

Only the hardware Protocols are used (``Robot``, ``LaserArray`` for the recording,
``TapTester``). Each control period is :class:`~backend.control.loop.ControlLoop`'s: a
protective stop (over-force, joint or speed limit, no contact within the descent)
decelerates, retracts and ends the run with its reason; the taps recorded so far are kept.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from backend.core.arrays import F64
from backend.hardware import LaserArray, Robot, TapRecord, TapTester
from backend.robot import ik_tcp, load_tool_calibration, nearest_solution

from .config import ScanConfig
from .errors import ControlError, PlanFormatError, ProtectiveStopError
from .force import ForceGains, PIState, normal_force_n
from .loop import ControlLoop, ProgressFn, StateFn
from .plan import ScanPlan, plan_from_dict
from .recorder import Recorder
from .safety import SafetyLimits

TAP_TOOL = "tap_tester"
"""The tool calibration a tap plan must be made for."""
MIN_SAMPLE_RATE_HZ = 48e3
"""Lowest force/sound sampling rate accepted [Hz] (the sound band reaches 20 kHz)."""


@dataclass(frozen=True)
class TapConfig:
    """Tap-scan execution parameters (SI).

    Attributes:
        hold_force_n: Pressing force of the tapper housing while it taps [N].
        contact_threshold_n: Force that ends the descent [N].
        descend_speed_m_s: Force-guarded descent speed along the tool axis [m/s].
        lift_speed_m_s: Lift speed along the tool axis [m/s].
        hop_m: Lift between neighbouring tap points (no planned transfer) [m].
        max_descent_m: Descent beyond the lift after which no contact is a protective
            stop [m].
        settle_tolerance_n: Settled when within this of the hold force...
        settle_hold_s: ...for this long [s].
        settle_timeout_s: Longest settle; the tap is made anyway and its force recorded [s].
        min_sample_rate_hz: Lowest sampling rate of the tapper accepted [Hz].
        safety: Protective-stop limits.
    """

    hold_force_n: float = 20.0
    contact_threshold_n: float = 8.0
    descend_speed_m_s: float = 0.05
    lift_speed_m_s: float = 0.1
    hop_m: float = 0.004
    max_descent_m: float = 0.02
    settle_tolerance_n: float = 3.0
    settle_hold_s: float = 0.02
    settle_timeout_s: float = 0.5
    min_sample_rate_hz: float = MIN_SAMPLE_RATE_HZ
    safety: SafetyLimits = field(default_factory=SafetyLimits)

    def scan_config(self) -> ScanConfig:
        """The control-loop parameters these imply (force set-point, limits)."""
        return ScanConfig(
            force=ForceGains(target_n=self.hold_force_n),
            safety=self.safety,
            couple_threshold_n=self.contact_threshold_n,
        )


@dataclass
class TapScanResult:
    """What a tap scan produced.

    Attributes:
        taps: One record per tap, in order (force, sound, pose at impact).
        waypoint: (K,) plan waypoint of each tap.
        tap_time_s: (K,) robot time of each tap [s].
        hold_force_n: (K,) pressing force when it tapped [N].
        recorder: Telemetry of every control period.
        completed: Every waypoint was tapped without a protective stop.
        stop_reason: Machine-readable reason of a protective stop, else None.
        stop_message: Human-readable reason, else None.
        reached: (N,) True for each waypoint tapped.
        sim_time_s: Robot (simulated) time of the run [s].
        wall_time_s: Wall-clock duration of the run [s].
        plan: The executed plan.
    """

    taps: list[TapRecord]
    waypoint: NDArray[np.int64]
    tap_time_s: F64
    hold_force_n: F64
    recorder: Recorder
    completed: bool
    stop_reason: str | None
    stop_message: str | None
    reached: NDArray[np.bool_]
    sim_time_s: float
    wall_time_s: float
    plan: ScanPlan

    @property
    def time_per_tap_s(self) -> float:
        """Median robot time between consecutive taps [s] (move, settle, tap); NaN < 2 taps."""
        if self.tap_time_s.size < 2:
            return float("nan")
        return float(np.median(np.diff(self.tap_time_s)))

    def arrays(self) -> dict[str, Any]:
        """The taps as arrays: ``p`` (K, 3) tcp at impact (base frame) [m], ``T_base_tcp``
        (K, 4, 4), ``t_s`` (S,), ``force_n`` and ``sound`` (K, S), ``sample_rate_hz``."""
        if not self.taps:
            return {
                "p": np.zeros((0, 3)),
                "T_base_tcp": np.zeros((0, 4, 4)),
                "t_s": np.zeros(0),
                "force_n": np.zeros((0, 0)),
                "sound": np.zeros((0, 0)),
                "sample_rate_hz": float("nan"),
            }
        T = np.stack([r.T_base_tcp for r in self.taps])
        t = np.asarray(self.taps[0].t_s, dtype=np.float64)
        return {
            "p": T[:, :3, 3].copy(),
            "T_base_tcp": T,
            "t_s": t,
            "force_n": np.stack([r.force_n for r in self.taps]),
            "sound": np.stack([r.sound for r in self.taps]),
            "sample_rate_hz": float(1.0 / np.median(np.diff(t))),
        }


def tap_footprint_m(tool: str = TAP_TOOL) -> float:
    """Edge of the tapper's square face [m] (the smallest grid the tapper resolves)."""
    return float(np.min(load_tool_calibration(tool).probe_face_size))


def check_tap_grid(spacing_m: float, step_m: float, *, footprint_m: float | None = None) -> None:
    """Refuse a tap grid finer than the tapper footprint (taps would overlap).

    Raises:
        PlanFormatError: ``spacing_m`` or ``step_m`` below the footprint.
    """
    fp = tap_footprint_m() if footprint_m is None else footprint_m
    for name, value in (("spacing_m", spacing_m), ("step_m", step_m)):
        if not value >= fp:
            raise PlanFormatError(
                f"tap grid {name} {value * 1e3:.1f} mm is finer than the tapper footprint "
                f"{fp * 1e3:.0f} mm: taps would overlap; use at least {fp:g} m",
                field=f"options.{name}",
            )


def tap_plan_from_dict(doc: Any, *, footprint_m: float | None = None) -> ScanPlan:
    """Parse a plan document for a tap scan: made for the tap tester, on a grid no finer
    than its footprint (see :func:`check_tap_grid`).

    Raises:
        PlanFormatError: Malformed, made for another tool, or too fine a grid.
    """
    options = doc.get("options") if isinstance(doc, dict) else None
    if not isinstance(options, dict) or "tool" not in options:
        raise PlanFormatError(
            "the plan does not say which tool it was made for (options.tool); plan it with "
            f"--tool {TAP_TOOL}",
            field="options.tool",
        )
    if options["tool"] != TAP_TOOL:
        raise PlanFormatError(
            f"the plan was made for the tool {options['tool']!r}, not the tap tester: its "
            f"standoffs and collision checks are for another tool; re-plan with --tool {TAP_TOOL}",
            field="options.tool",
        )
    try:
        spacing, step = float(options["spacing_m"]), float(options["step_m"])
    except (KeyError, TypeError, ValueError):
        raise PlanFormatError(
            "the plan has no numeric options.spacing_m and options.step_m", field="options"
        ) from None
    check_tap_grid(spacing, step, footprint_m=footprint_m)
    return plan_from_dict(doc)


class TapScanner(ControlLoop):
    """Runs a tap plan on a Robot with a TapTester.

    Args:
        robot: The arm (its ``wrench_tcp`` is the F/T reading).
        lasers: The tool's laser distance sensors (recorded every period).
        tapper: The instrumented tap tester on the tcp.
        config: Tap parameters.
        tool: Tool calibration name (IK of the standoff poses).
        on_progress: Called with (waypoint index, waypoint count, stage) on changes.
        on_state: Called every period with the state and the pressing force [N].
        check: Called every few periods; an exception it raises retracts and propagates.
    """

    def __init__(
        self,
        robot: Robot,
        lasers: LaserArray,
        tapper: TapTester,
        *,
        config: TapConfig | None = None,
        tool: str = TAP_TOOL,
        on_progress: ProgressFn | None = None,
        on_state: StateFn | None = None,
        check: Callable[[], None] | None = None,
    ) -> None:
        self.tap_cfg = config or TapConfig()
        super().__init__(
            robot,
            lasers,
            None,
            config=self.tap_cfg.scan_config(),
            tool=tool,
            on_progress=on_progress,
            on_state=on_state,
            check=check,
        )
        self.tapper = tapper
        self._taps: list[TapRecord] = []
        self._tap_wp: list[int] = []
        self._tap_t: list[float] = []
        self._tap_f: list[float] = []
        self._height = self.cfg.standoff_m  # tcp above the next tap point [m]

    def run(self, plan: ScanPlan) -> TapScanResult:
        """Tap every waypoint of ``plan``; a protective stop ends it early."""
        t0 = time.perf_counter()
        self._n = len(plan)
        self._plan = plan
        reached = np.zeros(len(plan), dtype=bool)
        reason = message = None
        try:
            self._approach(plan)
            for i in range(len(plan)):
                if i > 0:
                    self._hop(plan, i)
                self._descend(plan, i)
                self._settle_force()
                self._tap(i)
                reached[i] = True
        except ProtectiveStopError as stop:
            reason, message = stop.reason, stop.message
            self._safe_retract()
        except BaseException:
            self._safe_retract()
            raise
        else:
            self._progress("retract")
            self._retract_motion()
        return TapScanResult(
            taps=list(self._taps),
            waypoint=np.asarray(self._tap_wp, dtype=np.int64),
            tap_time_s=np.asarray(self._tap_t, dtype=np.float64),
            hold_force_n=np.asarray(self._tap_f, dtype=np.float64),
            recorder=self.rec,
            completed=reason is None,
            stop_reason=reason,
            stop_message=message,
            reached=reached,
            sim_time_s=float(self.robot.state().t_s),
            wall_time_s=time.perf_counter() - t0,
            plan=plan,
        )

    # --- stages -----------------------------------------------------------------------
    def _pose_above(self, plan: ScanPlan, i: int, height_m: float) -> F64:
        """Tool pose (4, 4) ``height_m`` back along the tool axis from waypoint ``i``."""
        T: F64
        if plan.tool_poses is not None:
            T = plan.tool_poses[i].copy()
        else:
            z = -plan.normals_base[i]
            x = np.cross(z, [0.0, 0.0, 1.0])
            if np.linalg.norm(x) < 1e-6:
                x = np.array([1.0, 0.0, 0.0])
            x /= np.linalg.norm(x)
            T = np.eye(4)
            T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
        T[:3, 3] = plan.points_base[i] - height_m * T[:3, 2]
        return T

    def _move_above(self, plan: ScanPlan, i: int, height_m: float) -> None:
        """Joint move to the pose ``height_m`` above waypoint ``i`` (branch of the plan's
        configuration there, else of the current one)."""
        T = self._pose_above(plan, i, height_m)
        ref = plan.joint_path[i] if plan.joint_path is not None else self.robot.state().q
        q = nearest_solution(ik_tcp(T, self.tool).q[0], ref)
        if not np.all(np.isfinite(q)):
            raise ControlError(
                f"the pose {height_m * 1e3:.0f} mm above waypoint {i} "
                f"{plan.points_base[i].round(3).tolist()} is unreachable"
            )
        self._joint_move(q)

    def _approach(self, plan: ScanPlan) -> None:
        self._progress("approach")
        if plan.approach_times is not None and len(plan.approach):
            self._check_at(plan.approach[0], "approach", self.cfg.approach_tolerance_rad * 10)
            self._follow(plan.approach, plan.approach_times, plan.speed_scale)
            if plan.standoff_m is not None:
                self._height = plan.standoff_m
                return
        else:
            for q in plan.approach:
                self._joint_move(np.asarray(q))
        self._height = self.cfg.standoff_m
        self._move_above(plan, 0, self._height)

    def _lift_by(self, distance_m: float) -> None:
        """Lift along the tool axis by ``distance_m`` at the lift speed, then stop."""
        self._progress("transfer")
        speed = self.tap_cfg.lift_speed_m_s
        z = self.robot.state().T_base_tcp[:3, 2].copy()
        twist = np.concatenate([-speed * z, np.zeros(3)])
        for _ in range(max(1, round(distance_m / speed / self.robot.control_period_s))):
            self._step(twist, compute_s=0.0)
        self.robot.stop()
        for _ in range(int(0.2 / self.robot.control_period_s)):
            if np.max(np.abs(self._step(None, compute_s=0.0).qd)) < 1e-3:
                break

    def _hop(self, plan: ScanPlan, i: int) -> None:
        """From the tap at ``i − 1`` to above waypoint ``i``: the planned transfer where the
        plan lists one, else a short lift and a joint move ``hop_m`` above it."""
        self._wp = i
        tr = None if plan.transfers is None else plan.transfers.get(i)
        if tr is not None:
            self._lift_by(tr.standoff_m)
            self._check_at(tr.path[0], f"transfer to waypoint {i}", self.cfg.transfer_tolerance_rad)
            self._joint_move(tr.path[0])
            self._follow(tr.path, tr.times, plan.speed_scale)
            self._height = tr.standoff_m
            return
        hop = self.tap_cfg.hop_m
        self._lift_by(hop)
        self._move_above(plan, i, hop)
        self._height = hop

    def _descend(self, plan: ScanPlan, i: int) -> None:
        """Force-guarded descent along the tool axis until the contact threshold."""
        self._wp = i
        self._progress("couple")
        s = self.robot.state()
        z = s.T_base_tcp[:3, 2].copy()
        p0 = s.T_base_tcp[:3, 3].copy()
        limit = self._height + self.tap_cfg.max_descent_m
        twist = np.concatenate([self.tap_cfg.descend_speed_m_s * z, np.zeros(3)])
        while normal_force_n(s.wrench_tcp) < self.tap_cfg.contact_threshold_n:
            if float(np.dot(s.T_base_tcp[:3, 3] - p0, z)) > limit:
                raise ProtectiveStopError(
                    "coupling_failed",
                    f"no contact within {limit * 1e3:.0f} mm along the tool axis at waypoint {i}",
                )
            s = self._step(twist, compute_s=0.0)
        self._pi = PIState()
        self._lost_s = 0.0

    def _settle_force(self) -> None:
        """PI on the hold force in place until it holds (or the settle timeout)."""
        self._progress("settle")
        cfg = self.tap_cfg
        held = 0.0
        t_end = self.robot.state().t_s + cfg.settle_timeout_s
        while held < cfg.settle_hold_s:
            s = self.robot.state()
            twist = np.concatenate([self._force_velocity(s), np.zeros(3)])
            s = self._step(twist, compute_s=0.0, guard="contact")
            err = abs(normal_force_n(s.wrench_tcp) - cfg.hold_force_n)
            held = held + self.robot.control_period_s if err < cfg.settle_tolerance_n else 0.0
            if s.t_s > t_end:
                break
        self.robot.stop()

    def _tap(self, i: int) -> None:
        """Fire the tapper and keep its record."""
        self._progress("scan")
        if self.on_progress is not None:
            self.on_progress(i, self._n, "tap")
        rec = self.tapper.tap()
        t = np.asarray(rec.t_s, dtype=np.float64)
        rate = float(1.0 / np.median(np.diff(t))) if t.size > 1 else 0.0
        if not rate >= self.tap_cfg.min_sample_rate_hz:
            raise ControlError(
                f"the tap tester samples at {rate:.0f} Hz; at least "
                f"{self.tap_cfg.min_sample_rate_hz:.0f} Hz is needed for the sound band"
            )
        s = self.robot.state()
        self._taps.append(rec)
        self._tap_wp.append(i)
        self._tap_t.append(float(s.t_s))
        self._tap_f.append(normal_force_n(s.wrench_tcp))


__all__ = [
    "MIN_SAMPLE_RATE_HZ",
    "TAP_TOOL",
    "TapConfig",
    "TapScanResult",
    "TapScanner",
    "check_tap_grid",
    "tap_footprint_m",
    "tap_plan_from_dict",
]
