"""The stored form of a job's request (the `jobs.request` JSON column): what the API writes and the worker reads.

The API checks a submission against its own schemas (service/schemas/: limits, units, and the field and the
problem in every 422), then stores it in this form, with all that the worker needs made explicit: the sample's
sizes, the evaluation limit, the method's stored-only settings (GSA's sampler), the strain limit. Both sides go
through these models: the API builds one to store, the worker reads one back. These models check types and
completeness, not the submission's limits, so a job stored under older limits still runs. The optimizer's model is
its method's, derived from the registry (`demcal.optimizers`): the common settings and the method's own.

Every field is required. Migration 0009 wrote, into the jobs stored before a field existed, the value that
reproduces how they ran, so that an interrupted job resumes after an upgrade with the same proposals.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Any, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, WrapValidator, create_model

from demcal.optimizer import MethodSettings
from demcal.optimizers import OPTIMIZERS, optimizer_method
from demcal.presets import SampleGeometry


class StoredModel(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class StoredLabTest(StoredModel):
    confining_pressure_mpa: float
    axial_strain: list[float]
    deviatoric_stress_mpa: list[float]
    volumetric_strain: list[float] | None
    """None for a test of σd–εa alone (every request stored before it could be holds a list)."""


class StoredBrazilianTest(StoredModel):
    tensile_strength_mpa: float
    platen_displacement_mm: list[float] | None
    force_kn: list[float] | None


class StoredStrengthTest(StoredModel):
    test_type: Literal["strength"]
    confining_pressure_mpa: float
    peak_axial_stress_mpa: float


class StoredModulusTest(StoredModel):
    test_type: Literal["moduli"]
    confining_pressure_mpa: float
    youngs_modulus_gpa: float
    poissons_ratio: float | None
    stress_range_mpa: tuple[float, float] | None


StoredValueTest = Annotated[Union[StoredStrengthTest, StoredModulusTest], Field(discriminator="test_type")]
"""One per type of `demcal.labtests.VALUE_TEST_TYPES`, as its `to_dict` writes it."""


class StoredBounds(StoredModel):
    lower: float
    upper: float
    start: float | None


class StoredTestWeights(StoredModel):
    triaxial: float
    ucs: float
    brazilian: float
    strength: float
    moduli: float


class StoredObjective(StoredModel):
    test_weights: StoredTestWeights
    pre_peak_fraction: float | None


class StoredOptimizer(StoredModel):
    """The settings every method shares; each method's stored model adds its own (`STORED_OPTIMIZERS`)."""

    method: str
    seed: int
    target_r2: float
    max_evaluations: int
    """Per run: the request's, or the method's default (GSA: 2·D·max_chains + 1)."""
    independent_runs: int
    random_starts: bool
    stop_within_noise_chains: int | None
    early_stopping: bool

    def method_settings(self) -> MethodSettings:
        """The method's own settings as stored, unchecked against today's limits (they held when it was stored)."""
        settings = optimizer_method(self.method).settings
        return settings.model_construct(**{name: getattr(self, name) for name in settings.stored_fields()})


def _stored_model(name: str) -> type[StoredOptimizer]:
    settings = OPTIMIZERS[name].settings
    # The type of each of the method's stored settings, required, without the limits a request is held to.
    fields: dict[str, Any] = {"method": (Literal[name], ...)}
    fields.update({field: (settings.model_fields[field].annotation, ...) for field in settings.stored_fields()})
    return create_model(f"Stored{name.upper()}Optimizer", __base__=StoredOptimizer, **fields)


STORED_OPTIMIZERS: dict[str, type[StoredOptimizer]] = {name: _stored_model(name) for name in OPTIMIZERS}

LEGACY_GSA_FIELDS = ("visiting_distribution", "visiting_q", "acceptance_q", "initial_temperature", "max_chains")
"""Before each method owned its settings, every job stored GSA's, whatever its method: a job of another method
that holds them ran without them, and they are dropped when it is read."""


def _validate_stored_optimizer(value: Any, _handler: Any) -> StoredOptimizer:
    if isinstance(value, StoredOptimizer):
        return value
    name = value.get("method") if isinstance(value, dict) else None
    if not isinstance(name, str):
        return StoredOptimizer.model_validate(value)  # says what is missing or wrong
    if name not in STORED_OPTIMIZERS:
        raise ValueError(f"a job of the optimizer method {name!r}, which this version does not know "
                         f"(known: {', '.join(OPTIMIZERS)})")
    if name != "gsa":
        value = {key: item for key, item in value.items() if key not in LEGACY_GSA_FIELDS}
    return STORED_OPTIMIZERS[name].model_validate(value)


if TYPE_CHECKING:
    AnyStoredOptimizer = StoredOptimizer
else:
    AnyStoredOptimizer = Annotated[Union[tuple(STORED_OPTIMIZERS.values())], WrapValidator(_validate_stored_optimizer)]
    """A stored request's `optimizer`: the model of the method it names."""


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

    def geometry(self) -> SampleGeometry:
        """The prism it stood for, on its packing seed."""
        return SampleGeometry(self.width_mm, self.height_mm, self.mean_radius_mm, self.radius_fuzz, self.packing_seed)


class StoredLoading(StoredModel):
    max_axial_strain: float
    """The strain limit of every simulation: the lab's longest curve's (the thesis's 0.7 % before it followed it)."""


class StoredLabFile(StoredModel):
    """What was read from one uploaded lab file, and every conversion made on the way."""

    file: str
    conversions: list[str]
    metadata: dict[str, str | float]
    warnings: list[str]
    """What the reader dropped from the data, or found garbled (migration 0011 gave the files stored before it
    none)."""


class StoredCalibrationRequest(StoredModel):
    name: str | None
    lab_files: list[StoredLabFile]
    """Empty for a JSON submission."""
    tests: list[StoredLabTest]
    brazilian_tests: list[StoredBrazilianTest]
    value_tests: list[StoredValueTest]
    """Peak strengths and elastic moduli (migration 0015 gave the jobs stored before it none)."""
    parameters: dict[str, StoredBounds]
    fixed: dict[str, float]
    optimizer: AnyStoredOptimizer
    objective: StoredObjective
    uncertainty: StoredUncertainty
    sample: StoredSample
    loading: StoredLoading


class StoredSensitivityRequest(StoredModel):
    """A one-at-a-time sweep, a calibration's noise floor (repeats of its best point) or its prediction of unseen
    lab tests (its posterior's draws as `points`)."""

    name: str | None
    lab_files: list[StoredLabFile]
    tests: list[StoredLabTest]
    base: dict[str, float]
    sweeps: dict[str, list[float]]
    repeats: int
    repeat_nudge_relative: float
    points: list[dict[str, float]]
    peak_noise_share: float | None
    objective: StoredObjective
    sample: StoredSample
    loading: StoredLoading
