"""The ``regate`` job kind: remake a stored scan's UT maps with new gates, without rescanning.

Params: ``scan_id``, optional ``gates`` (a ``backend.ndt.GateSet`` document, docs/ndt.md;
missing gates resolve from the A-scans), ``material`` (``backend.ndt.MATERIALS``; default
the one the scan recorded) and ``scales`` (colour ranges by map kind, display units). The
scan's stored ``ascans.npz``, ``summary.json`` (and ``gates.json``, ``twin.ply`` when there)
are read from the artifact store, ``backend.reconstruction.regate_scan_dir`` rewrites the
maps, ``gates.json``, ``indications.json`` and the twin's UT layers, and the job stores them
as artifacts with new ``cscans`` rows (``meta.source = "regate"``). Malformed gates or an
unknown material are refused at submission (422); gates outside the stored A-scans' window
fail the job with the NDT stage's message.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from .context import JobContext
from .errors import JobError
from .references import RowId
from .registry import job_kind
from .stored_files import store_files

_READ = ("ascans.npz", "summary.json", "gates.json", "twin.ply")
_CSCAN_KINDS = ("amplitude", "tof", "thickness")


MaterialName = Literal["CFRP", "GFRP"]
"""The names of ``backend.ndt.MATERIALS`` (a test keeps them equal)."""


class RegateParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    scan_id: RowId
    gates: dict[str, Any] | None = Field(None, description="GateSet document (docs/ndt.md).")
    material: MaterialName | None = Field(None, description="Part material; default: the scan's.")
    scales: dict[str, tuple[float, float]] | None = None

    @field_validator("gates")
    @classmethod
    def _gates(cls, v: dict[str, Any] | None) -> dict[str, Any] | None:
        """Malformed gates are refused at submission (422), not when the job runs."""
        from backend.ndt import GateSet, NdtError

        if v is not None:
            try:
                GateSet.from_dict(v)
            except (NdtError, TypeError, ValueError) as exc:
                raise ValueError(getattr(exc, "message", None) or str(exc)) from None
        return v


@job_kind("regate", params=RegateParams)
def regate_job(ctx: JobContext, params: RegateParams) -> dict[str, Any]:
    """Regate a stored scan's A-scans into new C-scans, indications and twin layers."""
    from backend.db import Job, crud
    from backend.ndt import GateSet
    from backend.reconstruction import regate_scan_dir

    gates = GateSet.from_dict(params.gates) if params.gates is not None else None
    ctx.report(0.05, stage="loading", message=params.scan_id)
    with ctx.session_factory() as session:
        scan = crud.get_scan(session, scan_id=params.scan_id)
        job = session.get(Job, scan.job_id) if scan.job_id else None
        result = (job.result or {}) if job is not None else {}
    digests: dict[str, str] = dict(result.get("artifacts") or {})
    if "ascans.npz" not in digests or "summary.json" not in digests:
        raise JobError(f"scan {params.scan_id} has no stored ascans.npz/summary.json to regate")
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        for name in _READ:
            if name in digests:
                (d / name).write_bytes(ctx.store.read_bytes(digests[name]))
        ctx.report(0.2, stage="gating")
        res = regate_scan_dir(d, gates=gates, material=params.material, scales=params.scales)
        ctx.report(0.8, stage="storing")
        with ctx.session_factory() as session:
            stored = store_files(session, ctx.store, res.files)
            ids = []
            for kind in _CSCAN_KINDS:
                if f"cscan_{kind}.npz" not in stored:
                    continue
                row = crud.create_cscan(
                    session,
                    scan_id=params.scan_id,
                    kind=kind,
                    image_digest=stored.get(f"cscan_{kind}.png"),
                    grid_digest=stored[f"cscan_{kind}.npz"],
                    meta={"source": "regate", "gates": stored.get("gates.json")},
                )
                ids.append(row.id)
            session.commit()
    return {
        "scan_id": params.scan_id,
        "cscan_ids": ids,
        "artifacts": stored,
        "indications": len(res.outputs.indications),
        "gain_db": res.outputs.gates.gain_db,
    }
