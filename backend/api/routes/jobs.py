"""``/api/v1/jobs``: submit, list, show and cancel jobs; follow one over SSE or WebSocket."""

from __future__ import annotations

import json
from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import APIRouter, Query, Request, WebSocket, WebSocketDisconnect, status
from fastapi.responses import StreamingResponse
from starlette.concurrency import run_in_threadpool

from backend.api.auth import OperatorDep, recorded_name
from backend.api.deps import (
    IdPath,
    IdQuery,
    OffsetQuery,
    Services,
    ServicesDep,
    SessionDep,
)
from backend.api.schemas import SafeStr
from backend.api.schemas.constraints import column_length
from backend.api.schemas.jobs import (
    JobCreate,
    JobKindPublic,
    JobKindsPublic,
    JobPublic,
    JobsPublic,
)
from backend.db import JobState
from backend.jobs import Event, is_final, registered_kinds, service, state_event

router = APIRouter(prefix="/jobs", tags=["jobs"])

KEEPALIVE_S = 2.0
"""Silence after which an event stream re-reads the job row and sends a keep-alive, in [s]."""


@router.post("", status_code=status.HTTP_201_CREATED)
def create_job(
    body: JobCreate, session: SessionDep, services: ServicesDep, who: OperatorDep
) -> JobPublic:
    """Submit a job; it starts as ``queued``."""
    job = service.submit(
        session,
        kind=body.kind,
        params=body.params,
        part_id=body.part_id,
        timeout_s=body.timeout_s,
        settings=services.settings,
        created_by=recorded_name(who),
    )
    services.jobs.enqueue(job.id)
    return JobPublic.model_validate(job)


@router.get("")
def read_jobs(
    session: SessionDep,
    state: Annotated[list[JobState] | None, Query()] = None,
    kind: Annotated[SafeStr | None, Query(max_length=column_length("jobs", "kind"))] = None,
    part_id: IdQuery = None,
    limit: Annotated[int, Query(ge=1, le=service.MAX_LIST_LIMIT)] = 100,
    offset: OffsetQuery = 0,
) -> JobsPublic:
    """Jobs, newest first, filtered by state(s), kind and part."""
    items, count = service.list_jobs(
        session,
        state=list(state) if state else None,
        kind=kind,
        part_id=part_id,
        limit=limit,
        offset=offset,
    )
    return JobsPublic(data=[JobPublic.model_validate(j) for j in items], count=count)


@router.get("/kinds")
def read_job_kinds() -> JobKindsPublic:
    """Registered job kinds with the JSON schema of their params."""
    kinds = [
        JobKindPublic(name=k.name, description=k.description, params_schema=k.params_schema())
        for k in registered_kinds()
    ]
    return JobKindsPublic(data=kinds, count=len(kinds))


@router.get("/{job_id}")
def read_job(job_id: IdPath, session: SessionDep) -> JobPublic:
    """One job."""
    return JobPublic.model_validate(service.get_job(session, job_id=job_id))


@router.post("/{job_id}/cancel")
def cancel_job(
    job_id: IdPath, session: SessionDep, services: ServicesDep, who: OperatorDep
) -> JobPublic:
    """Cancel a queued job now, or ask a running one to stop (409 once it finished)."""
    job = service.request_cancel(session, job_id=job_id, by=recorded_name(who))
    services.jobs.events.publish(state_event(job))
    return JobPublic.model_validate(job)


@router.post("/{job_id}/resume")
def resume_job(
    job_id: IdPath, session: SessionDep, services: ServicesDep, who: OperatorDep
) -> JobPublic:
    """Resume an ``interrupted`` robot-motion job once the robot is safe (409 otherwise)."""
    job = service.decide_interrupted(session, job_id=job_id, resume=True, by=recorded_name(who))
    services.jobs.enqueue(job.id)
    services.jobs.events.publish(state_event(job))
    return JobPublic.model_validate(job)


@router.post("/{job_id}/abort")
def abort_job(
    job_id: IdPath, session: SessionDep, services: ServicesDep, who: OperatorDep
) -> JobPublic:
    """Abort an ``interrupted`` robot-motion job: it fails, keeping what it stored (409
    otherwise)."""
    job = service.decide_interrupted(session, job_id=job_id, resume=False, by=recorded_name(who))
    services.jobs.events.publish(state_event(job))
    return JobPublic.model_validate(job)


def _snapshot(services: Services, job_id: str) -> Event:
    with services.session_factory() as session:
        event: Event = state_event(service.get_job(session, job_id=job_id))
    plain: Event = json.loads(json.dumps(event, default=str))
    return plain


async def job_event_stream(services: Services, job_id: str) -> AsyncIterator[Event]:
    """The current state of ``job_id``, then its live events, ending after the final state.

    When nothing arrives for :data:`KEEPALIVE_S` the row is re-read, so a state change whose
    event was lost (a killed worker) still reaches the client; ``{"type": "keepalive"}``
    events are yielded then.
    """
    async with services.jobs.events.subscribe(job_id) as sub:
        last = await run_in_threadpool(_snapshot, services, job_id)
        yield last
        if is_final(last):
            return
        while True:
            event = await sub.get(KEEPALIVE_S)
            if event is None:
                now = await run_in_threadpool(_snapshot, services, job_id)
                if (now["state"], now["attempts"]) != (last["state"], last["attempts"]):
                    event = now
                else:
                    yield {"type": "keepalive", "job_id": job_id}
                    continue
            if event.get("type") == "state":
                last = event
            yield event
            if is_final(event):
                return


@router.get(
    "/{job_id}/events",
    response_class=StreamingResponse,
    responses={200: {"content": {"text/event-stream": {}}}},
)
async def job_events(job_id: IdPath, request: Request, services: ServicesDep) -> StreamingResponse:
    """Server-Sent Events: ``event: state|progress|telemetry`` with a JSON ``data`` line."""
    await run_in_threadpool(_snapshot, services, job_id)  # 404 before the stream starts

    async def body() -> AsyncIterator[str]:
        seq = 0
        async for event in job_event_stream(services, job_id):
            if await request.is_disconnected():
                return
            if event["type"] == "keepalive":
                yield ": keepalive\n\n"
                continue
            seq += 1
            yield f"id: {seq}\nevent: {event['type']}\ndata: {json.dumps(event)}\n\n"

    headers = {"Cache-Control": "no-cache", "X-Accel-Buffering": "no"}
    return StreamingResponse(body(), media_type="text/event-stream", headers=headers)


@router.websocket("/{job_id}/ws")
async def job_events_ws(websocket: WebSocket, job_id: IdPath) -> None:
    """The same events as ``/events``, one JSON text message each; closes after the final state."""
    services: Services = websocket.app.state.services
    await websocket.accept()
    try:
        await run_in_threadpool(_snapshot, services, job_id)
    except Exception as exc:
        await websocket.send_json({"type": "error", "detail": str(exc)})
        await websocket.close(code=4404)
        return
    try:
        async for event in job_event_stream(services, job_id):
            if event["type"] != "keepalive":
                await websocket.send_json(event)
        await websocket.close()
    except WebSocketDisconnect:
        pass
