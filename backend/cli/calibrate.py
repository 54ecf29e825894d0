"""`hullscan calibrate`: hand-eye and laser/tcp calibration, each writing a tool file.

Both commands read recorded views (``--views`` capture folders with a ``--target`` board
layout; ``--readings`` a JSON file of laser readings) or, with ``--scene``/``--station``,
run the procedure in the simulated cell, whose true mounts differ from the nominal
calibration by seeded errors (``--seed``), and print how far the result is from them.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

app = typer.Typer(no_args_is_help=True, rich_markup_mode=None)

BOARD_CENTRE_PART = (-0.3, -0.2, 0.0)
"""Where the simulated procedures put the board / show the plane (cfrp_plate, station 0)."""

ToolOpt = Annotated[
    str, typer.Option("--tool", help="Nominal tool: cw_probe, tap_tester or a calibration YAML.")
]
OutOpt = Annotated[Path, typer.Option("--out", help="Tool calibration YAML to write.")]
SceneOpt = Annotated[
    str | None, typer.Option("--scene", help="Simulate the procedure in this scene (flat part).")
]
StationOpt = Annotated[str, typer.Option("--station", help="Station index or name (simulated).")]
SeedOpt = Annotated[int, typer.Option("--seed", help="Seed of the true mounts and the noise.")]


def register(root: typer.Typer) -> None:
    """Add the ``calibrate`` group to the root app."""
    root.add_typer(app, name="calibrate", help="Hand-eye and laser/tcp calibration.")


def _fail(message: str) -> typer.Exit:
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code=2)


def _angle_deg(R: Any) -> float:
    from backend.core.transforms import so3_log

    return float(np.degrees(np.linalg.norm(so3_log(R))))


def _read_target(path: Path) -> dict[str, Any]:
    """``{"codes": {payload: [[x, y, z] × 4]}}`` (TL, TR, BR, BL corners [m], board frame)."""
    try:
        doc = json.loads(path.read_text())
        return {
            str(k): np.asarray(v, dtype=np.float64).reshape(4, 3) for k, v in doc["codes"].items()
        }
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise _fail(
            f"{path}: not a target file ({{'codes': {{payload: 4 corners}}}}): {exc}"
        ) from None


@app.command("hand-eye")
def hand_eye(
    out: OutOpt,
    tool: ToolOpt = "cw_probe",
    views: Annotated[
        list[Path] | None, typer.Option("--views", help="A capture folder (repeat, ≥ 3).")
    ] = None,
    target: Annotated[
        Path | None, typer.Option("--target", help="Board layout JSON (with --views).")
    ] = None,
    scene: SceneOpt = None,
    station: StationOpt = "0",
    count: Annotated[int, typer.Option("--count", help="Simulated views.")] = 8,
    seed: SeedOpt = 0,
) -> None:
    """Solve the camera's mount on the flange (cv2.calibrateHandEye, then refined) and write
    OUT with it (the tool's other entries from --tool)."""
    from backend.core.errors import HullscanError
    from backend.perception import HandEyeView, calibrate_hand_eye, write_tool_calibration
    from backend.robot import fk, load_tool_calibration

    try:
        nominal = load_tool_calibration(tool)
        truth = None
        if scene is not None:
            hv, board, truth = _simulated_views(scene, station, nominal, count, seed)
        else:
            if not views or target is None:
                raise _fail("give --views (capture folders) and --target, or --scene")
            from backend.perception import load_capture

            board = _read_target(target)
            hv = []
            for d in views:
                cap = load_capture(d)
                if cap.T_base_flange is not None:
                    T = cap.T_base_flange
                elif cap.joint_positions is not None:
                    T = fk(cap.joint_positions)[0]
                else:
                    raise _fail(f"{d}: camera.json has neither T_base_flange nor joint_positions")
                hv.append(HandEyeView(str(d), T, cap.rgb, cap.intrinsics.K))
        res = calibrate_hand_eye(hv, board)
        X = res.T_flange_camera
        write_tool_calibration(
            tool, out, T_flange_camera=X, note=f"camera: hand-eye, {len(hv)} views, {res.method}"
        )
    except HullscanError as exc:
        raise _fail(exc.message) from exc
    for m, (rot, tr) in res.residuals.items():
        typer.echo(f"{m:>10}: spread {rot:.4f} deg, {tr * 1e3:.3f} mm")
    typer.echo(f"reprojection RMS {res.reprojection_rms_px:.3f} px")
    if truth is not None:
        dt = np.linalg.norm(X[:3, 3] - truth[:3, 3])
        typer.echo(
            f"vs the simulator's true mount: {dt * 1e3:.3f} mm, "
            f"{_angle_deg(X[:3, :3].T @ truth[:3, :3]):.4f} deg"
        )
    typer.echo(str(out))


def _simulated_views(
    scene: str, station: str, nominal: Any, count: int, seed: int
) -> tuple[list[Any], dict[str, Any], Any]:
    from backend.perception import HandEyeView
    from sim.camera import (
        board_scene,
        board_view_poses,
        capture_frame,
        spec_from_scene,
        true_camera_tool,
    )
    from sim.scene import load_scene
    from sim.world import build_world

    world = build_world(board_scene(load_scene(scene), np.array(BOARD_CENTRE_PART)))
    k = world.scene.station_index(int(station) if station.isdigit() else station)
    X_true = true_camera_tool(nominal, np.random.default_rng(seed)).T_flange_camera
    T_bf = board_view_poses(
        world, k, nominal.T_flange_camera, np.array(BOARD_CENTRE_PART),
        np.random.default_rng(seed + 100), count=count,
    )  # fmt: skip
    spec, rng = spec_from_scene(world), np.random.default_rng(seed)
    hv = []
    with typer.progressbar(list(enumerate(T_bf)), label="rendering views") as bar:
        for i, T in bar:
            frame = capture_frame(world, k, T @ X_true, rng, spec)
            hv.append(HandEyeView(f"view_{i}", T, frame.rgb, frame.intrinsics.K))
    board = {m.payload: m.corners_part for m in world.part.markers}
    return hv, board, X_true


@app.command("lasers")
def lasers(
    out: OutOpt,
    tool: ToolOpt = "cw_probe",
    readings: Annotated[
        Path | None,
        typer.Option(
            "--readings",
            help='JSON {"views": [{"T_base_flange": 4x4, "distances_m": [L]}], '
            '"contacts": [4x4 flange poses, probe flush on the plane]} (contacts optional).',
        ),
    ] = None,
    scene: SceneOpt = None,
    station: StationOpt = "0",
    per_laser: Annotated[int, typer.Option("--per-laser", help="Simulated poses per laser.")] = 60,
    seed: SeedOpt = 0,
) -> None:
    """Fit each laser's origin and direction (and, with contacts, the tcp) against a plane
    and write OUT with them."""
    from backend.core.errors import HullscanError
    from backend.perception import (
        LaserPlaneView,
        calibrate_lasers,
        calibrate_tcp,
        write_tool_calibration,
    )
    from backend.robot import load_tool_calibration

    try:
        nominal = load_tool_calibration(tool)
        truth = None
        if scene is not None:
            lv, contacts, truth = _simulated_readings(scene, station, nominal, per_laser, seed)
        elif readings is not None:
            try:
                doc = json.loads(readings.read_text())
                lv = [
                    LaserPlaneView(
                        np.asarray(v["T_base_flange"], float).reshape(4, 4),
                        np.asarray([np.nan if d is None else d for d in v["distances_m"]], float),
                    )
                    for v in doc["views"]
                ]
                contacts = [np.asarray(T, float).reshape(4, 4) for T in doc.get("contacts", [])]
            except (OSError, ValueError, KeyError, TypeError) as exc:
                raise _fail(f"{readings}: not a laser readings file: {exc}") from None
        else:
            raise _fail("give --readings FILE or --scene")
        cal = calibrate_lasers(lv, nominal.T_flange_laser, accuracy_m=nominal.laser_accuracy)
        tcp = None
        if contacts:
            tcp = calibrate_tcp(np.stack(contacts), cal.n_base, cal.c_m, nominal.T_flange_tcp)
        write_tool_calibration(
            tool, out, T_flange_laser=cal.T_flange_laser,
            T_flange_tcp=None if tcp is None else tcp.T_flange_tcp,
            note=f"lasers: plane fit, {int(cal.n_readings.sum())} readings"
            + ("" if tcp is None else f"; tcp: {len(contacts)} flush contacts"),
        )  # fmt: skip
    except HullscanError as exc:
        raise _fail(exc.message) from exc
    typer.echo(
        f"plane fit SD {cal.residual_rms_m * 1e3:.4f} mm "
        f"(nominal mounts {cal.nominal_rms_m * 1e3:.3f} mm); readings per laser "
        f"{cal.n_readings.astype(int).tolist()}"
    )
    typer.echo(f"predicted origin σ [mm] {np.round(cal.origin_sd_m * 1e3, 4).tolist()}")
    if tcp is not None:
        typer.echo(f"tcp contact residual {tcp.residual_rms_m * 1e3:.4f} mm")
    if truth is not None:
        T, Tt = cal.T_flange_laser, truth.T_flange_laser
        do = np.linalg.norm(T[:, :3, 3] - Tt[:, :3, 3], axis=1) * 1e3
        r = truth.laser_range
        dw = np.linalg.norm(T[:, :3, 3] + r * T[:, :3, 2] - Tt[:, :3, 3] - r * Tt[:, :3, 2], axis=1)
        typer.echo(f"vs the simulator's true mounts: origins {np.round(do, 4).tolist()} mm, "
                   f"mid-window points {np.round(dw * 1e3, 4).tolist()} mm")  # fmt: skip
        if tcp is not None:
            dt = np.linalg.norm(tcp.T_flange_tcp[:3, 3] - truth.T_flange_tcp[:3, 3])
            typer.echo(f"tcp {dt * 1e3:.4f} mm")
    typer.echo(str(out))


def _simulated_readings(
    scene: str, station: str, nominal: Any, per_laser: int, seed: int
) -> tuple[list[Any], list[Any], Any]:
    from backend.perception import LaserPlaneView
    from sim.lasers import (
        cast_lasers,
        flush_contact_poses,
        laser_plane_poses,
        surface_point,
        true_laser_tool,
    )
    from sim.scene import load_scene
    from sim.world import build_world

    world = build_world(load_scene(scene))
    k = world.scene.station_index(int(station) if station.isdigit() else station)
    truth = true_laser_tool(nominal, np.random.default_rng(seed))
    p, n = surface_point(world, k, np.array(BOARD_CENTRE_PART))
    T_bf = laser_plane_poses(nominal, p, n, np.random.default_rng(seed + 50), per_laser=per_laser)
    rng = np.random.default_rng(seed)
    lv = []
    for T in T_bf:
        r = cast_lasers(
            world, world.T_cell_base[k] @ T, truth.T_flange_laser, truth.T_flange_tcp, rng,
            range_m=truth.laser_range, tolerance_m=truth.laser_range_tolerance,
            accuracy_m=truth.laser_accuracy,
        )  # fmt: skip
        lv.append(LaserPlaneView(T, r.distances_m))
    contacts = list(flush_contact_poses(truth, p, n, np.random.default_rng(seed + 90)))
    return lv, contacts, truth
