"""The API's reads and writes of jobs: submit, find, page. (The worker's are in `storage.queue`.)"""

from __future__ import annotations

from typing import Sequence

from sqlalchemy import func, select
from sqlalchemy.orm import Session, undefer

from demcal.statuses import JobStatus
from demcal.storage.models import AcceptedPoint, Calibration, Evaluation


def add_job(session: Session, team_id: int, kind: str, request: dict, max_evaluations: int,
            warnings: Sequence[str] = ()) -> Calibration:
    """Queued, committed, with the request as the worker reads it."""
    job = Calibration(team_id=team_id, kind=kind, status=JobStatus.QUEUED, request=request,
                      max_evaluations=max_evaluations, warnings=list(warnings), runs=[])
    session.add(job)
    session.commit()
    return job


def find_job(session: Session, job_id: int) -> Calibration | None:
    return session.get(Calibration, job_id)


def team_jobs(session: Session, team_id: int, kind: str, offset: int, limit: int) -> tuple[int, list[Calibration]]:
    """How many jobs of that kind the team has, and one page of them, newest first (requests loaded)."""
    mine = (Calibration.team_id == team_id, Calibration.kind == kind)
    total = session.scalar(select(func.count(Calibration.id)).where(*mine)) or 0
    jobs = session.scalars(
        select(Calibration).options(undefer(Calibration.request)).where(*mine).order_by(Calibration.id.desc())
        .offset(offset).limit(limit))
    return total, list(jobs)


def evaluation_at(session: Session, job_id: int, index: int) -> Evaluation:
    """One evaluation, with its simulated curves."""
    return session.scalars(
        select(Evaluation).options(undefer(Evaluation.simulated_curves))
        .where(Evaluation.calibration_id == job_id, Evaluation.index == index)
    ).one()


def evaluations(session: Session, job_id: int, after: int = -1, limit: int | None = None) -> list[Evaluation]:
    """In order of their job-wide index, after `after`; at most `limit`."""
    query = select(Evaluation).where(Evaluation.calibration_id == job_id, Evaluation.index > after) \
        .order_by(Evaluation.index)
    return list(session.scalars(query if limit is None else query.limit(limit)))


def accepted_points(session: Session, job_id: int) -> list[AcceptedPoint]:
    return list(session.scalars(
        select(AcceptedPoint).where(AcceptedPoint.calibration_id == job_id).order_by(AcceptedPoint.index)))
