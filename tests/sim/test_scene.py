"""Scene files: validation names the bad field; every built-in scene loads and builds."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml

from sim.errors import SceneError
from sim.scene import list_builtin_scenes, load_scene, scene_from_dict
from sim.world import build_world

BASE = {
    "name": "t",
    "part": {"kind": "holed_plate", "params": {"width": 1.0}},
    "stations": [{"name": "s0", "pose": {"xyz": [0, -0.8, 0], "rpy": [0, 0, 1.57]}}],
}


def _with(path: str, value: object) -> dict:
    data = copy.deepcopy(BASE)
    keys = path.split(".")
    node: dict = data
    for k in keys[:-1]:
        node = node[int(k)] if isinstance(node, list) else node.setdefault(k, {})
    node[keys[-1]] = value
    return data


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        ("part.params.width", -1.0, "part.params.width: must be > 0"),
        ("part.params.bogus", 1.0, "part.params.bogus: unknown field"),
        ("part.kind", "submarine", "part: kind must be one of"),
        ("stations", [], "stations:"),
        ("markers", [{"payload": "x", "at": [0, 0, 0], "size": 0}], "markers.0.size: must be > 0"),
        ("camera", {"noise_model": "lidar"}, "camera.noise_model:"),
        ("obstacles", [{"name": "b", "type": "box"}], "obstacles.0: a box needs size"),
    ],
)
def test_validation_error_names_the_field(path: str, value: object, message: str) -> None:
    with pytest.raises(SceneError) as err:
        scene_from_dict(_with(path, value))
    assert str(err.value).startswith(message), str(err.value)
    assert err.value.field is not None and err.value.field.startswith(message.split(":")[0])


def test_unknown_scene_name_lists_the_builtins() -> None:
    with pytest.raises(SceneError, match="hull_section"):
        load_scene("no_such_scene")


def test_builtin_scene_list() -> None:
    names = list_builtin_scenes()
    for required in ("hull_section", "aerofoil", "holed_plate", "bowl", "sphere", "cfrp_plate"):
        assert required in names


@pytest.mark.parametrize("name", list_builtin_scenes())
def test_every_builtin_scene_builds(name: str) -> None:
    world = build_world(load_scene(name))
    assert len(world.part.mesh.faces) > 100
    assert world.T_cell_base.shape == (len(world.scene.stations), 4, 4)
    # Each marker's corners lie on the part and span the symbol size.
    for m, truth in zip(world.part.markers, world.markers, strict=True):
        side = np.linalg.norm(
            np.diff(truth.corners_cell, axis=0, append=truth.corners_cell[:1]), axis=1
        )
        np.testing.assert_allclose(side, m.symbol_size_m, rtol=0.02)
    # The ray caster sees the part: a ray from above/outside toward the part's centroid hits it.
    c = world.part_mesh_cell.centroid
    n = world.part_mesh_cell.face_normals.mean(axis=0)
    n /= np.linalg.norm(n)
    hits = world.cast((c + 2.0 * n)[None], (-n)[None])
    assert np.isfinite(hits.t[0])


def test_scene_file_round_trip(tmp_path) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "mine.yaml"
    path.write_text(yaml.safe_dump(BASE))
    scene = load_scene(path)
    assert scene.part.kind == "holed_plate" and scene.part_params().width == 1.0  # type: ignore[attr-defined]


def test_hull_section_contents() -> None:
    scene = load_scene("hull_section")
    assert scene.part.kind == "wigley_hull"
    p = scene.part_params()
    assert p.x_end - p.x_start == pytest.approx(3.0)  # type: ignore[attr-defined]
    assert len(scene.holes) == 2 and len(scene.markers) >= 3 and len(scene.stations) >= 3
    assert len(scene.obstacles) >= 2
    cfrp = load_scene("cfrp_plate")
    assert len(cfrp.markers) == 3 and sum(d.kind == "delamination" for d in cfrp.defects) == 2
    assert len(build_world(cfrp).part.support_meshes) == 5
