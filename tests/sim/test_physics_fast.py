"""The fast per-period path against the direct computations it replaces."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from backend.core.transforms import matrix_from_quat_wxyz
from sim.physics import SimRobot, build_physics, dls_joint_velocities
from sim.physics.press import configuration_for, press_and_slide, surface_frame, tool_pose_over
from sim.physics.tiles import TileGrid


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.cross(a, b)


@pytest.fixture(scope="module")
def sliding():
    cell = build_physics("hull_section", 0)
    p, n = surface_frame(cell.mesh_base, cell.heightfield.T_base_patch[:3, 3])
    robot = SimRobot(cell, q0=configuration_for(tool_pose_over(p, n, 0.01), cell), seed=3)
    press_and_slide(robot, duration_s=1.4, slide_m_s=0.03, slide_after_s=0.3)
    return cell, robot


def test_wrench_equals_per_contact_sum(sliding) -> None:
    """Σ over contacts of (f_n·n + f_t) and (p − p_tcp) × f, rotated into the tcp frame."""
    cell, _ = sliding
    cs = cell.contacts
    assert len(cs.fn) >= 5 and cs.normal_force_n > 40.0
    f = cs.fn[:, None] * cs.normals + cs.f_friction
    T = cell.T_base_tcp()
    R, p = T[:3, :3], T[:3, 3]
    F = f.sum(axis=0)
    tau = _cross(cs.points - p, f).sum(axis=0)
    expected = np.concatenate([R.T @ F, R.T @ tau])
    w = cell.contact_wrench_tcp(T)
    assert np.abs(w - expected).max() < 1e-9 * max(1.0, np.abs(expected).max())
    # Friction opposes the slip and is μ times the normal force.
    assert np.linalg.norm(cs.f_friction.sum(axis=0)) == pytest.approx(
        0.25 * cs.normal_force_n, rel=0.01
    )


def test_applied_friction_matches_contacts(sliding) -> None:
    """xfrc_applied is the per-contact friction moved to the probe's centre of mass."""
    cell, _ = sliding
    cs, d = cell.contacts, cell.data
    ff = cs.f_friction
    b = cs.probe_body_id
    xfrc = d.xfrc_applied[b]
    assert np.abs(xfrc[:3] - ff.sum(axis=0)).max() < 1e-9
    # About the centre of mass when it was computed; it has moved by < 0.1 mm since.
    tau = _cross(cs.points - d.xipos[b], ff).sum(axis=0)
    assert np.abs(xfrc[3:] - tau).max() < 1e-4 * np.linalg.norm(ff.sum(axis=0))


def test_contact_state_agrees_with_contacts(sliding) -> None:
    cell, _ = sliding
    cs = cell.contacts
    st = cell.contact_state()
    assert st.normal_force_n == pytest.approx(cs.fn.sum(), rel=1e-12)
    assert np.allclose(st.point_base, cs.fn @ cs.points / cs.fn.sum(), atol=1e-12)
    n = cs.fn @ cs.normals
    assert np.allclose(st.normal_base, n / np.linalg.norm(n), atol=1e-12)
    assert st.penetration_m == pytest.approx(max(0.0, -cs.dist.min()))
    # The state owns its arrays: stepping on does not change it.
    pts = st.points_base.copy()
    cell.advance(cell.q, np.zeros(6), 0.002)
    assert np.array_equal(st.points_base, pts)


def test_arm_stays_kinematic_over_a_period(sliding) -> None:
    """One mj_step(nstep) call keeps the arm on q0 + qd·t (1e4 armature), then exact q1.

    Contact, gravity and bias torques over 1e4 kg·m² move it by ~1e-8 rad in a period
    (~1e-8 m at the tool), against µm-scale contact penetration.
    """
    cell, _ = sliding
    m = cell.model
    d = mujoco.MjData(m)
    mujoco.mj_copyData(d, m, cell.data)
    q0 = d.qpos[:6].copy()
    qd = np.array([0.02, -0.01, 0.015, 0.01, -0.02, 0.03])
    d.qvel[:6] = qd
    mujoco.mj_step(m, d, 2)
    assert np.abs(d.qpos[:6] - (q0 + qd * 2 * m.opt.timestep)).max() < 5e-8
    q1 = q0 + qd * 0.002
    cell.advance(q0, qd, 0.002, q1)
    assert np.array_equal(cell.q, q1)


def test_fast_dls_equals_reference(sliding) -> None:
    cell, robot = sliding
    twist = np.array([0.03, -0.01, 0.02, 0.05, -0.02, 0.01])
    ref = dls_joint_velocities(cell.tcp_jacobian(), twist, robot.dls_damping)
    assert robot._fast_dls
    assert np.abs(np.array(robot._dls(twist)) - ref).max() < 1e-12


def test_noise_is_the_per_reading_stream(sliding) -> None:
    """Block-drawn F/T noise equals six standard normals per reading from the seed."""
    cell, _ = sliding
    robot = SimRobot(cell, q0=cell.q, seed=11)
    T = cell.T_base_tcp()
    clean = cell.contact_wrench_tcp(T)
    rng = np.random.default_rng(11)
    rng.normal(0.0, 1.0, 6)  # the reading SimRobot.reset took
    for _ in range(600):  # crosses a block boundary
        expected = clean + rng.normal(0.0, 1.0, 6) * robot.ft.sigma
        assert np.array_equal(robot.ft.read_wrench(T), expected)


def test_tile_stride_planes_are_least_squares() -> None:
    """A stride-k tile is the least-squares plane of its (k+1)² samples; holes stay holes."""
    from sim.physics import HeightField

    rng = np.random.default_rng(0)
    h = rng.normal(0.0, 1e-3, (13, 17)) + 0.05 * np.linspace(0, 1, 17)[None, :]
    hit = np.ones_like(h, dtype=bool)
    hit[6, 8] = False
    hf = HeightField(np.eye(4), (0.032, 0.024), h, hit)  # 4 mm cells
    for k in (1, 2, 3):
        g = TileGrid(hf, k)
        assert g.valid.shape == (12 // k, 16 // k)
        assert np.allclose(g.cell, 0.004 * k)
        for r, c in [(0, 0), (1, 2), (g.valid.shape[0] - 1, g.valid.shape[1] - 1)]:
            rows, cols = np.arange(r * k, r * k + k + 1), np.arange(c * k, c * k + k + 1)
            Y, X = np.meshgrid(-0.024 + rows * 0.004, -0.032 + cols * 0.004, indexing="ij")
            A = np.column_stack([np.ones(X.size), X.ravel(), Y.ravel()])
            coef = np.linalg.lstsq(A, h[np.ix_(rows, cols)].ravel(), rcond=None)[0]
            n = matrix_from_quat_wxyz(g.quats[r, c])[:, 2]
            n_ref = np.array([-coef[1], -coef[2], 1.0])
            assert np.allclose(n, n_ref / np.linalg.norm(n_ref), atol=1e-12)
            top = g.centers[r, c] + 0.5 * 0.004 * n  # TILE_THICKNESS_M = 4 mm
            assert top[2] == pytest.approx(coef @ [1.0, top[0], top[1]], abs=1e-12)
        # Exactly the tiles whose samples include the missing one are absent.
        R, C = np.meshgrid(np.arange(g.valid.shape[0]), np.arange(g.valid.shape[1]), indexing="ij")
        touches = (R * k <= 6) & (R * k + k >= 6) & (C * k <= 8) & (C * k + k >= 8)
        assert touches.any()
        assert np.array_equal(~g.valid, touches)


def test_window_covers_the_face_at_any_yaw() -> None:
    """The tile window reaches past the face's farthest proxy from any point of its cell."""
    from sim.physics import ContactParams

    p = ContactParams()
    cell_m = 0.004 * p.tile_stride
    reach = (p.tile_window // 2) * cell_m  # window edge from the centre cell, worst case
    half = 0.0125 - p.face_sphere_radius_m  # proxy centres span ±half on the 25 mm face
    assert reach >= np.hypot(half, half) + p.face_sphere_radius_m
