"""The stored form of a job's request (the `jobs.request` JSON column): what the API writes and the worker reads.

The API checks a submission against its own schemas (service/schemas.py: limits, units, and the field and the
problem in every 422), then stores it in this form, with all that the worker needs made explicit: the sample's
sizes, the evaluation limit, GSA's sampler, the strain limit. Both sides go through these models: the API
builds one to store, the worker reads one back. These models check types and completeness, not the submission's
limits, so a job stored under older limits still runs.

Every field is required. Migration 0009 wrote, into the jobs stored before a field existed, the value that
reproduces how they ran, so that an interrupted job resumes after an upgrade with the same proposals.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict

from demcal.optimizer import OptimizerSettings


class StoredModel(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class StoredLabTest(StoredModel):
    confining_pressure_mpa: float
    axial_strain: list[float]
    deviatoric_stress_mpa: list[float]
    volumetric_strain: list[float]


class StoredBrazilianTest(StoredModel):
    tensile_strength_mpa: float
    platen_displacement_mm: list[float] | None
    force_kn: list[float] | None


class StoredBounds(StoredModel):
    lower: float
    upper: float
    start: float | None


class StoredTestWeights(StoredModel):
    triaxial: float
    ucs: float
    brazilian: float


class StoredObjective(StoredModel):
    test_weights: StoredTestWeights
    pre_peak_fraction: float | None


class StoredOptimizer(StoredModel):
    method: str
    visiting_distribution: str
    """GSA's visit sampler: `tsallis` (scipy's) since it was introduced, `student_t_legacy` before."""
    visiting_q: float
    acceptance_q: float
    initial_temperature: float
    max_chains: int
    seed: int
    target_r2: float
    max_evaluations: int
    """Per run: the request's, or 2·D·max_chains + 1."""
    independent_runs: int
    random_starts: bool
    stop_within_noise_chains: int | None
    early_stopping: bool
    # The batch Bayesian method's (absent from requests stored before it: their defaults, which no other method
    # reads).
    batch_size: int | None = None
    initial_points: int | None = None
    posterior_tolerance: float = OptimizerSettings.posterior_tolerance
    stable_rounds: int = OptimizerSettings.stable_rounds


class StoredUncertainty(StoredModel):
    method: str
    floor_multiple: float
    local_evaluations: int


class StoredSample(StoredModel):
    """The preset's name (or None for an explicit prism) and the sizes it stood for when the job was stored."""

    preset: str | None
    width_mm: float
    height_mm: float
    mean_radius_mm: float
    radius_fuzz: float
    packing_seed: int
    replicates: int


class StoredLoading(StoredModel):
    max_axial_strain: float
    """The strain limit of every simulation: the lab's longest curve's (the thesis's 0.7 % before it followed it)."""


class StoredLabFile(StoredModel):
    """What was read from one uploaded lab file, and every conversion made on the way."""

    file: str
    conversions: list[str]
    metadata: dict[str, str | float]


class StoredCalibrationRequest(StoredModel):
    name: str | None
    lab_files: list[StoredLabFile]
    """Empty for a JSON submission."""
    tests: list[StoredLabTest]
    brazilian_tests: list[StoredBrazilianTest]
    parameters: dict[str, StoredBounds]
    fixed: dict[str, float]
    optimizer: StoredOptimizer
    objective: StoredObjective
    uncertainty: StoredUncertainty
    sample: StoredSample
    loading: StoredLoading


class StoredSensitivityRequest(StoredModel):
    """A one-at-a-time sweep, or a calibration's noise floor (repeats of its best point)."""

    name: str | None
    lab_files: list[StoredLabFile]
    tests: list[StoredLabTest]
    base: dict[str, float]
    sweeps: dict[str, list[float]]
    repeats: int
    repeat_nudge_relative: float
    objective: StoredObjective
    sample: StoredSample
    loading: StoredLoading
