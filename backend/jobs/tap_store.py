"""A tap scan's rows: the scan, one C-scan per tap map, the twin of the tapped region.

Stored like a UT scan's (:mod:`.kinds_scan`): the files go in through
:func:`.stored_files.store_files`, then a scan row (``completed``, or ``aborted`` after a
protective stop; telemetry ``taps.npz``, summary ``summary.json``), a C-scan row per map
(its ``cscan_tap_<metric>.npz`` grid and ``tap_<metric>.png`` image) and a twin row
(``twin.ply`` / ``twin.glb``), all in one transaction.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from backend.storage import ArtifactStore

from .stored_files import store_files

TAP_CSCAN_KINDS: dict[str, str] = {
    "tau": "contact_time",
    "k": "contact_time",
    "E": "tap_energy",
    "E_eps": "tap_energy",
    "q": "tap_modal",
    "q_full": "tap_modal",
}
"""C-scan kind of each tap map (``meta["metric"]`` tells maps of one kind apart): τ and
the stiffness k = m(π/τ)² are contact-time maps, E and E_ε energies, q and q_full the
modal-conversion metric in the half- and full-period windows."""

SCAN_SUMMARY_KEYS = (
    "completed",
    "stop_reason",
    "n_taps",
    "time_per_tap_s",
    "hold_force_median_n",
    "n_indications",
)
"""Summary values copied onto the scan row (the full document is ``summary.json``)."""


def persist_tap_scan(
    session_factory: sessionmaker[Session],
    store: ArtifactStore,
    files: dict[str, Path],
    summary: dict[str, Any],
    *,
    plan_id: str,
    job_id: str | None = None,
    station_id: str | None = None,
    session_id: str | None = None,
    part_id: str | None = None,
) -> dict[str, Any]:
    """Store the files and the scan, C-scan and twin rows of one tap scan.

    Returns:
        ``scan_id``, ``cscan_ids`` (by metric), ``twin_id`` (None without a twin) and
        ``artifacts`` (name → digest).
    """
    from backend.db import ScanState, crud

    with session_factory() as session:
        digests = store_files(session, store, files)
        scan = crud.create_scan(
            session,
            plan_id=plan_id,
            station_id=station_id,
            session_id=session_id,
            part_id=part_id,
            state=ScanState.running,
            summary={"kind": "tap", **{k: summary.get(k) for k in SCAN_SUMMARY_KEYS}},
            job_id=job_id,
        )
        crud.update_scan(
            session,
            scan_id=scan.id,
            state=ScanState.completed if summary.get("completed") else ScanState.aborted,
            telemetry_digest=digests.get("taps.npz"),
            summary_digest=digests["summary.json"],
        )
        cscan_ids: dict[str, str] = {}
        for metric, kind in TAP_CSCAN_KINDS.items():
            stem = f"tap_{metric}"
            if f"cscan_{stem}.npz" not in digests:
                continue
            row = crud.create_cscan(
                session,
                scan_id=scan.id,
                kind=kind,
                image_digest=digests.get(f"{stem}.png"),
                grid_digest=digests[f"cscan_{stem}.npz"],
                meta={
                    "metric": metric,
                    "source": f"cscan_{stem}",
                    "layer": stem,
                    "log10": True,
                    "smoothing_window_m": summary.get("window_m"),
                    "map": summary.get("map"),
                },
            )
            cscan_ids[metric] = row.id
        twin_id = None
        if "twin.ply" in digests:
            twin = crud.create_twin(
                session,
                scan_id=scan.id,
                ply_digest=digests["twin.ply"],
                glb_digest=digests.get("twin.glb"),
                metrics=summary.get("twin", {}),
                job_id=job_id,
            )
            twin_id = twin.id
        session.commit()
        return {
            "scan_id": scan.id,
            "cscan_ids": cscan_ids,
            "twin_id": twin_id,
            "artifacts": digests,
        }
