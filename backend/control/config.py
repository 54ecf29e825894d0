"""Parameters of a contact scan (:class:`ScanConfig`), all in SI units."""

from __future__ import annotations

from dataclasses import dataclass, field

from .force import ForceGains
from .safety import SafetyLimits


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
        orientation_gain: Damping factor of ω̂, the share of the orientation error
            corrected per loop period (thesis 0.5; 0.15 keeps the loop stable with up to
            three periods of command latency, docs/control.md "Command latency").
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
    orientation_gain: float = 0.15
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
