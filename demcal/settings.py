"""demcal's settings: one class, read from DEMCAL_* environment variables."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="DEMCAL_", env_file=".env", extra="ignore")

    database_url: str = "sqlite:///var/demcal.db"
    """Any SQLAlchemy URL; the default is a SQLite file under ./var."""
    sqlite_busy_timeout_ms: int = 30_000
    database_pool_size: int = 40
    """Connections each process keeps open to a database server (PostgreSQL); SQLite opens one per use. At least
    the API's 40 threads (AnyIO's limiter), so that each thread can hold one."""
    database_max_overflow: int = 20
    """Connections beyond the pool under load. The API lets at most pool + overflow requests hold a session at
    once (service/deps.py): keep that, times the API and worker processes, below the server's max_connections."""
    database_pool_timeout_s: float = 30.0
    """How long a request waits for a connection before it fails (it never should: see database_max_overflow)."""

    # API
    api_workers: int = Field(1, ge=1)
    """API processes `demcal-api` starts (uvicorn's workers), sharing one port. Each has its own key cache and rate
    limits (see those settings); on SQLite (WAL) they read side by side and their few writes (submissions,
    cancellations) wait for each other under the busy timeout. None migrates: `demcal-admin upgrade` does, before."""
    api_key_cache_s: float = Field(5.0, ge=0)
    """How long an API process trusts a key it has found valid (key → team, in memory, by the key's SHA-256) before
    it reads the database again; 0 reads it on every request. The trade-off: a key revoked with `demcal-admin
    revoke-key` goes on working for up to this long in each API process."""

    # Worker
    work_dir: Path = Path("var/work")
    """Where each simulation's input, output and log go."""
    packing_cache_dir: Path = Path("var/packings")
    max_parallel_simulations: int = 2
    """Yade processes one worker runs at once (one lab test each)."""
    simulation_timeout_s: float = 3600.0
    simulation_checkpoint_sphere_iterations: float = Field(2e8, ge=0)
    """How often a long Yade run saves its state, in sphere-iterations (iterations × spheres; a step costs about
    3 µs per sphere on one core, so 2e8 is about 10 minutes at any size; 0: never). A run cut by the worker's end
    (kill -9, shutdown, a lost machine) goes on from its last save when it is asked again, bit for bit the same run.
    The saves live in `packing_cache_dir`/checkpoints, beside the packings every Dask worker reads. Runs shorter than
    the period (tiny and small) never save."""
    yade_python: str = "/usr/bin/python3"
    """Debian's interpreter, which imports Yade as a module (no open ports)."""
    poll_interval_s: float = 1.0
    executor: str | None = None
    """Where the worker runs simulations: a kind of worker/executors.py's registry ("local", "dask"). Unset: "dask"
    when `dask_scheduler` is set, else "local"."""
    dask_scheduler: str | None = None
    """`tcp://HOST:PORT` of a Dask scheduler: every simulation becomes a task of its cluster (worker/dask_simulator.py).
    Unset, simulations are local subprocesses."""
    simulation_niceness: int = 10
    """The `nice` increment of every Yade process: the API and the worker's own threads keep the CPU they need while
    simulations take the rest (0 runs them at the API's priority)."""

    # Quotas, per team
    max_active_jobs_per_team: int = 20
    """Queued and running jobs a team may have at once; one more is answered 429."""
    max_job_sphere_simulations: float = 5e8
    """A job's cost cap: evaluations × independent runs × simulations per evaluation × spheres. The thesis's
    calibration (721 evaluations × 3 tests × 42,000 spheres, paper preset) is 9e7."""
    rate_limit_submissions_per_minute: int = 30
    """Per API key and API process: job submissions (calibrations, sensitivities, noise floors, lab-file
    previews); one more is answered 429 with Retry-After. Each of the `api_workers` processes counts its own, so a
    key may get up to that many times the limit in all; the job quota above is the database's and holds across."""
    rate_limit_plots_per_minute: int = 120
    """Per key and API process: rendered plots (each costs that process a matplotlib figure)."""
    rate_limit_event_streams_per_minute: int = 30
    """Per key and API process: event streams opened (each holds one of its connections)."""
    lease_s: float = 60.0
    """A running calibration whose worker stops renewing this lease is taken over."""

    def executor_kind(self) -> str:
        """The executor the worker runs simulations with (see `executor`)."""
        return self.executor or ("dask" if self.dask_scheduler else "local")


@lru_cache
def get_settings() -> Settings:
    return Settings()
