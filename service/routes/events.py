"""Server-Sent Events: a calibration's progress, live, resumable with Last-Event-ID."""

from __future__ import annotations

import asyncio
import json
from typing import Annotated

from fastapi import APIRouter, Header, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import StreamingResponse

from demcal.service import jobs, views
from demcal.service.deps import SessionDep, TeamDep, rate_limit
from demcal.service.routes.calibrations import CalibrationId
from demcal.statuses import FINISHED_JOB_STATUSES
from demcal.storage import jobs as stored_jobs

router = APIRouter(prefix="/calibrations", tags=["calibrations"])
POLL_S = 1.0
HEARTBEAT_S = 15.0


def _read(sessions, calibration_id: int, after: int) -> tuple[list[dict], dict]:
    with sessions() as session:
        page = jobs.evaluation_page(session, calibration_id, after, 100)
        job = stored_jobs.find_job(session, calibration_id)
        if job is None:  # the route found it when the stream began; jobs are never deleted
            raise LookupError(f"calibration {calibration_id} vanished")
        summary = views.summary(job)
    return [e.model_dump(mode="json") for e in page.items], summary.model_dump(mode="json")


@router.get(
    "/{calibration_id}/events",
    summary="Live progress: `evaluation` events (id = evaluation index), `progress` events, an `end` event",
    response_class=StreamingResponse,
    responses={200: {"content": {"text/event-stream": {}}}},
    dependencies=[rate_limit("event_streams")],
)
async def calibration_events(
    calibration_id: CalibrationId,
    request: Request,
    session: SessionDep,
    team: TeamDep,
    last_event_id: Annotated[str | None, Header(
        description="resume after this evaluation index", pattern=r"^(-1|[0-9]{1,10})$")] = None,
) -> StreamingResponse:
    jobs.get_calibration(session, team, calibration_id)
    after = int(last_event_id) if last_event_id else -1
    sessions = request.app.state.sessions

    async def stream():
        nonlocal after
        last_progress, quiet_s = None, 0.0
        yield f"retry: {int(POLL_S * 1000)}\n\n"
        while not await request.is_disconnected():
            evaluations, progress = await run_in_threadpool(_read, sessions, calibration_id, after)
            for evaluation in evaluations:
                after = evaluation["index"]
                yield f"id: {after}\nevent: evaluation\ndata: {json.dumps(evaluation)}\n\n"
            changed = {k: v for k, v in progress.items() if k not in ("elapsed_s", "estimated_time_left_s")}
            if changed != last_progress:
                last_progress = changed
                yield f"event: progress\ndata: {json.dumps(progress)}\n\n"
            if progress["status"] in FINISHED_JOB_STATUSES and not evaluations:
                yield "event: end\ndata: {}\n\n"
                return
            if evaluations or quiet_s >= HEARTBEAT_S:
                quiet_s = 0.0
                if not evaluations:
                    yield ": heartbeat\n\n"
            await asyncio.sleep(POLL_S)
            quiet_s += POLL_S

    return StreamingResponse(stream(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})
