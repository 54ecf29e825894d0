"""Parts library: mesh accuracy, holes, structure queries, markers on the surface."""

from __future__ import annotations

import numpy as np
import pytest

from sim.parts import PART_KINDS, Decorations, DefectSpec, HoleSpec, MarkerSpec
from sim.parts.aerofoil import Aerofoil, AerofoilParams
from sim.parts.wigley_hull import WigleyHull, WigleyHullParams
from sim.scene import load_scene
from sim.structure import DefectKind
from sim.world import build_world


@pytest.mark.parametrize("kind", sorted(PART_KINDS))
def test_chordal_error_is_sub_millimetre(kind: str) -> None:
    cls = PART_KINDS[kind]
    part = cls(cls.Params(), Decorations())  # type: ignore[attr-defined, call-arg]
    assert part.chordal_error() < 0.5e-3


def test_chordal_error_detects_a_coarse_mesh() -> None:
    coarse = Aerofoil(AerofoilParams(mesh_step=0.2), Decorations())
    assert coarse.chordal_error() > 1e-3


def test_hull_surface_is_wigley_and_faces_outward() -> None:
    hull = WigleyHull(WigleyHullParams(), Decorations())
    v = hull.mesh.vertices
    L, B, T = 17.0, 5.5, 2.0
    np.testing.assert_allclose(
        v[:, 1], B / 2 * (1 - (2 * v[:, 0] / L) ** 2) * (1 - (v[:, 2] / T) ** 2)
    )
    assert np.all(hull.mesh.face_normals[:, 1] > 0)
    assert v[:, 0].min() == pytest.approx(3.5) and v[:, 0].max() == pytest.approx(6.5)


def test_holes_are_cut_with_the_right_area() -> None:
    r = 0.09
    plain = WigleyHull(WigleyHullParams(), Decorations())
    holed = WigleyHull(WigleyHullParams(), Decorations(holes=[HoleSpec((5.0, 1.6, -0.8), r)]))
    removed = plain.mesh.area - holed.mesh.area
    assert removed == pytest.approx(np.pi * r**2, rel=0.02)
    centre = holed.holes[0].T_part_patch
    s = holed.structure_at(centre[:3, 3][None])
    assert s.thickness_m[0] == 0.0
    # A ray along the normal through the hole centre misses the surface.
    import trimesh

    origin = centre[:3, 3] + 0.5 * centre[:3, 2]
    locs, _, _ = holed.mesh.ray.intersects_location(origin[None], -centre[:3, 2][None])
    plain_locs, _, _ = plain.mesh.ray.intersects_location(origin[None], -centre[:3, 2][None])
    assert len(locs) == 0 and len(plain_locs) == 1
    assert isinstance(holed.mesh, trimesh.Trimesh)


def test_hull_structure_stiffeners_core_and_defects() -> None:
    p = WigleyHullParams()
    deco = Decorations(
        defects=[DefectSpec(DefectKind.back_drilled, (5.25, 1.6, -0.75), (0.1, 0.1), 0.002)]
    )
    hull = WigleyHull(p, deco)
    on_frame = hull.surface(np.array([[-0.75, 4.0]]))  # x = 4.0 is a frame line (3.5 + 0.5)
    mid_bay = hull.surface(np.array([[-0.75, 4.25]]))
    near_edge = hull.surface(np.array([[-0.75, 4.0 + 0.018]]))
    s = hull.structure_at(np.concatenate([on_frame, mid_bay, near_edge]))
    assert s.stiffener[0] == 1.0 and s.stiffener[1] == 0.0 and 0.0 < s.stiffener[2] < 1.0
    assert s.thickness_m[0] == pytest.approx(p.skin_thickness + p.stiffener_depth)
    assert s.thickness_m[1] == pytest.approx(p.skin_thickness)
    assert s.core_thickness_m[1] == pytest.approx(p.core_thickness) and s.core_thickness_m[0] == 0
    assert np.all(np.isnan(s.defect_depth_m))
    centre = hull.defects[0].patch.T_part_patch
    t1 = centre[:3, 0]
    pts = hull.lift(centre, np.array([[0.0, 0.0], [0.045, 0.0], [0.055, 0.0]]))
    s = hull.structure_at(pts)
    assert list(s.defect_kind) == [DefectKind.back_drilled, DefectKind.back_drilled, 0]
    assert s.thickness_m[0] == pytest.approx(0.002) and s.thickness_m[2] > 0.01
    assert np.dot(t1, t1) == pytest.approx(1.0)


def test_cfrp_plate_struts_and_delaminations() -> None:
    world = build_world(load_scene("cfrp_plate"))
    part = world.part
    s = part.structure_at(np.array([[x, 0.0, 0.0] for x in part.strut_x] + [[-0.36, 0.0, 0.0]]))  # type: ignore[attr-defined]
    assert np.all(s.stiffener[:5] == 1.0) and s.stiffener[5] == 0.0
    assert np.all(s.thickness_m == pytest.approx(0.007))
    d = part.structure_at(np.array([[-0.25, 0.1, 0.0], [0.26, -0.05, 0.0], [0.0, 0.0, 0.0]]))
    assert list(d.defect_kind) == [DefectKind.delamination, DefectKind.delamination, 0]
    np.testing.assert_allclose(d.defect_depth_m[:2], [0.0025, 0.0045])


def test_marker_texture_and_corners_on_the_surface() -> None:
    hull = WigleyHull(
        WigleyHullParams(),
        Decorations(markers=[MarkerSpec("hullscan:test", (5.0, 1.6, -0.5), 0.16)]),
    )
    m = hull.markers[0]
    # Corners lie on the surface: their y equals the Wigley half-breadth.
    c = m.corners_part
    np.testing.assert_allclose(c[:, 1], hull.half_breadth(c[:, 0], c[:, 2]), atol=1e-9)
    # Module colours: the finder pattern's corner module is dark, the quiet zone light.
    T = m.T_part_marker
    ms = m.module_size_m
    half = 0.5 * m.size_m
    ab = np.array([[-half + 4.5 * ms, half - 4.5 * ms], [-half + 1.5 * ms, half - 1.5 * ms]])
    grey = hull.albedo_at(hull.lift(T, ab))
    assert grey[0].max() < 0.1 and grey[1].min() > 0.85
    paint = hull.albedo_at(hull.lift(T, np.array([[0.3, 0.0]])))
    assert paint[0] == pytest.approx(np.asarray(hull.decorations.paint_rgb), rel=0.2)


def test_specular_regions() -> None:
    world = build_world(load_scene("hull_section"))
    s = world.part.specular[0].T_part_patch[:3, 3]
    assert world.part.specular_at(np.array([s, s + np.array([0, 0, 0.3])])).tolist() == [
        True,
        False,
    ]
