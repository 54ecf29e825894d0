"""The ``csfa`` job kind: autonomous surface discovery (thesis ch. 3) in the job's cell.

Params: scene (a built-in name), station, start_point (base frame [m]), spacing, kappa_max,
voxel (default Eq. 3.11b), standoff, reference (the raster direction), seed. Progress is
``n points found, m open`` with the simulated time; ``robot.state`` events (as the scan job)
at about 25 Hz of wall time and a ``csfa.point`` event per found point (its index, simulated
time and the open list's length: the fill growing). Result: the summary and the artifacts of docs/csfa-format.md
(``points.npz``, ``summary.json``, ``truth/part_base.ply``).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field

from .context import JobContext
from .errors import InvalidJobParamsError, JobError
from .kinds_sim import SceneName, load_builtin_scene
from .registry import job_kind
from .stored_files import store_files

PUBLISH_PERIOD_S = 0.04
"""Wall-clock period of ``robot.state`` events [s] (25 Hz)."""
Coordinate = Annotated[float, Field(ge=-3.0, le=3.0, allow_inf_nan=False)]
Direction = Annotated[float, Field(ge=-1.0, le=1.0, allow_inf_nan=False)]


class CsfaParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    scene: SceneName
    station: int = Field(0, ge=0)
    start_point: tuple[Coordinate, Coordinate, Coordinate] = Field(
        description="First surface point in the station's base frame [m]."
    )
    spacing: float = Field(0.03, ge=0.025, le=0.2, description="Step λ [m].")
    kappa_max: float = Field(3.5, ge=0.0, le=60.0, description="Largest curvature [1/m].")
    voxel: float | None = Field(None, gt=0.0, le=0.2, description="Voxel [m]; Eq. 3.11b.")
    standoff: float = Field(0.001, gt=-0.005, lt=0.005, description="Tcp height [m].")
    reference: tuple[Direction, Direction, Direction] = (1.0, 0.0, 0.0)
    measure_on_move: bool = Field(
        True, description="Read the lasers on the move between neighbours (else stop at each)."
    )
    seed: int = 0


class CsfaStoppedError(JobError):
    """The run lost the surface (the job fails with this reason, its points stored)."""


@job_kind("csfa", params=CsfaParams, moves_robot=True)
def csfa_job(ctx: JobContext, params: CsfaParams) -> dict[str, Any]:
    """Discover the reachable surface from one point with the tool's lasers."""
    from backend.core.errors import HullscanError
    from backend.csfa import CsfaConfig, write_csfa_dir

    ctx.report(0.01, stage="loading", message=params.scene)
    load_builtin_scene(params.scene, ctx.cell)
    cfg = CsfaConfig(
        spacing_m=params.spacing,
        kappa_max=params.kappa_max,
        voxel_m=params.voxel,
        standoff_m=params.standoff,
        reference=params.reference,
        measure_on_move=params.measure_on_move,
    )
    try:
        cell = ctx.cell.csfa_station(
            params.scene, params.station, start_point=params.start_point, seed=params.seed
        )
    except HullscanError as exc:
        raise _job_error(exc) from exc
    last = [0.0]
    seen = [0]

    def on_progress(n: int, n_open: int, t_s: float) -> None:
        ctx.check_cancelled()
        s = cell.robot.state()
        now = time.monotonic()
        if now - last[0] >= PUBLISH_PERIOD_S:
            last[0] = now
            ctx.publish(
                "robot.state", {"t": s.t_s, "q": s.q.tolist(), "T_base_tcp": s.T_base_tcp.tolist()}
            )
        for i in range(seen[0], n):  # a call may bring more than one point
            ctx.publish("csfa.point", {"i": i, "t": t_s, "n_open": n_open})
        seen[0] = max(seen[0], n)
        # the total is unknown until the fill closes: the open list's share of the work
        ctx.report(
            0.05 + 0.85 * n / (n + n_open + 1),
            stage="discovering",
            message=f"{n} points found, {n_open} open, {t_s:.0f} s simulated",
        )

    try:
        res = cell.run(params.start_point, config=cfg, on_progress=on_progress)
    except HullscanError as exc:
        raise _job_error(exc) from exc
    for i in range(seen[0], len(res.p)):  # points the last progress call did not see
        ctx.publish("csfa.point", {"i": i, "t": float(res.t[i]), "n_open": 0})
    ctx.report(0.92, stage="storing")
    with tempfile.TemporaryDirectory() as tmp:
        cell.write_truth(Path(tmp))
        summary = write_csfa_dir(
            res,
            tmp,
            scene=params.scene,
            station=params.station,
            truth=cell.truth_errors(res.p, res.n),
        )
        files = {
            name: Path(tmp) / name for name in ("points.npz", "summary.json", "truth/part_base.ply")
        }
        with ctx.session_factory() as session:
            digests = store_files(session, ctx.store, files)
            session.commit()
    if res.stopped_because == "surface_lost":
        raise CsfaStoppedError(
            f"the lasers lost the surface after {len(res.p)} points; the points found are "
            f"stored (summary.json {digests['summary.json']})"
        )
    return {"summary": summary, "artifacts": digests}


def _job_error(exc: Any) -> JobError:
    """A user's mistake (a start off the part, a bad station) as invalid params (4xx)."""
    from backend.core.errors import InvalidInputError

    cls = InvalidJobParamsError if isinstance(exc, InvalidInputError) else JobError
    return cls(exc.message, field=f"params.{exc.field}" if exc.field else None)
