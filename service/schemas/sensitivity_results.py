"""A sensitivity job's result as the API shows it (SensitivityOut): the table of its sweeps, the determinism (or noise
floor) of its repeats and, for a calibration's prediction, its points against the unseen lab tests."""

from __future__ import annotations

from pydantic import BaseModel

from demcal.service.schemas.jobs import JobSummary
from demcal.statuses import EvaluationStatus


class SensitivityRowOut(BaseModel):
    parameter: str
    value: float
    r2: float | None
    r2_per_test: list[float | None]
    status: EvaluationStatus
    failure_reason: str | None


class DeterminismOut(BaseModel):
    runs: int
    repeat_nudge_relative: float
    """0 for exact repeats; otherwise repeat k ran the base point scaled by (1 + k·nudge)."""
    r2_values: list[float | None]
    spread: float | None
    """max − min of R2 over the runs of the base point: 0 when exact repeats are deterministic, the noise
    floor when they are nudged."""
    standard_deviation: float | None
    deterministic: bool | None
    """Exact repeats: True when the spread is exactly 0. None with fewer than two successful runs or nudged repeats."""


class PredictedTestOut(BaseModel):
    """One unseen lab test against the simulations at the posterior's draws."""

    confining_pressure_mpa: float
    lab_peak_deviatoric_stress_mpa: float
    simulated_peaks_mpa: list[float]
    """One per draw whose simulation succeeded."""
    mean_mpa: float | None
    sd_mpa: float | None
    lab_within_range: bool | None
    """Whether the lab's peak lies between the smallest and the largest simulated one (None before two draws)."""
    band_mpa: list[float] | None = None
    """The 95 % band of a new specimen's peak: the draws' mean ± 1.96·√(their variance + (share × mean)²), the share
    being a specimen's noise at this test's σ3 where the sample's packing scatter is measured (demcal.scatter_prior),
    else the calibration's measured specimen noise (None where neither is, or before two draws)."""
    lab_within_band: bool | None = None
    r2: list[float | None]
    """Each draw's R2 of this test's curves against the lab's."""


class PredictionOut(BaseModel):
    draws: int
    done: int
    failed: int
    tests: list[PredictedTestOut]


class SensitivityOut(BaseModel):
    job: JobSummary
    base_microparameters: dict[str, float]
    base_r2: float | None
    table: list[SensitivityRowOut]
    determinism: DeterminismOut
    prediction: PredictionOut | None = None
    """With `points`: how the simulations at them compare with the lab tests (a calibration's prediction)."""
