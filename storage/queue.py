"""The job queue: claims, leases, and the worker's short transactions (every query the worker makes)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from datetime import timedelta
from typing import cast

from sqlalchemy import CursorResult, and_, func, or_, select, update
from sqlalchemy.orm import Session, aliased, sessionmaker

from demcal.optimizer import on_cheap_sample
from demcal.statuses import JobStatus
from demcal.storage.models import (
    AcceptedPoint,
    Evaluation,
    Job,
    utcnow,
)


def _claimable(now):
    # A running calibration whose lease has lapsed lost its worker.
    return or_(
        Job.status == JobStatus.QUEUED,
        and_(Job.status == JobStatus.RUNNING, Job.lease_expires_at < now),
    )


def claim_next(sessions: sessionmaker[Session], worker_id: str, lease_s: float) -> int | None:
    """Take a claimable calibration for `worker_id`, atomically: teams in turn, each team's oldest first.

    The team with the fewest jobs running goes first, so that one team's backlog does not starve the others.
    One UPDATE with the choice as a subquery, so two workers can never both win: the loser's statement finds
    the row no longer claimable. On PostgreSQL the choice skips rows another claim has locked (FOR UPDATE SKIP
    LOCKED), so that concurrent workers take the next calibration instead of all waiting on the first; SQLite
    has one writer at a time and no such clause.
    """
    now = utcnow()
    other = aliased(Job)
    running_for_team = (
        select(func.count(other.id))
        .where(other.team_id == Job.team_id, other.status == JobStatus.RUNNING,
               other.lease_expires_at >= now)
        .correlate(Job).scalar_subquery()
    )
    oldest = (select(Job.id).where(_claimable(now)).order_by(running_for_team, Job.id).limit(1)
              .with_for_update(skip_locked=True).scalar_subquery())
    with sessions.begin() as session:
        claimed = session.execute(
            update(Job)
            .where(Job.id == oldest, _claimable(now), Job.cancel_requested.is_(False))
            .values(
                status=JobStatus.RUNNING,
                worker_id=worker_id,
                lease_expires_at=now + timedelta(seconds=lease_s),
            )
            .returning(Job.id)
        ).scalar_one_or_none()
        if claimed is not None:
            session.execute(
                update(Job)
                .where(Job.id == claimed, Job.started_at.is_(None))
                .values(started_at=now)
            )
    return claimed


def renew_lease(sessions: sessionmaker[Session], job_id: int, worker_id: str, lease_s: float,
                simulations_in_flight: list[dict] | None = None) -> bool:
    """Extend the lease, and record the job's simulations running now; False when this worker no longer holds
    it."""
    with sessions.begin() as session:
        result = session.execute(
            update(Job)
            .where(
                Job.id == job_id,
                Job.worker_id == worker_id,
                Job.status == JobStatus.RUNNING,
            )
            .values(lease_expires_at=utcnow() + timedelta(seconds=lease_s),
                    simulations_in_flight=simulations_in_flight or None)
        )
        return cast(CursorResult, result).rowcount == 1


def release_lease(sessions: sessionmaker[Session], job_id: int, worker_id: str) -> None:
    """Give a running calibration back to the queue at once (graceful shutdown)."""
    with sessions.begin() as session:
        session.execute(
            update(Job)
            .where(Job.id == job_id, Job.worker_id == worker_id,
                   Job.status == JobStatus.RUNNING)
            .values(worker_id=None, lease_expires_at=utcnow(), simulations_in_flight=None)
        )


@dataclass(frozen=True)
class StoredJob:
    """What a worker reads of a claimed job before it runs it."""

    kind: str
    request: dict
    evaluations: list[Evaluation]
    """Its stored evaluations, by run then within the run (their curves not loaded)."""
    accepted_per_run: dict[int, int]
    """How many accepted points each run has stored."""
    runs: list = dataclasses.field(default_factory=list)
    """The runs as recorded at the job's first start (`start_runs`); empty before it."""


def load_job(sessions: sessionmaker[Session], job_id: int) -> StoredJob:
    with sessions() as session:
        job = session.get_one(Job, job_id)
        evaluations = session.scalars(select(Evaluation).where(Evaluation.job_id == job_id)
                                      .order_by(Evaluation.run, Evaluation.run_index)).all()
        accepted = session.execute(select(AcceptedPoint.run, func.count()).where(AcceptedPoint.job_id == job_id)
                                   .group_by(AcceptedPoint.run)).all()
        return StoredJob(job.kind, job.request, list(evaluations), {run: count for run, count in accepted},
                         list(job.runs or []))


def start_runs(sessions: sessionmaker[Session], job_id: int, runs: list[dict]) -> None:
    """Record the independent runs once; a resumed calibration keeps its record."""
    with sessions.begin() as session:
        job = session.get_one(Job, job_id)
        if not job.runs:
            job.runs = runs


class LeaseLost(Exception):
    """The job is no longer this worker's: another worker took it over (its lease ran out)."""


def store_evaluation(sessions: sessionmaker[Session], evaluation: Evaluation, worker_id: str | None = None) -> int:
    """Commit one evaluation and the running totals together; returns its calibration-wide index. With
    `worker_id`, only while that worker holds the job (else LeaseLost, and nothing is written): a worker that
    retries a store across a database outage cannot store beside the worker that took its job over."""
    owned = [] if worker_id is None else [Job.worker_id == worker_id]
    with sessions.begin() as session:
        # The counter's UPDATE comes first: it takes SQLite's write lock, so the
        # reads below are current and two runs cannot draw the same index.
        done = session.execute(
            update(Job).where(Job.id == evaluation.job_id, *owned)
            .values(evaluations_done=Job.evaluations_done + 1).returning(Job.evaluations_done)
        ).scalar_one_or_none()
        if done is None:
            raise LeaseLost(f"calibration {evaluation.job_id} is no longer held by {worker_id}")
        evaluation.index = done - 1
        session.add(evaluation)
        job = session.get_one(Job, evaluation.job_id)
        session.refresh(job)
        runs = [dict(run) for run in job.runs]
        run = runs[evaluation.run]
        run["evaluations_done"] += 1
        job.simulation_cpu_seconds += evaluation.cpu_seconds or 0.0
        if evaluation.r2_lower_bound is not None:
            job.stopped_early_evaluations += 1
            run["stopped_early_evaluations"] = run.get("stopped_early_evaluations", 0) + 1
        elif evaluation.r2 is None:
            job.failed_evaluations += 1
            run["failed_evaluations"] += 1
        elif on_cheap_sample(evaluation.optimizer_fields):
            pass  # the cheap sample's R2 is not the calibration's: never its best
        else:
            if run["best_r2"] is None or evaluation.r2 < run["best_r2"]:
                run.update(best_r2=evaluation.r2, best_parameters=evaluation.parameters,
                           best_evaluation_index=evaluation.index)
            if job.best_r2 is None or evaluation.r2 < job.best_r2:
                job.best_r2 = evaluation.r2
                job.best_evaluation_index = evaluation.index
                job.best_parameters = evaluation.parameters
        job.runs = runs
        return evaluation.index


def finish_run(sessions: sessionmaker[Session], job_id: int, run: int, stop_reason: str) -> None:
    with sessions.begin() as session:
        job = session.get_one(Job, job_id)
        runs = [dict(r) for r in job.runs]
        runs[run]["stop_reason"] = stop_reason
        job.runs = runs


def store_accepted_point(sessions: sessionmaker[Session], job_id: int, run: int, run_index: int, r2: float,
                         parameters: dict[str, float], optimizer_fields: dict[str, float]) -> None:
    """The point run `run` moved to at its evaluation `run_index` (stored already)."""
    with sessions.begin() as session:
        # Counter first, as in store_evaluation: a write opens the transaction.
        index = session.execute(
            update(Job).where(Job.id == job_id)
            .values(accepted_points=Job.accepted_points + 1).returning(Job.accepted_points)
        ).scalar_one() - 1
        evaluation_index = session.scalar(select(Evaluation.index).where(
            Evaluation.job_id == job_id, Evaluation.run == run, Evaluation.run_index == run_index))
        session.add(AcceptedPoint(job_id=job_id, index=index, run=run, evaluation_index=evaluation_index,
                                  r2=r2, parameters=parameters, optimizer_fields=optimizer_fields))


def add_warning(sessions: sessionmaker[Session], job_id: int, warning: str, key: str) -> None:
    """Add the warning unless one starting with `key` is there already (the first occurrence stays)."""
    with sessions.begin() as session:
        job = session.get_one(Job, job_id)
        if not any(existing.startswith(key) for existing in job.warnings):
            job.warnings = [*job.warnings, warning]


def cancel_requested(sessions: sessionmaker[Session], job_id: int) -> bool:
    with sessions() as session:
        return bool(session.scalar(select(Job.cancel_requested).where(Job.id == job_id)))


def finish(sessions: sessionmaker[Session], job_id: int, status: str, reason: str | None,
           uncertainty: dict | None = None) -> None:
    """The job's end; a calibration's end also carries its uncertainty (demcal.uncertainty)."""
    with sessions.begin() as session:
        session.execute(
            update(Job)
            .where(Job.id == job_id)
            .values(status=status, status_reason=reason, finished_at=utcnow(), lease_expires_at=None,
                    uncertainty=uncertainty, simulations_in_flight=None)
        )


def evaluated_points(sessions: sessionmaker[Session], job_id: int) -> list[tuple[int, dict, float | None,
                                                                                          float | None]]:
    """(index, parameters, R2, replicate dispersion) of every evaluation on the calibration's sample (not the
    cheap one of two fidelities), in order. An evaluation stopped early counts at its lower bound: the interval's
    weights are then at least its true weight, never less."""
    with sessions() as session:
        return [(index, parameters, r2, noise) for index, parameters, r2, noise, fields in session.execute(
            select(Evaluation.index, Evaluation.parameters,
                   func.coalesce(Evaluation.r2, Evaluation.r2_lower_bound), Evaluation.replicate_noise,
                   Evaluation.optimizer_fields)
            .where(Evaluation.job_id == job_id).order_by(Evaluation.index))
            if not on_cheap_sample(fields)]


@dataclass(frozen=True)
class StoredCurves:
    """What an evaluation's row holds of its simulations, per lab test (in the request's order)."""

    run: int
    run_index: int
    simulated_curves: list
    """Per lab test: the replicates' mean curves (lists), None where its simulations failed."""
    replicate_curves: list | None
    """Per lab test: each replicate's curves (with M ≥ 2 packings)."""
    tensile_strengths_mpa: list[float]
    """Each replicate disc's strength (the first Brazilian test's row: every Brazilian test shares the discs)."""
    value_test_curves: list | None = None
    """Per value test: each replicate's curves at its σ3."""


def evaluation_curves(sessions: sessionmaker[Session], job_id: int) -> list[StoredCurves]:
    """The simulated curves of every evaluation of the job, by run then within the run."""
    with sessions() as session:
        rows = session.execute(
            select(Evaluation.run, Evaluation.run_index, Evaluation.simulated_curves, Evaluation.replicate_curves,
                   Evaluation.brazilian_tests, Evaluation.value_test_curves)
            .where(Evaluation.job_id == job_id).order_by(Evaluation.run, Evaluation.run_index)).all()
    return [StoredCurves(run, run_index, simulated or [], replicates,
                         [r["tensile_strength_mpa"] for r in (discs[0]["replicates"] if discs else [])
                          if r.get("tensile_strength_mpa") is not None], value_curves)
            for run, run_index, simulated, replicates, discs, value_curves in rows]


def active_jobs(session: Session, team_id: int) -> int:
    """The team's queued and running jobs."""
    return session.scalar(select(func.count(Job.id)).where(
        Job.team_id == team_id,
        Job.status.in_((JobStatus.QUEUED, JobStatus.RUNNING)))) or 0


def request_cancel(session: Session, job_id: int) -> None:
    """A queued calibration is cancelled now; a running one after its current evaluation.

    Both are conditional UPDATEs, so a worker claiming the calibration at the
    same moment either never gets it or sees the request.
    """
    session.execute(
        update(Job)
        .where(Job.id == job_id, Job.status == JobStatus.QUEUED)
        .values(status=JobStatus.CANCELLED, status_reason="cancelled before it started",
                finished_at=utcnow(), cancel_requested=True)
    )
    session.execute(
        update(Job)
        .where(Job.id == job_id, Job.status == JobStatus.RUNNING)
        .values(cancel_requested=True)
    )
