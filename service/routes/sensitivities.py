"""/sensitivities: one-at-a-time sweeps of R2 and the determinism check."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request, Response, status

from demcal.service import jobs, views
from demcal.service.deps import SessionDep, SettingsDep, TeamDep, rate_limit
from demcal.service.routes.calibrations import CalibrationId
from demcal.service.schemas import (
    EvaluationPage,
    JobCreated,
    JobPage,
    JobSummary,
    SensitivityOut,
    SensitivityRequest,
)
from demcal.service.uploads import lab_file_warnings
from demcal.storage import jobs as stored_jobs
from demcal.storage.models import Job, JobKind

router = APIRouter(prefix="/sensitivities", tags=["sensitivity analyses"])


@router.post(
    "",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=JobCreated,
    openapi_extra={"requestBody": {"required": True, "content": {
        "application/json": {"schema": {"$ref": "#/components/schemas/SensitivityRequest"}}}}},
    summary="Queue a sensitivity analysis (JSON, or multipart with one CSV per test as for calibrations)",
    dependencies=[rate_limit("submissions")],
)
async def submit_sensitivity(request: Request, response: Response, session: SessionDep, team: TeamDep,
                             settings: SettingsDep):
    payload, lab_files = await jobs.read_submission(request)
    analysis = await jobs.validated_off_the_loop(SensitivityRequest, payload)
    jobs.check_quota(session, team, settings, analysis.sphere_simulations())
    job = jobs.queue_job(session, team, JobKind.SENSITIVITY, analysis.to_stored(lab_files), analysis.points_count(),
                         lab_file_warnings(lab_files))
    url = f"/sensitivities/{job.id}"
    response.headers["Location"] = url
    return JobCreated(id=job.id, status=job.status, url=url, lab_files=lab_files)


@router.get("", response_model=JobPage, summary="List sensitivity analyses, newest first")
def list_sensitivities(
    session: SessionDep,
    team: TeamDep,
    page: Annotated[int, Query(ge=1, le=1_000_000)] = 1,
    page_size: Annotated[int, Query(ge=1, le=100)] = 20,
) -> JobPage:
    return jobs.job_page(session, team, JobKind.SENSITIVITY, page, page_size)


def _get(session, team, job_id: int) -> Job:
    return jobs.get_job(session, team, job_id, JobKind.SENSITIVITY)


@router.get("/{job_id}", response_model=SensitivityOut, summary="Progress, the R2 table and the determinism check")
def get_sensitivity(job_id: CalibrationId, session: SessionDep, team: TeamDep) -> SensitivityOut:
    job = _get(session, team, job_id)
    evaluations = stored_jobs.evaluations(session, job_id)
    return views.sensitivity(job, evaluations)


@router.get("/{job_id}/evaluations", response_model=EvaluationPage, summary="Evaluations in order")
def list_sensitivity_evaluations(
    job_id: CalibrationId,
    session: SessionDep,
    team: TeamDep,
    after: Annotated[int, Query(ge=-1, le=2**31)] = -1,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
) -> EvaluationPage:
    _get(session, team, job_id)
    return jobs.evaluation_page(session, job_id, after, limit)


@router.post("/{job_id}/cancel", status_code=status.HTTP_202_ACCEPTED, response_model=JobSummary)
def cancel_sensitivity(job_id: CalibrationId, session: SessionDep, team: TeamDep) -> JobSummary:
    return jobs.cancel(session, _get(session, team, job_id))
