"""The API's reads and writes of jobs: submit, find, page. (The worker's are in `storage.queue`.)"""

from __future__ import annotations

from typing import Sequence

from sqlalchemy import func, select
from sqlalchemy.orm import Session, undefer

from demcal.statuses import JobStatus
from demcal.storage.models import AcceptedPoint, Evaluation, Job


def add_job(session: Session, team_id: int, kind: str, request: dict, max_evaluations: int,
            warnings: Sequence[str] = ()) -> Job:
    """Queued, committed, with the request as the worker reads it."""
    job = Job(team_id=team_id, kind=kind, status=JobStatus.QUEUED, request=request,
                      max_evaluations=max_evaluations, warnings=list(warnings), runs=[])
    session.add(job)
    session.commit()
    return job


def find_job(session: Session, job_id: int) -> Job | None:
    return session.get(Job, job_id)


def team_jobs(session: Session, team_id: int, kind: str, offset: int, limit: int) -> tuple[int, list[Job]]:
    """How many jobs of that kind the team has, and one page of them, newest first, without their requests (a
    list row shows `Job.summary`)."""
    mine = (Job.team_id == team_id, Job.kind == kind)
    total = session.scalar(select(func.count(Job.id)).where(*mine)) or 0
    jobs = session.scalars(select(Job).where(*mine).order_by(Job.id.desc()).offset(offset).limit(limit))
    return total, list(jobs)


def evaluation_at(session: Session, job_id: int, index: int) -> Evaluation:
    """One evaluation, with its simulated curves."""
    return session.scalars(
        select(Evaluation).options(undefer(Evaluation.simulated_curves))
        .where(Evaluation.job_id == job_id, Evaluation.index == index)
    ).one()


def evaluations(session: Session, job_id: int, after: int = -1, limit: int | None = None) -> list[Evaluation]:
    """In order of their job-wide index, after `after`; at most `limit`."""
    query = select(Evaluation).where(Evaluation.job_id == job_id, Evaluation.index > after) \
        .order_by(Evaluation.index)
    return list(session.scalars(query if limit is None else query.limit(limit)))


def accepted_points(session: Session, job_id: int) -> list[AcceptedPoint]:
    return list(session.scalars(
        select(AcceptedPoint).where(AcceptedPoint.job_id == job_id).order_by(AcceptedPoint.index)))
