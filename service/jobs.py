"""What the calibration and sensitivity routes share: validation, lookup, paging, cancel, noise floors."""

from __future__ import annotations

import hashlib
import json
from typing import Sequence

from fastapi import HTTPException, Request, status
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError
from pydantic import BaseModel, ValidationError
from sqlalchemy.orm import Session

from demcal.posterior import evenly_spaced_draws
from demcal.service import views
from demcal.service.lab_parsing import UploadError
from demcal.service.schemas import (
    EvaluationPage,
    JobPage,
    JobSummary,
    NoiseFloorRequest,
    PredictionRequest,
    SampleIn,
    SensitivityRequest,
)
from demcal.service.uploads import read_multipart
from demcal.statuses import FINISHED_JOB_STATUSES
from demcal.storage import jobs as stored_jobs
from demcal.storage.models import Evaluation, Job, JobKind, Team
from demcal.storage.queue import active_jobs, request_cancel
from demcal.storage.stored_requests import StoredCalibrationRequest

MAX_BODY_BYTES = 32 * 1024 * 1024


def invalid(location: tuple, message: str) -> RequestValidationError:
    return RequestValidationError([{"loc": location, "msg": message, "type": "value_error"}])


async def read_submission(request: Request) -> tuple[dict, list[dict]]:
    """The submitted JSON object, from a JSON body or a multipart form (see service.uploads), and for a form, per
    lab file what was read and converted."""
    declared_size = request.headers.get("content-length")
    if declared_size and declared_size.isdigit() and int(declared_size) > MAX_BODY_BYTES:
        raise HTTPException(status.HTTP_413_CONTENT_TOO_LARGE, f"body larger than {MAX_BODY_BYTES} bytes")
    content_type = request.headers.get("content-type", "")
    if content_type and not content_type.startswith(("application/json", "multipart/form-data")):
        raise HTTPException(status.HTTP_415_UNSUPPORTED_MEDIA_TYPE,
                            f"send application/json or multipart/form-data, not {content_type.split(';')[0]}")
    body = await read_body(request)
    if content_type.startswith("multipart/form-data"):
        try:
            async with request.form(max_files=50, max_fields=50) as form:
                return await read_multipart(form)
        except UploadError as error:
            raise invalid(error.location, str(error)) from None
    try:
        # Off the event loop: a big body must not stall /health and every other request.
        payload = await run_in_threadpool(json.loads, body.decode("utf-8"))
    except UnicodeDecodeError:
        raise invalid(("body",), "not UTF-8 text (JSON must be UTF-8)") from None
    except (ValueError, RecursionError) as error:  # ValueError: also an integer of more than 4,300 digits
        raise invalid(("body",), f"not valid JSON: {json_error(error)}") from None
    if not isinstance(payload, dict):
        raise invalid(("body",), "must be a JSON object")
    return payload, []


async def read_body(request: Request) -> bytes:
    """The body, read chunk by chunk and refused as soon as it passes the limit, declared length or not (a
    chunked upload declares none)."""
    chunks, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > MAX_BODY_BYTES:
            raise HTTPException(status.HTTP_413_CONTENT_TOO_LARGE, f"body larger than {MAX_BODY_BYTES} bytes")
        chunks.append(chunk)
    body = b"".join(chunks)
    # Starlette's form parser reads the body it has cached; the stream is spent.
    request._body = body
    return body


def json_error(error: Exception) -> str:
    return "nested too deeply" if isinstance(error, RecursionError) else str(error)


async def validated_off_the_loop(model: type[BaseModel], payload: dict):
    return await run_in_threadpool(validated, model, payload)


def validated(model: type[BaseModel], payload: dict):
    try:
        return model.model_validate(payload)
    except ValidationError as error:
        raise RequestValidationError(
            [{"loc": ("body", *e["loc"]), "msg": e["msg"], "type": e["type"]} for e in error.errors()]
        ) from None


def check_quota(session: Session, team: Team, settings, sphere_simulations: float) -> None:
    """A team's queued and running jobs, and one job's cost, are capped (settings `max_active_jobs_per_team`,
    `max_job_sphere_simulations`)."""
    if active_jobs(session, team.id) >= settings.max_active_jobs_per_team:
        raise HTTPException(status.HTTP_429_TOO_MANY_REQUESTS,
                            f"team {team.name!r} has {settings.max_active_jobs_per_team} jobs queued or running, its "
                            "limit (DEMCAL_MAX_ACTIVE_JOBS_PER_TEAM): wait for one to finish or cancel one")
    if sphere_simulations > settings.max_job_sphere_simulations:
        raise invalid(("body",), f"this job would simulate up to {sphere_simulations:.3g} sphere-simulations "
                      "(evaluations × runs × simulations per evaluation × spheres), above the limit of "
                      f"{settings.max_job_sphere_simulations:.3g} (DEMCAL_MAX_JOB_SPHERE_SIMULATIONS): ask for fewer "
                      "evaluations, runs or replicates, or a smaller sample")


def process_budget_warnings(simulations_per_evaluation: int, independent_runs: int, budget: int) -> list[str]:
    """A job whose evaluation needs more Yade processes than the worker may run at once still runs, in rounds."""
    at_once = simulations_per_evaluation * independent_runs
    if at_once <= budget:
        return []
    runs = f" × {independent_runs} independent runs" if independent_runs > 1 else ""
    return [f"each evaluation runs {simulations_per_evaluation} simulations (distinct σ3 × sample.replicates){runs}, "
            f"but a worker runs at most {budget} at once (DEMCAL_MAX_PARALLEL_SIMULATIONS): they run in "
            f"{-(-at_once // budget)} rounds, so evaluations take that many times one simulation"]


def queue_job(session: Session, team: Team, kind: str, stored_request: dict, max_evaluations: int,
              warnings: Sequence[str] = ()) -> Job:
    """Queued with the request as the worker reads it (`to_stored()`)."""
    return stored_jobs.add_job(session, team.id, kind, stored_request, max_evaluations, warnings)


def get_job(session: Session, team: Team, job_id: int, kind: str) -> Job:
    """The team's job of that kind; another team's is 404, as if it did not exist."""
    job = stored_jobs.find_job(session, job_id)
    if job is None or job.team_id != team.id or job.kind != kind:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"{kind} {job_id} not found")
    return job


def get_calibration(session: Session, team: Team, calibration_id: int) -> Job:
    return get_job(session, team, calibration_id, JobKind.CALIBRATION)


def calibration_etag(calibration: Job, with_simulations_in_flight: bool = False) -> str:
    """A weak validator of what the calibration's status and evaluation pages show: it changes whenever the worker
    stores an evaluation, a warning, a run's end or a status (and, for the status, its simulations in flight), and
    costs no read of the request or the evaluations. (A summary served as 304 keeps the elapsed and remaining times
    of its last change.)"""
    state = (calibration.status, calibration.status_reason, calibration.evaluations_done, calibration.started_at,
             calibration.finished_at, calibration.warnings, calibration.runs, calibration.uncertainty is not None,
             calibration.simulations_in_flight if with_simulations_in_flight else None)
    return 'W/"%s"' % hashlib.sha256(repr(state).encode()).hexdigest()[:20]


def best_evaluation(session: Session, calibration: Job) -> Evaluation:
    if calibration.best_evaluation_index is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"calibration {calibration.id} has no successful evaluation yet")
    return stored_jobs.evaluation_at(session, calibration.id, calibration.best_evaluation_index)


def noise_floor_analysis(session: Session, calibration: Job, options: NoiseFloorRequest) -> SensitivityRequest:
    """The sensitivity job that reruns a calibration's best point nudged, against the same lab tests."""
    best = best_evaluation(session, calibration)
    stored = StoredCalibrationRequest.model_validate(calibration.request)
    return _follow_up_analysis(
        calibration, stored, name=f"noise floor of calibration {calibration.id}",
        tests=[test.model_dump() for test in stored.tests], base=best.microparameters, repeats=options.repeats,
        repeat_nudge_relative=options.repeat_nudge_relative)


def prediction_analysis(session: Session, calibration: Job, options: PredictionRequest) -> SensitivityRequest:
    """The sensitivity job that simulates lab tests the calibration did not fit at draws of its posterior: the
    best point first (the base), then `options.draws` of the posterior's equally weighted samples, evenly spaced,
    with the calibration's fixed microparameters, objective and sample."""
    best = best_evaluation(session, calibration)
    posterior = (calibration.uncertainty or {}).get("posterior") or {}
    samples = posterior.get("samples") or []
    if len(samples) < options.draws:
        raise HTTPException(status.HTTP_409_CONFLICT, f"calibration {calibration.id} has no posterior of "
                            f"{options.draws} samples (it has {len(samples)}): a prediction needs the surrogate "
                            "posterior, computed when a calibration with uncertainty.method 'surrogate posterior' "
                            "ends")
    return _follow_up_analysis(
        calibration, StoredCalibrationRequest.model_validate(calibration.request),
        name=f"prediction by calibration {calibration.id}", tests=[test.model_dump() for test in options.tests],
        base=best.microparameters, points=evenly_spaced_draws(posterior, options.draws),
        peak_noise_share=(posterior.get("specimen_noise_share") or {}).get("peak_deviatoric_stress_mpa"))


def _follow_up_analysis(calibration: Job, stored: StoredCalibrationRequest, **fields) -> SensitivityRequest:
    """A sensitivity job on the calibration's objective and sample, with `fields`."""
    try:
        return SensitivityRequest(**fields, objective=stored.objective.model_dump(),
                                  sample=SampleIn.from_resolved(stored.sample))
    except ValidationError as error:
        # A calibration stored before a check existed may hold what a submission is refused for now.
        raise RequestValidationError([
            {"loc": ("calibration", calibration.id, *e["loc"]), "type": e["type"],
             "msg": f"calibration {calibration.id}'s stored request is refused by today's checks: {e['msg']}"}
            for e in error.errors()]) from None


def job_page(session: Session, team: Team, kind: str, page: int, page_size: int) -> JobPage:
    total, jobs = stored_jobs.team_jobs(session, team.id, kind, (page - 1) * page_size, page_size)
    return JobPage(items=[views.summary(j) for j in jobs], total=total, page=page, page_size=page_size)


def evaluation_page(session: Session, job_id: int, after: int, limit: int) -> EvaluationPage:
    evaluations = stored_jobs.evaluations(session, job_id, after, limit)
    return EvaluationPage(
        items=[views.evaluation(e) for e in evaluations],
        next_after=evaluations[-1].index if len(evaluations) == limit else None,
    )


def cancel(session: Session, job: Job) -> JobSummary:
    if job.status in FINISHED_JOB_STATUSES:
        raise HTTPException(status.HTTP_409_CONFLICT, f"{job.kind} {job.id} already {job.status}")
    request_cancel(session, job.id)
    session.commit()
    session.refresh(job)
    return views.summary(job)
