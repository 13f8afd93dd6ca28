"""/calibrations: submit, list, follow, cancel."""

from __future__ import annotations

import json
from typing import Annotated

from fastapi import APIRouter, HTTPException, Path, Query, Request, Response, status
from fastapi.exceptions import RequestValidationError
from pydantic import ValidationError
from sqlalchemy import func, select
from sqlalchemy.orm import undefer

from service import views
from service.deps import SessionDep, TeamDep
from service.schemas import (
    AcceptedPointOut,
    BestOut,
    CalibrationCreated,
    CalibrationPage,
    CalibrationRequest,
    CalibrationSummary,
    EvaluationPage,
)
from service.uploads import UploadError, read_multipart
from storage.models import AcceptedPoint, Calibration, CalibrationStatus, Evaluation
from storage.queue import request_cancel

router = APIRouter(prefix="/calibrations", tags=["calibrations"])

MAX_BODY_BYTES = 32 * 1024 * 1024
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
                            "volumetric_strain",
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


def _invalid(location: tuple, message: str) -> RequestValidationError:
    return RequestValidationError([{"loc": location, "msg": message, "type": "value_error"}])


async def _submission_payload(request: Request) -> dict:
    declared_size = request.headers.get("content-length")
    if declared_size and declared_size.isdigit() and int(declared_size) > MAX_BODY_BYTES:
        raise HTTPException(status.HTTP_413_CONTENT_TOO_LARGE, f"body larger than {MAX_BODY_BYTES} bytes")
    content_type = request.headers.get("content-type", "")
    if content_type.startswith("multipart/form-data"):
        try:
            async with request.form(max_files=50, max_fields=50) as form:
                return await read_multipart(form)
        except UploadError as error:
            raise _invalid(error.location, str(error)) from None
    if content_type and not content_type.startswith("application/json"):
        raise HTTPException(status.HTTP_415_UNSUPPORTED_MEDIA_TYPE,
                            f"send application/json or multipart/form-data, not {content_type.split(';')[0]}")
    body = await request.body()
    if len(body) > MAX_BODY_BYTES:
        raise HTTPException(status.HTTP_413_CONTENT_TOO_LARGE, f"body larger than {MAX_BODY_BYTES} bytes")
    try:
        payload = json.loads(body.decode("utf-8"))
    except UnicodeDecodeError:
        raise _invalid(("body",), "not UTF-8 text (JSON must be UTF-8)") from None
    except (json.JSONDecodeError, RecursionError) as error:
        raise _invalid(("body",), f"not valid JSON: {error}") from None
    if not isinstance(payload, dict):
        raise _invalid(("body",), "must be a JSON object")
    return payload


@router.post(
    "",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=CalibrationCreated,
    openapi_extra=_SUBMISSION_BODY,
    summary="Queue a calibration (JSON, or multipart with one CSV per test)",
)
async def submit_calibration(request: Request, response: Response, session: SessionDep, team: TeamDep) -> CalibrationCreated:
    payload = await _submission_payload(request)
    try:
        job = CalibrationRequest.model_validate(payload)
    except ValidationError as error:
        raise RequestValidationError(
            [{"loc": ("body", *e["loc"]), "msg": e["msg"], "type": e["type"]} for e in error.errors()]
        ) from None
    calibration = Calibration(
        team_id=team.id,
        status=CalibrationStatus.QUEUED,
        request=job.to_stored(),
        max_evaluations=job.max_evaluations() * job.optimizer.independent_runs,
        warnings=[],
    )
    session.add(calibration)
    session.commit()
    url = f"/calibrations/{calibration.id}"
    response.headers["Location"] = url
    return CalibrationCreated(id=calibration.id, status=calibration.status, url=url)


@router.get("", response_model=CalibrationPage, summary="List calibrations, newest first")
def list_calibrations(
    session: SessionDep,
    team: TeamDep,
    page: Annotated[int, Query(ge=1, le=1_000_000)] = 1,
    page_size: Annotated[int, Query(ge=1, le=100)] = 20,
) -> CalibrationPage:
    total = session.scalar(select(func.count(Calibration.id)).where(Calibration.team_id == team.id))
    calibrations = session.scalars(
        select(Calibration).where(Calibration.team_id == team.id)
        .order_by(Calibration.id.desc()).offset((page - 1) * page_size).limit(page_size)
    )
    return CalibrationPage(
        items=[views.summary(c) for c in calibrations], total=total, page=page, page_size=page_size
    )


def _get_calibration(session, team, calibration_id: int) -> Calibration:
    """The team's calibration; another team's is 404, as if it did not exist."""
    calibration = session.get(Calibration, calibration_id)
    if calibration is None or calibration.team_id != team.id:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"calibration {calibration_id} not found")
    return calibration


@router.get("/{calibration_id}", response_model=CalibrationSummary)
def get_calibration(calibration_id: CalibrationId, session: SessionDep, team: TeamDep) -> CalibrationSummary:
    return views.summary(_get_calibration(session, team, calibration_id))


@router.get("/{calibration_id}/evaluations", response_model=EvaluationPage, summary="Evaluations in order")
def list_evaluations(
    calibration_id: CalibrationId,
    session: SessionDep,
    team: TeamDep,
    after: Annotated[int, Query(ge=-1, le=2**31, description="return evaluations with index > after")] = -1,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
) -> EvaluationPage:
    _get_calibration(session, team, calibration_id)
    evaluations = list(
        session.scalars(
            select(Evaluation)
            .where(Evaluation.calibration_id == calibration_id, Evaluation.index > after)
            .order_by(Evaluation.index)
            .limit(limit)
        )
    )
    return EvaluationPage(
        items=[views.evaluation(e) for e in evaluations],
        next_after=evaluations[-1].index if len(evaluations) == limit else None,
    )


@router.get("/{calibration_id}/accepted", response_model=list[AcceptedPointOut], summary="Accepted points in order")
def list_accepted(calibration_id: CalibrationId, session: SessionDep, team: TeamDep) -> list[AcceptedPointOut]:
    _get_calibration(session, team, calibration_id)
    points = session.scalars(
        select(AcceptedPoint).where(AcceptedPoint.calibration_id == calibration_id).order_by(AcceptedPoint.index)
    )
    return [views.accepted_point(p) for p in points]


@router.get("/{calibration_id}/best", response_model=BestOut, summary="Best parameters and curves per test")
def get_best(calibration_id: CalibrationId, session: SessionDep, team: TeamDep) -> BestOut:
    calibration = _get_calibration(session, team, calibration_id)
    if calibration.best_evaluation_index is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"calibration {calibration_id} has no successful evaluation yet")
    best = session.scalars(
        select(Evaluation)
        .options(undefer(Evaluation.simulated_curves))
        .where(Evaluation.calibration_id == calibration_id, Evaluation.index == calibration.best_evaluation_index)
    ).one()
    return views.best(calibration, best)


@router.post(
    "/{calibration_id}/cancel",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=CalibrationSummary,
    summary="Cancel: a queued calibration never starts, a running one stops after its current evaluation",
)
def cancel_calibration(calibration_id: CalibrationId, session: SessionDep, team: TeamDep) -> CalibrationSummary:
    calibration = _get_calibration(session, team, calibration_id)
    if calibration.status in CalibrationStatus.FINISHED:
        raise HTTPException(status.HTTP_409_CONFLICT, f"calibration {calibration_id} already {calibration.status}")
    request_cancel(session, calibration_id)
    session.commit()
    session.refresh(calibration)
    return views.summary(calibration)
