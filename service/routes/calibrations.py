"""/calibrations: submit, list, follow, cancel, measure the noise floor."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Header, Path, Query, Request, Response, status

from demcal.service import jobs, plausibility, views
from demcal.service.deps import SessionDep, SettingsDep, TeamDep, rate_limit
from demcal.service.schemas import (
    AcceptedPointOut,
    BestOut,
    CalibrationRequest,
    CostEstimateOut,
    EvaluationPage,
    JobCreated,
    JobPage,
    JobSummary,
    NoiseFloorRequest,
    PredictionRequest,
    SensitivityRequest,
)
from demcal.service.uploads import lab_file_warnings
from demcal.storage import jobs as stored_jobs
from demcal.storage.models import Job, JobKind

router = APIRouter(prefix="/calibrations", tags=["calibrations"])

# SQLite integers are 64-bit: a larger id is not "not found", it cannot exist.
CalibrationId = Annotated[int, Path(ge=1, le=2**63 - 1)]

_SUBMISSION_BODY = {
    "requestBody": {
        "required": True,
        "content": {
            "application/json": {"schema": {"$ref": "#/components/schemas/CalibrationRequest"}},
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "required": ["job", "tests"],
                    "properties": {
                        "job": {"type": "string", "description": "JSON: a CalibrationRequest without `tests`"},
                        "tests": {
                            "type": "array",
                            "items": {"type": "string", "format": "binary"},
                            "description": "one CSV per lab test, header axial_strain,deviatoric_stress_mpa,"
                            "volumetric_strain (volumetric_strain may be left out: a test of σd–εa alone)",
                        },
                        "confining_pressures_mpa": {
                            "type": "string",
                            "description": "σ3 per file, in file order ('1,5,10'); else read from names like "
                            "'test_5MPa.csv'",
                        },
                    },
                }
            },
        },
    }
}


@router.post(
    "",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=JobCreated,
    openapi_extra=_SUBMISSION_BODY,
    summary="Queue a calibration (JSON, or multipart with one CSV per test)",
    dependencies=[rate_limit("submissions")],
)
async def submit_calibration(
    request: Request, response: Response, session: SessionDep, team: TeamDep, settings: SettingsDep
) -> JobCreated:
    payload, lab_files = await jobs.read_submission(request)
    job = await jobs.validated_off_the_loop(CalibrationRequest, payload)
    jobs.check_quota(session, team, settings, job.sphere_simulations())
    geometry = job.sample.geometry()
    warnings = lab_file_warnings(lab_files) + job.warnings() \
        + plausibility.resolution_warnings(geometry.height_mm, geometry.width_mm, lab_files) \
        + jobs.process_budget_warnings(
        job.simulations_per_evaluation(), job.optimizer.independent_runs, settings.max_parallel_simulations)
    calibration = jobs.queue_job(session, team, JobKind.CALIBRATION, job.to_stored(lab_files),
                                 (job.max_evaluations() + job.uncertainty.local_evaluations)
                                 * job.optimizer.independent_runs, warnings)
    url = f"/calibrations/{calibration.id}"
    response.headers["Location"] = url
    cost = job.cost_estimate(settings.max_parallel_simulations)
    return JobCreated(id=calibration.id, status=calibration.status, url=url, lab_files=lab_files,
                      cost_estimate=CostEstimateOut(**vars(cost), summary=cost.sentence()))


@router.get("", response_model=JobPage, summary="List calibrations, newest first")
def list_calibrations(
    session: SessionDep,
    team: TeamDep,
    page: Annotated[int, Query(ge=1, le=1_000_000)] = 1,
    page_size: Annotated[int, Query(ge=1, le=100)] = 20,
) -> JobPage:
    return jobs.job_page(session, team, JobKind.CALIBRATION, page, page_size)


def _get_calibration(session, team, calibration_id: int) -> Job:
    return jobs.get_calibration(session, team, calibration_id)


IfNoneMatch = Annotated[str | None, Header(description="an ETag this route gave: 304 with no body while it holds")]
_CONDITIONAL: dict[int | str, dict[str, Any]] = {304: {"description": "Not modified since the ETag in If-None-Match"}}


def _not_modified(calibration: Job, if_none_match: str | None, response: Response,
                  with_simulations_in_flight: bool = False) -> Response | None:
    """304 when the client's copy is current; otherwise None, with the ETag set on the response to come."""
    etag = jobs.calibration_etag(calibration, with_simulations_in_flight)
    if if_none_match is not None and etag in (tag.strip() for tag in if_none_match.split(",")):
        return Response(status_code=status.HTTP_304_NOT_MODIFIED, headers={"ETag": etag})
    response.headers["ETag"] = etag
    return None


@router.get("/{calibration_id}", response_model=JobSummary, responses=_CONDITIONAL,
            summary="A calibration's status and progress (conditional: ETag / If-None-Match)")
def get_calibration(calibration_id: CalibrationId, session: SessionDep, team: TeamDep, response: Response,
                    if_none_match: IfNoneMatch = None) -> JobSummary | Response:
    calibration = _get_calibration(session, team, calibration_id)
    return _not_modified(calibration, if_none_match, response, with_simulations_in_flight=True) or \
        views.summary(calibration)


@router.get("/{calibration_id}/evaluations", response_model=EvaluationPage, responses=_CONDITIONAL,
            summary="Evaluations in order (conditional: ETag / If-None-Match)")
def list_evaluations(
    calibration_id: CalibrationId,
    session: SessionDep,
    team: TeamDep,
    response: Response,
    after: Annotated[int, Query(ge=-1, le=2**31, description="return evaluations with index > after")] = -1,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
    if_none_match: IfNoneMatch = None,
) -> EvaluationPage | Response:
    calibration = _get_calibration(session, team, calibration_id)
    return _not_modified(calibration, if_none_match, response) or \
        jobs.evaluation_page(session, calibration_id, after, limit)


@router.get("/{calibration_id}/accepted", response_model=list[AcceptedPointOut], summary="Accepted points in order")
def list_accepted(calibration_id: CalibrationId, session: SessionDep, team: TeamDep) -> list[AcceptedPointOut]:
    _get_calibration(session, team, calibration_id)
    return [views.accepted_point(p) for p in stored_jobs.accepted_points(session, calibration_id)]


@router.get("/{calibration_id}/best", response_model=BestOut, summary="Best parameters and curves per test")
def get_best(calibration_id: CalibrationId, session: SessionDep, team: TeamDep) -> BestOut:
    calibration = _get_calibration(session, team, calibration_id)
    return views.best(calibration, jobs.best_evaluation(session, calibration))


@router.post(
    "/{calibration_id}/noise-floor",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=JobCreated,
    summary="Queue a sensitivity job of nudged repeats of the best point: the spread of R2 is the noise floor",
    dependencies=[rate_limit("submissions")],
)
def measure_noise_floor(
    calibration_id: CalibrationId, response: Response, session: SessionDep, team: TeamDep, settings: SettingsDep,
    options: NoiseFloorRequest | None = None,
) -> JobCreated:
    calibration = _get_calibration(session, team, calibration_id)
    analysis = jobs.noise_floor_analysis(session, calibration, options or NoiseFloorRequest())
    return _queue_analysis(analysis, response, session, team, settings)


@router.post(
    "/{calibration_id}/predictions",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=JobCreated,
    summary="Queue the prediction of lab tests the calibration did not fit: a sensitivity job that simulates them "
            "at draws of its posterior and compares them with the lab's",
    dependencies=[rate_limit("submissions")],
)
def predict_unseen_tests(
    calibration_id: CalibrationId, options: PredictionRequest, response: Response, session: SessionDep,
    team: TeamDep, settings: SettingsDep,
) -> JobCreated:
    calibration = _get_calibration(session, team, calibration_id)
    analysis = jobs.prediction_analysis(session, calibration, options)
    return _queue_analysis(analysis, response, session, team, settings)


def _queue_analysis(analysis: SensitivityRequest, response: Response, session: SessionDep, team: TeamDep,
                    settings: SettingsDep) -> JobCreated:
    """A calibration's follow-up sensitivity job, within the team's quota, at /sensitivities/{id}."""
    jobs.check_quota(session, team, settings, analysis.sphere_simulations())
    job = jobs.queue_job(session, team, JobKind.SENSITIVITY, analysis.to_stored(), analysis.points_count())
    url = f"/sensitivities/{job.id}"
    response.headers["Location"] = url
    return JobCreated(id=job.id, status=job.status, url=url)


@router.post(
    "/{calibration_id}/cancel",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=JobSummary,
    summary="Cancel: a queued calibration never starts, a running one stops after its current evaluation",
)
def cancel_calibration(calibration_id: CalibrationId, session: SessionDep, team: TeamDep) -> JobSummary:
    return jobs.cancel(session, _get_calibration(session, team, calibration_id))
