"""All of demcal's tables. Migrations in `migrations/versions` must follow them."""

from __future__ import annotations

from datetime import UTC, datetime

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Integer,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, deferred, mapped_column

from demcal.statuses import JobStatus


def utcnow() -> datetime:
    """Naive UTC, the form SQLite hands back."""
    return datetime.now(UTC).replace(tzinfo=None)


class Base(DeclarativeBase):
    pass


class Team(Base):
    """A lab team: it sees its own calibrations and no one else's."""

    __tablename__ = "teams"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)


class ApiKey(Base):
    """Only the key's SHA-256 is stored; `prefix` finds the row, the digest proves the key."""

    __tablename__ = "api_keys"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    team_id: Mapped[int] = mapped_column(ForeignKey("teams.id", ondelete="CASCADE"), index=True)
    prefix: Mapped[str] = mapped_column(String(16), unique=True)
    key_sha256: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    revoked_at: Mapped[datetime | None] = mapped_column(DateTime)


class JobKind:
    CALIBRATION = "calibration"
    SENSITIVITY = "sensitivity"


def request_summary(request: dict) -> dict:
    """What a status or a list row shows of a stored request: its name, sample, free parameters and σ3 per test
    (the curve tests', then the value tests'); a few hundred bytes, where the request holds the lab curves (up to
    12 tests × 20,000 points)."""
    tests = [*request.get("tests", []), *request.get("value_tests", [])]
    return {"name": request.get("name"), "sample": request.get("sample", {}),
            "free_parameters": list(request.get("parameters", {})),  # a sensitivity analysis has none
            "confining_pressures_mpa": [test["confining_pressure_mpa"] for test in tests]}


def _summary_of_inserted_request(context) -> dict:
    return request_summary(context.get_current_parameters()["request"])


class Job(Base):
    """A calibration, a sensitivity analysis or a noise floor (`kind`): its request, progress, lease and result."""

    __tablename__ = "jobs"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    team_id: Mapped[int | None] = mapped_column(ForeignKey("teams.id", name="fk_jobs_team_id_teams"),
                                                index=True)
    """NULL only for calibrations submitted before teams existed (migration 0002): no key sees them."""
    kind: Mapped[str] = mapped_column(String(16), default=JobKind.CALIBRATION)
    status: Mapped[str] = mapped_column(String(16), index=True, default=JobStatus.QUEUED)
    status_reason: Mapped[str | None] = mapped_column(Text)
    # nullable=False said again: `deferred` hides the Mapped[dict] annotation that would imply it.
    request: Mapped[dict] = deferred(mapped_column(JSON, nullable=False))
    """The validated submission as the worker reads it (storage/stored_requests.py). Loaded when read: it holds the
    lab curves, which a status poll or an authorisation check does not need."""
    summary: Mapped[dict] = mapped_column(JSON, default=_summary_of_inserted_request)
    """`request_summary(request)`, written with the request (which never changes after submission): a status poll
    and a list page read it instead of the request (migration 0010)."""
    max_evaluations: Mapped[int] = mapped_column(Integer)
    evaluations_done: Mapped[int] = mapped_column(Integer, default=0)
    failed_evaluations: Mapped[int] = mapped_column(Integer, default=0)
    stopped_early_evaluations: Mapped[int] = mapped_column(Integer, default=0)
    simulation_cpu_seconds: Mapped[float] = mapped_column(Float, default=0.0)
    """Of every stored evaluation's simulations (those measured: from revision 0007 on)."""
    accepted_points: Mapped[int] = mapped_column(Integer, default=0)
    best_r2: Mapped[float | None] = mapped_column(Float)
    best_evaluation_index: Mapped[int | None] = mapped_column(Integer)
    best_parameters: Mapped[dict | None] = mapped_column(JSON)
    warnings: Mapped[list] = mapped_column(JSON, default=list)
    runs: Mapped[list] = mapped_column(JSON, default=list)
    """Per independent annealing run: seed, start, evaluations, best R2 and parameters, how it ended."""
    uncertainty: Mapped[dict | None] = mapped_column(JSON)
    """A finished calibration's intervals per free parameter and how they were found (demcal.uncertainty)."""
    simulations_in_flight: Mapped[list | None] = mapped_column(JSON)
    """While a worker runs the job on local processes: its simulations running at its last lease renewal, each
    `demcal.executor.SimulationProgress` as a dict; None when it runs none, on Dask, or has ended."""
    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False)
    worker_id: Mapped[str | None] = mapped_column(String(128))
    lease_expires_at: Mapped[datetime | None] = mapped_column(DateTime)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(DateTime)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime)


class Evaluation(Base):
    __tablename__ = "evaluations"
    __table_args__ = (
        UniqueConstraint("job_id", "index"),
        UniqueConstraint("job_id", "run", "run_index", name="uq_evaluations_run_index"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), index=True)
    index: Mapped[int] = mapped_column(Integer)
    """Order of completion within the calibration, all runs together."""
    run: Mapped[int] = mapped_column(Integer, default=0)
    run_index: Mapped[int] = mapped_column(Integer)
    """Order within its run: what a resumed search replays."""
    optimizer_fields: Mapped[dict] = mapped_column(JSON, default=dict)
    """The optimizer's own bookkeeping for this proposal: GSA's chain and temperature, TPE's trial."""
    parameters: Mapped[dict] = mapped_column(JSON)
    microparameters: Mapped[dict] = mapped_column(JSON)
    r2: Mapped[float | None] = mapped_column(Float)
    """The objective's value; NULL when the evaluation failed or was stopped early."""
    r2_lower_bound: Mapped[float | None] = mapped_column(Float)
    """For an evaluation stopped early (status 'stopped_early'): what its R2 certainly is at least, as its curves so
    far proved; the value its optimizer was told."""
    cpu_seconds: Mapped[float | None] = mapped_column(Float)
    """The CPU time of its simulations (user + system), all tests and replicates together."""
    replicate_noise: Mapped[float | None] = mapped_column(Float)
    """With replicates: R2 of one replicate against another (mean over pairs), this evaluation's noise."""
    status: Mapped[str] = mapped_column(String(16))
    failure_reason: Mapped[str | None] = mapped_column(Text)
    tests: Mapped[list] = mapped_column(JSON)
    """Per lab test: σ3, R2 per curve, simulation diagnostics, duration, log tail on failure."""
    brazilian_tests: Mapped[list] = mapped_column(JSON, default=list)
    """Per Brazilian lab test: the lab and simulated tensile strengths, its term, each replicate's strength,
    load curve and diagnostics."""
    value_tests: Mapped[list] = mapped_column(JSON, default=list)
    """Per value test (peak strength, moduli): its type, σ3, lab and simulated values, term and status."""
    value_test_curves: Mapped[list | None] = deferred(mapped_column(JSON, nullable=True))
    """Per value test: each replicate's curves at its σ3 (what the surrogate reads its features off on replay)."""
    simulated_curves: Mapped[list] = deferred(mapped_column(JSON))
    """Per lab test: the simulated curves it was scored against (the replicates' mean), or null where a
    simulation failed."""
    replicate_curves: Mapped[list | None] = deferred(mapped_column(JSON))
    """With replicates: per lab test, each replicate's curves (null where it failed); NULL with one packing."""
    duration_s: Mapped[float] = mapped_column(Float)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)


class AcceptedPoint(Base):
    __tablename__ = "accepted_points"
    __table_args__ = (UniqueConstraint("job_id", "index"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), index=True)
    index: Mapped[int] = mapped_column(Integer)
    run: Mapped[int] = mapped_column(Integer, default=0)
    evaluation_index: Mapped[int] = mapped_column(Integer)
    """The evaluation's `index` (calibration-wide)."""
    optimizer_fields: Mapped[dict] = mapped_column(JSON, default=dict)
    r2: Mapped[float] = mapped_column(Float)
    parameters: Mapped[dict] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
