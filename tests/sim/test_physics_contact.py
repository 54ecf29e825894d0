"""Pressing the probe onto the cfrp plate and the hull: force, flatness, contact point, sign."""

from __future__ import annotations

import numpy as np
import pytest

from sim.physics import SimRobot, build_physics, surface_distance
from sim.physics.press import configuration_for, press_and_slide, surface_frame, tool_pose_over

PERIOD = 0.002


def _pressed(scene: str, *, slide: float = 0.0, duration: float = 2.0, friction: object = 0.25):
    from sim.physics import ContactParams

    cell = build_physics(scene, 0, params=ContactParams(friction=friction))  # type: ignore[arg-type]
    p, n = surface_frame(cell.mesh_base, cell.heightfield.T_base_patch[:3, 3])
    robot = SimRobot(cell, q0=configuration_for(tool_pose_over(p, n, 0.01), cell), seed=1)
    log = press_and_slide(robot, duration_s=duration, slide_m_s=slide, slide_after_s=1.0)
    return cell, robot, log


@pytest.fixture(scope="module", params=["cfrp_plate", "hull_section"])
def pressed(request):
    return _pressed(request.param, duration=1.6)


def test_press_reaches_steady_50n(pressed) -> None:
    cell, _robot, log = pressed
    assert log.touched_at_s < 0.7  # 5 mm gap at 10 mm/s
    last = -log.wrench_tcp[-150:, 2]  # final 0.3 s
    assert np.all(np.abs(last - 50.0) < 2.0)
    assert abs(float(last.mean()) - 50.0) < 0.5
    # Ground truth agrees with the sensor (its noise is 0.05 N).
    assert abs(cell.contact_state().normal_force_n - 50.0) < 2.0


def test_wrench_sign_convention(pressed) -> None:
    """Pressing along +tool z into the part reads Fz < 0 (the part pushes the tool back)."""
    _, _, log = pressed
    assert np.all(log.wrench_tcp[-150:, 2] < -45.0)


def test_face_flat_and_contact_on_true_surface(pressed) -> None:
    cell, _, _ = pressed
    cs = cell.contact_state()
    assert cs.in_contact and cs.collisions == ()
    T = cell.T_base_tcp()
    _, n_true = surface_frame(cell.mesh_base, cs.point_base)
    # Face flat: tool z opposite the true surface normal, contact normal too.
    assert -T[:3, 2] @ n_true > np.cos(np.radians(0.5))
    assert cs.normal_base @ n_true > np.cos(np.radians(0.5))
    # The load is spread over the face (not one corner): many proxies carry it.
    assert np.count_nonzero(cs.forces_n > 0.05) >= 9
    # Every contact point lies on the real (non-convex) surface.
    assert surface_distance(cell.mesh_base, cs.points_base).max() < 2e-4
    # The spring holds 50 N at its calibrated 5 mm compression: the face is at the tcp.
    assert cs.probe_compression_m == pytest.approx(0.005, abs=3e-4)
    assert abs(cs.tcp_offset_m) < 3e-4


@pytest.mark.parametrize("scene", ["cfrp_plate", "hull_section"])
def test_slide_at_30mm_s_keeps_force_and_reads_friction(scene: str) -> None:
    cell, _robot, log = _pressed(scene, slide=0.03, duration=3.0)
    i = int((log.touched_at_s + 1.4) / PERIOD)
    F = -log.wrench_tcp[i:, 2]
    assert np.all(np.abs(F - 50.0) < 2.0)
    speed = np.linalg.norm(np.diff(log.tcp_base[i:], axis=0), axis=1) / PERIOD
    assert speed.mean() == pytest.approx(0.03, rel=0.02)
    mu = -log.wrench_tcp[i:, 0].mean() / F.mean()  # friction opposes travel along +x
    if scene == "cfrp_plate":
        assert mu == pytest.approx(0.25, abs=0.01)
    else:
        # Orientation is held while the hull curves away: the face tilts, so part of the
        # normal force has a tool-x component; still close to μ.
        assert mu == pytest.approx(0.25, abs=0.05)
    pts = cell.contact_state().points_base
    assert surface_distance(cell.mesh_base, pts).max() < 2e-4


def test_friction_map_is_read_back() -> None:
    """A spatially varying μ(p) shows up in the measured tangential/normal ratio."""

    def mu(points):
        return np.full(len(points), 0.1)

    _, _, log = _pressed("cfrp_plate", slide=0.03, duration=2.5, friction=mu)
    i = int((log.touched_at_s + 1.4) / PERIOD)
    ratio = -log.wrench_tcp[i:, 0].mean() / -log.wrench_tcp[i:, 2].mean()
    assert ratio == pytest.approx(0.1, abs=0.005)


@pytest.mark.parametrize("scene", ["cfrp_plate", "hull_section"])
def test_robot_collisions_on_demand_match_the_stepped_ground_truth(scene: str) -> None:
    """With the arm out of the stepping collision, the on-demand check finds the same geoms."""
    from sim.physics import ContactParams

    cells = [build_physics(scene, 0, params=ContactParams(robot_collisions=on)) for on in (0, 1)]
    p, n = surface_frame(cells[0].mesh_base, cells[0].heightfield.T_base_patch[:3, 3])
    seen = []
    # Clear of the part, then the tool body sunk 40 mm into it (face proxies excluded).
    for depth in (-0.05, 0.04):
        q = configuration_for(tool_pose_over(p, n, -depth), cells[0])
        for cell in cells:
            cell.reset(q)  # mj_forward: the stepping model's contacts at exactly q
        stepped = cells[1].contacts.robot_side(cells[1].data)
        names = tuple(cells[1].model.geom(g).name for g in stepped)
        assert cells[0].robot_collisions() == names
        assert cells[0].contact_state().collisions == names
        assert cells[0].contact_state(collisions=False).collisions == ()
        seen.append(names)
    assert seen[0] == ()
    assert len(seen[1]) >= 1 and all(not g.startswith("probe_face") for g in seen[1])
