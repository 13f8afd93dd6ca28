"""A job as the API shows it: the answer to a submission (JobCreated), its summary (JobSummary: status, progress,
rate, best so far, each run's and the runs' statistics, the uncertainty once finished) and a page of summaries
(JobPage)."""

from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel

from demcal.service.schemas.lab_files import LabFileReport
from demcal.service.schemas.uncertainty import UncertaintyOut
from demcal.statuses import JobStatus

Status = JobStatus


class CostEstimateOut(BaseModel):
    """What the job should cost, from the measured cost of one simulation per sphere, height and σ3
    (docs/scale.md): an estimate, not a limit."""

    simulations: int
    core_hours: float
    wall_hours: float
    """With `parallel_simulations` at once; a cluster with more runs a bayesian round, or GSA's runs, faster."""
    parallel_simulations: int
    slowest_simulation_hours: float
    summary: str


class JobCreated(BaseModel):
    id: int
    status: Status
    url: str
    lab_files: list[LabFileReport] = []
    """For a multipart submission: per file, what was read and converted."""
    cost_estimate: CostEstimateOut | None = None
    """For a calibration: its estimated cost with the worker's budget of simulations at once."""


class RunSummary(BaseModel):
    """One independent annealing run of a calibration."""

    run: int
    seed: int
    start: dict[str, float]
    evaluations_done: int
    failed_evaluations: int
    stopped_early_evaluations: int = 0
    best_r2: float | None
    best_parameters: dict[str, float] | None
    best_evaluation_index: int | None
    stop_reason: str | None
    """None while the run goes on."""
    method_settings: dict | None = None
    """The method's own settings as the run uses them, fixed at its first start (the bayesian method's batch_size
    from the executor, unless given)."""


class ParameterStatistics(BaseModel):
    """Across the runs' best points, as the thesis's Table 4.1."""

    mean: float
    std: float
    """Sample standard deviation (n − 1); 0 for a single run."""
    runs: int


class SimulationInFlightOut(BaseModel):
    """One simulation running now (`demcal.executor.SimulationProgress`)."""

    test: str
    replicate: int
    elapsed_s: float
    axial_strain_percent: float | None
    """The loading's last recorded axial strain; null before its first point and for the Brazilian disc."""
    strain_limit_percent: float | None


class JobSummary(BaseModel):
    id: int
    kind: Literal["calibration", "sensitivity"]
    name: str | None
    status: Status
    status_reason: str | None
    warnings: list[str]
    sample: dict
    free_parameters: list[str]
    confining_pressures_mpa: list[float]
    evaluations_done: int
    failed_evaluations: int
    stopped_early_evaluations: int
    """Evaluations whose simulations were stopped once their curves proved the optimizer would reject them
    (optimizer.early_stopping)."""
    simulation_cpu_seconds: float
    """CPU time of the simulations so far, all evaluations together."""
    max_evaluations: int
    best_r2: float | None
    best_parameters: dict[str, float] | None
    best_evaluation_index: int | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    elapsed_s: float | None
    evaluations_per_hour: float | None
    estimated_time_left_s: float | None
    """Evaluations left at the rate so far; an upper bound, since convergence may come first."""
    runs: list[RunSummary]
    parameter_statistics: dict[str, ParameterStatistics]
    uncertainty: UncertaintyOut | None = None
    """Once the calibration has finished: an interval per free parameter."""
    simulations_in_flight: list[SimulationInFlightOut] = []
    """While it runs on the worker's local processes: its simulations running at the worker's last lease renewal
    (every lease_s / 3, 20 s by default), each with its axial strain so far; empty on Dask and once ended."""


class JobPage(BaseModel):
    items: list[JobSummary]
    total: int
    page: int
    page_size: int
