"""The API's request and response bodies (Pydantic), apart from the ORM models."""

from __future__ import annotations

import math
from datetime import datetime
from typing import Literal, Sequence, get_args

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from demcal.calibration import MIN_CURVE_POINTS
from demcal.parameters import MICROPARAMETERS, PARAMETER_NAMES
from demcal.presets import (
    SAMPLE_PRESETS,
    LoadingProtocol,
    SampleGeometry,
)
from demcal.sensitivity import first_given_point
from demcal.service import plausibility
from demcal.service.optimizer_schemas import AnyOptimizerIn, default_optimizer
from demcal.statuses import EvaluationStatus, JobStatus
from demcal.storage.stored_requests import StoredCalibrationRequest, StoredSample, StoredSensitivityRequest
from demcal.uncertainty import DEFAULT_FLOOR_MULTIPLE
from demcal.uncertainty import DEFAULT_METHOD as DEFAULT_UNCERTAINTY_METHOD
from demcal.uncertainty import METHODS as UNCERTAINTY_METHODS

MAX_POINTS_PER_TEST = 20_000
MAX_TESTS = 12
MAX_SPHERES = 200_000
MIN_MEAN_RADIUS_MM = 1e-3
MAX_DEVIATORIC_STRESS_MPA = 10_000.0
MAX_REPLICATES = 16
MAX_LOCAL_EVALUATIONS = 200

# Physically admissible values, whatever the search bounds.
PARAMETER_LIMITS: dict[str, tuple[float, float]] = {
    "em_gpa": (0.0, 2000.0),
    "ks_kn": (0.0, 10.0),
    "t_mpa": (0.0, 10_000.0),
    "c_mpa": (0.0, 10_000.0),
    "phi_b_deg": (0.0, 89.0),
    "phi_c_deg": (0.0, 89.0),
    "damping": (0.0, 0.99),
}

_PARAMETER_DOC = "; ".join(
    f"`{p.name}`: {p.symbol}, {p.description} [{p.unit}] (Table 3.2: {p.default:g})" for p in MICROPARAMETERS.values()
)


def check_parameter_values(name: str, values: list[float]) -> None:
    if name not in MICROPARAMETERS:
        raise ValueError(f"unknown parameter {name!r}; known: {', '.join(PARAMETER_NAMES)}")
    low, high = PARAMETER_LIMITS[name]
    for value in values:
        if not (low <= value <= high) or not math.isfinite(value):
            raise ValueError(f"{name} = {value:g} is outside its admissible range [{low:g}, {high:g}]")
        plausibility.check_modulus(name, value)


def _check_distinct_specimens(tests: list["LabTestIn"]) -> None:
    """Several specimens may share a σ3; the same specimen twice would count its accidents twice."""
    seen: dict[tuple, int] = {}
    for index, test in enumerate(tests):
        key = (test.confining_pressure_mpa, tuple(test.axial_strain), tuple(test.deviatoric_stress_mpa),
               tuple(test.volumetric_strain or ()))
        if key in seen:
            raise ValueError(f"tests {seen[key]} and {index} are the same specimen (identical curves at σ3 = "
                             f"{test.confining_pressure_mpa:g} MPa): give each specimen once")
        seen[key] = index


# Spelt out for the type checker; checked against the core's registry at import.
UncertaintyMethod = Literal["surrogate posterior", "indistinguishable set", "noise likelihood"]
assert set(get_args(UncertaintyMethod)) == set(UNCERTAINTY_METHODS), "UncertaintyMethod must list the methods"


class StrictModel(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class LabTestIn(StrictModel):
    """One triaxial test; at σ3 = 0, an unconfined compression (UCS) test. Compression is positive for stress and
    strain. Without volumetric_strain (null or absent), R2 scores its σd–εa curve alone, at half a test's weight
    (one curve pair instead of two)."""

    confining_pressure_mpa: float = Field(ge=0, le=1000, description="σ3 = σ2, MPa; 0 for an unconfined "
                                          "compression (UCS) test, whose deviatoric stress is σ1")
    axial_strain: list[float] = Field(description="axial engineering strain, fraction (0.005 = 0.5 %), increasing")
    deviatoric_stress_mpa: list[float] = Field(description="σ1 − σ3, MPa")
    volumetric_strain: list[float] | None = Field(
        None, description="volumetric strain, fraction, compaction positive, one value per point; null or absent "
        "for a test of σd–εa alone, which is then scored on σd–εa only")

    @model_validator(mode="after")
    def _curves_are_scorable(self) -> "LabTestIn":
        volumetric = self.volumetric_strain
        lengths = {len(self.axial_strain), len(self.deviatoric_stress_mpa)}
        if volumetric is not None:
            lengths.add(len(volumetric))
        if len(lengths) != 1:
            given = "" if volumetric is None else f", {len(volumetric)}"
            raise ValueError(
                f"axial_strain, deviatoric_stress_mpa{'' if volumetric is None else ' and volumetric_strain'} must "
                f"have equal lengths, got {len(self.axial_strain)}, {len(self.deviatoric_stress_mpa)}{given}"
                + (" (a test without εv: omit volumetric_strain, or give it null)" if volumetric == [] else "")
            )
        points = len(self.axial_strain)
        if points < MIN_CURVE_POINTS:
            raise ValueError(f"a test needs at least {MIN_CURVE_POINTS} points, got {points}")
        if points > MAX_POINTS_PER_TEST:
            raise ValueError(f"a test may have at most {MAX_POINTS_PER_TEST} points, got {points}")
        plausibility.check_signs(self)
        check_increasing_strain(self.axial_strain, self.deviatoric_stress_mpa)
        if not any(self.deviatoric_stress_mpa):
            raise ValueError("deviatoric_stress_mpa is zero everywhere")
        if volumetric is not None and not any(volumetric):
            raise ValueError("volumetric_strain is zero everywhere: for a test without εv, omit volumetric_strain "
                             "(or give it null)")
        if max(abs(v) for v in self.axial_strain) > 1.0 or max(map(abs, volumetric or [0.0])) > 1.0:
            raise ValueError("strains are fractions: a magnitude above 1 (100 %) is not a triaxial test")
        if max(abs(v) for v in self.deviatoric_stress_mpa) > MAX_DEVIATORIC_STRESS_MPA:
            raise ValueError(
                f"deviatoric_stress_mpa must be at most {MAX_DEVIATORIC_STRESS_MPA:g} MPa in magnitude: "
                "is it in Pa or kPa?"
            )
        plausibility.check_compression_test(self)
        return self


def check_increasing_strain(axial_strain: list[float], deviatoric_stress_mpa: list[float]) -> None:
    """Strictly increasing axial strain, as a strain-controlled simulation's; a fall is named with where it is
    (after the peak: a class II snap-back, whose points a lab-file upload drops)."""
    peak = max(range(len(deviatoric_stress_mpa)), key=deviatoric_stress_mpa.__getitem__)
    for i in range(1, len(axial_strain)):
        if not axial_strain[i] > axial_strain[i - 1]:
            where = ("after the peak: a class II snap-back? Leave out the points where the strain falls back (an "
                     "uploaded lab file has them dropped, with a warning)" if i > peak else
                     f"before the peak (point {peak}): is the curve garbled, or are the columns mixed up?")
            raise ValueError(f"axial_strain must be strictly increasing: point {i} ({axial_strain[i]:g}) is not "
                             f"above point {i - 1} ({axial_strain[i - 1]:g}), {where}")


MAX_TENSILE_STRENGTH_MPA = 500.0


class BrazilianTestIn(StrictModel):
    """One Brazilian (indirect tensile) test: its tensile strength σt = 2P/(πDt) from the peak load P of a disc of
    diameter D and thickness t, and optionally its load curve. The strength is scored; the curve is kept and
    plotted beside the simulated one."""

    tensile_strength_mpa: float = Field(gt=0, le=MAX_TENSILE_STRENGTH_MPA, description="σt, MPa")
    platen_displacement_mm: list[float] | None = Field(
        None, description="platen closing displacement, mm, increasing; with force_kn")
    force_kn: list[float] | None = Field(None, description="platen load, kN; with platen_displacement_mm")

    @model_validator(mode="after")
    def _curve_is_whole(self) -> "BrazilianTestIn":
        displacement, force = self.platen_displacement_mm, self.force_kn
        if (displacement is None) != (force is None):
            raise ValueError("give platen_displacement_mm and force_kn together, or neither")
        if displacement is not None and force is not None:
            if len(displacement) != len(force):
                raise ValueError(f"platen_displacement_mm and force_kn must have equal lengths, got "
                                 f"{len(displacement)} and {len(force)}")
            if not 2 <= len(displacement) <= MAX_POINTS_PER_TEST:
                raise ValueError(f"a Brazilian load curve needs 2 to {MAX_POINTS_PER_TEST} points, got "
                                 f"{len(displacement)}")
            if any(b <= a for a, b in zip(displacement, displacement[1:], strict=False)):
                raise ValueError("platen_displacement_mm must be strictly increasing")
        return self


class ParameterBoundsIn(StrictModel):
    lower: float
    upper: float
    start: float | None = Field(default=None,
                                description="first point of the search; the middle of the bounds if absent")

    @model_validator(mode="after")
    def _ordered(self) -> "ParameterBoundsIn":
        if not self.lower < self.upper:
            raise ValueError(f"lower ({self.lower:g}) must be below upper ({self.upper:g})")
        if self.start is not None and not self.lower <= self.start <= self.upper:
            raise ValueError(f"start ({self.start:g}) must lie within [{self.lower:g}, {self.upper:g}]")
        return self


class LabTestWeightsIn(StrictModel):
    """The weight of each test type in the objective's weighted mean (docs/lab_tests.md)."""

    triaxial: float = Field(1.0, ge=0.0, le=1000.0)
    ucs: float = Field(1.0, ge=0.0, le=1000.0)
    brazilian: float = Field(0.5, ge=0.0, le=1000.0, description="a strength weighs like one curve pair by default")


class ObjectiveIn(StrictModel):
    """How a simulated test is scored against the lab's."""

    test_weights: LabTestWeightsIn = Field(default_factory=LabTestWeightsIn)

    pre_peak_fraction: float | None = Field(
        None, ge=0.3, le=1.0, description="null: the thesis's R2 over the whole curves. A fraction such as 0.8: "
        "R2 of the curves only up to the lab's onset of dilatancy (its maximum of εv) and at most that fraction "
        "of its strain at peak σd, plus the squared relative error of the peak σd. Small samples are chaotic from "
        "the onset of dilatancy on (a 1e-6 nudge costs R2 ≈ 1e-2); this variant leaves that stretch out"
    )


class UncertaintyIn(StrictModel):
    """How the finished calibration's interval per parameter is found (demcal.uncertainty; its coverage of the
    truth is measured in docs/benchmarks.md)."""

    method: UncertaintyMethod = Field(
        DEFAULT_UNCERTAINTY_METHOD, description="surrogate posterior: the 2.5–97.5 % credible intervals of the "
        "posterior of a Gaussian-process surrogate of every evaluation's peak σd, strain and εv at the peak, modulus "
        "and tensile strength, with a likelihood whose variance is their learned noise (samples, correlations and "
        "predictive bands in `posterior`); indistinguishable set: the range of the evaluated points whose R2 is "
        "within floor_multiple × the expected floor of the best; noise likelihood: mean ± 2 sd of all evaluated "
        "points weighted by exp(−ΔR2 / (floor_multiple × floor))",
    )
    floor_multiple: float = Field(DEFAULT_FLOOR_MULTIPLE, gt=0.0, le=100.0)
    local_evaluations: int = Field(
        0, ge=0, le=MAX_LOCAL_EVALUATIONS, description="after the search, this many evaluations in a Latin "
        "hypercube around its best (± 15 % of each bound's width), so that the interval rests on the best's "
        "neighbourhood, which a global search visits sparsely",
    )


class SampleIn(StrictModel):
    """A named preset, or an explicit prism (all three sizes, in mm)."""

    preset: Literal["tiny", "small", "paper"] | None = Field(
        None, description="tiny ≈ 300 spheres (tests), small ≈ 1,500, paper = the thesis's 44.3 × 88.6 mm"
    )
    width_mm: float | None = Field(None, gt=0, le=1000)
    height_mm: float | None = Field(None, gt=0, le=2000)
    # A floor: below it the estimated sphere count under- or overflows a float (schemathesis sent 1e-300).
    mean_radius_mm: float | None = Field(None, ge=MIN_MEAN_RADIUS_MM, le=100)
    radius_fuzz: float = Field(1.0 / 3.0, ge=0.0, lt=1.0, description="radii uniform in mean·(1 ± fuzz)")
    packing_seed: int = Field(1, ge=0, le=2**31 - 1)
    replicates: int = Field(
        1, ge=1, le=MAX_REPLICATES, description="M: every lab test is simulated on M packings (packing_seed, "
        "packing_seed + 1, …) and scored against their mean curve; M ≥ 2 measures each evaluation's noise and "
        "gives the calibration its intervals",
    )

    @model_validator(mode="after")
    def _one_way(self) -> "SampleIn":
        sizes = (self.width_mm, self.height_mm, self.mean_radius_mm)
        if self.preset is not None and any(v is not None for v in sizes):
            raise ValueError("give either preset or width_mm, height_mm and mean_radius_mm, not both")
        if self.preset is None:
            if self.width_mm is None or self.height_mm is None or self.mean_radius_mm is None:
                raise ValueError("without a preset, width_mm, height_mm and mean_radius_mm are all required")
            geometry = self.geometry()
            if self.width_mm < 4 * self.mean_radius_mm * (1 + self.radius_fuzz):
                raise ValueError("width_mm must be at least 4 largest sphere radii")
            if not 50 <= geometry.estimated_spheres() <= MAX_SPHERES:
                raise ValueError(
                    f"the sample would hold about {geometry.estimated_spheres()} spheres; "
                    f"between 50 and {MAX_SPHERES} are supported"
                )
        return self

    def resolved(self) -> dict:
        """The preset's name (or None), the sizes it stands for and the replicates, as the worker reads them."""
        return {"preset": self.preset, **self.geometry().to_dict(), "replicates": self.replicates}

    @classmethod
    def from_resolved(cls, stored: StoredSample) -> "SampleIn":
        """Back from `resolved()`: the same preset, or the same explicit prism, on as many packings."""
        if stored.preset is not None:
            return cls(preset=stored.preset, packing_seed=stored.packing_seed, replicates=stored.replicates)
        return cls(**stored.model_dump(exclude={"preset"}))

    def geometry(self) -> SampleGeometry:
        if self.preset is not None:
            preset = SAMPLE_PRESETS[self.preset]
            return SampleGeometry(preset.width_mm, preset.height_mm, preset.mean_radius_mm, preset.radius_fuzz,
                                  self.packing_seed)
        if self.width_mm is None or self.height_mm is None or self.mean_radius_mm is None:
            raise ValueError("without a preset, width_mm, height_mm and mean_radius_mm are all required")
        return SampleGeometry(self.width_mm, self.height_mm, self.mean_radius_mm, self.radius_fuzz, self.packing_seed)


def stored_loading(tests: list[LabTestIn]) -> dict:
    """The simulation's loading as the worker reads it: the strain limit follows the lab's longest curve."""
    return {"max_axial_strain": LoadingProtocol.for_lab_strain(max(t.axial_strain[-1] for t in tests))
            .max_axial_strain}


def _check_test_weights(tests: list[LabTestIn], brazilian_tests: list[BrazilianTestIn],
                        objective: ObjectiveIn) -> None:
    weights = objective.test_weights
    present = {"triaxial": any(t.confining_pressure_mpa > 0 for t in tests),
               "ucs": any(t.confining_pressure_mpa == 0 for t in tests), "brazilian": bool(brazilian_tests)}
    if not any(getattr(weights, name) > 0 for name, there in present.items() if there):
        raise ValueError("objective.test_weights: every test present has weight 0; give one of "
                         f"{', '.join(name for name, there in present.items() if there)} a positive weight")


class CalibrationRequest(StrictModel):
    name: str | None = Field(None, max_length=200)
    tests: list[LabTestIn] = Field(min_length=1, max_length=MAX_TESTS,
                                   description="triaxial tests, and unconfined ones at σ3 = 0")
    brazilian_tests: list[BrazilianTestIn] = Field(
        default_factory=list, max_length=MAX_TESTS, description="Brazilian tests of the same rock: each scores the "
        "squared relative error of its tensile strength; they share one simulated disc per replicate")
    parameters: dict[str, ParameterBoundsIn] = Field(
        min_length=1, description=f"the microparameters to calibrate, with bounds in their units. {_PARAMETER_DOC}"
    )
    fixed: dict[str, float] = Field(
        default_factory=dict,
        description="microparameters held at a value other than Table 3.2's (same names and units); "
        "φc follows φb unless given",
    )
    optimizer: AnyOptimizerIn = Field(default_factory=default_optimizer, description="the search method "
                                      "(`method`) and its settings: the common ones and the method's own")
    objective: ObjectiveIn = Field(default_factory=ObjectiveIn)
    uncertainty: UncertaintyIn = Field(default_factory=UncertaintyIn)
    sample: SampleIn = Field(default_factory=lambda: SampleIn(preset="small"))

    @field_validator("parameters", "fixed")
    @classmethod
    def _known_names(cls, values: dict) -> dict:
        for name, value in values.items():
            check_parameter_values(
                name, [value.lower, value.upper] if isinstance(value, ParameterBoundsIn) else [value]
            )
            if isinstance(value, ParameterBoundsIn):
                plausibility.check_bounds_width(name, value.lower, value.upper)
        return values

    @model_validator(mode="after")
    def _consistent(self) -> "CalibrationRequest":
        _check_distinct_specimens(self.tests)
        _check_test_weights(self.tests, self.brazilian_tests, self.objective)
        plausibility.check_tensile_strengths(self.tests, self.brazilian_tests)
        both = sorted(set(self.parameters) & set(self.fixed))
        if both:
            raise ValueError(f"{', '.join(both)} cannot be both calibrated and fixed")
        return self

    def warnings(self) -> list[str]:
        """What is plausible enough to queue but likely a mistake, said with the job."""
        geometry = self.sample.geometry()
        return plausibility.lab_value_warnings(self.tests, self.brazilian_tests) \
            + plausibility.specimen_warnings(geometry.height_mm, geometry.width_mm)

    def simulations_per_evaluation(self) -> int:
        """One per distinct σ3 and replicate, and one disc per replicate with Brazilian tests."""
        return (len({t.confining_pressure_mpa for t in self.tests}) + bool(self.brazilian_tests)) \
            * self.sample.replicates

    def sphere_simulations(self) -> float:
        """What the job costs at most: evaluations × runs × simulations per evaluation × spheres."""
        return float((self.max_evaluations() + self.uncertainty.local_evaluations) * self.optimizer.independent_runs
                     * self.simulations_per_evaluation() * self.sample.geometry().estimated_spheres())

    def max_evaluations(self) -> int:
        """Per run, the local exploration after the search not included."""
        return self.optimizer.max_evaluations_per_run(len(self.parameters))

    def to_stored(self, lab_files: Sequence[dict] = ()) -> dict:
        """The request as it is stored and the worker reads it (storage/stored_requests.py): the sample's sizes,
        the evaluation limit, the method's stored-only settings (GSA's sampler) and the strain limit made explicit."""
        stored = self.model_dump(mode="json")
        stored["sample"] = self.sample.resolved()
        stored["optimizer"] = self.optimizer.to_stored(len(self.parameters))
        stored["loading"] = stored_loading(self.tests)
        stored["lab_files"] = list(lab_files)
        return StoredCalibrationRequest.model_validate(stored).model_dump(mode="json")


MAX_SWEEP_VALUES = 50
MAX_REPEATS = 50
MAX_POINTS = 32
MAX_REPEAT_NUDGE = 1e-2


class NoiseFloorRequest(StrictModel):
    """Nudged repeats of a calibration's best point, on its lab tests and sample."""

    repeats: int = Field(4, ge=1, le=MAX_REPEATS)
    repeat_nudge_relative: float = Field(1e-6, gt=0.0, le=MAX_REPEAT_NUDGE, description="repeat k runs the best "
                                         "point scaled by (1 + k·nudge)")


class PredictionRequest(StrictModel):
    """Lab tests a calibration did not fit, to be simulated at draws of its posterior."""

    tests: list[LabTestIn] = Field(min_length=1, max_length=MAX_TESTS, description="the unseen lab tests: their "
                                   "curves are what the draws' simulations are compared with")
    draws: int = Field(8, ge=2, le=MAX_POINTS, description="posterior draws to simulate, evenly spaced through its "
                       "equally weighted samples")


class SensitivityRequest(StrictModel):
    """One-at-a-time sweeps around a base point (thesis Table 3.5), repeats of the base for determinism, and points
    evaluated as given (a calibration's posterior draws, for a prediction)."""

    name: str | None = Field(None, max_length=200)
    tests: list[LabTestIn] = Field(min_length=1, max_length=MAX_TESTS)
    base: dict[str, float] = Field(
        default_factory=dict, description="microparameters of the base point; Table 3.2 for the others "
        "(φc follows φb unless given)"
    )
    sweeps: dict[str, list[float]] = Field(
        default_factory=dict, description="values to try for each microparameter, one at a time"
    )
    repeats: int = Field(0, ge=0, le=MAX_REPEATS, description="extra runs of the base point: the spread of their "
                         "R2 says whether the simulation is deterministic")
    repeat_nudge_relative: float = Field(
        0.0, ge=0.0, le=MAX_REPEAT_NUDGE, description="0 repeats the base point exactly; a small value such as "
        "1e-6 scales every base microparameter by (1 + k·nudge) on repeat k, as round-off would, and the spread "
        "of R2 is then the objective's noise floor"
    )
    points: list[dict[str, float]] = Field(
        default_factory=list, max_length=MAX_POINTS, description="microparameter points evaluated as given, after "
        "the sweeps and repeats, each completed by `base` and Table 3.2"
    )
    objective: ObjectiveIn = Field(default_factory=ObjectiveIn)
    sample: SampleIn = Field(default_factory=lambda: SampleIn(preset="small"))

    @field_validator("points")
    @classmethod
    def _point_values(cls, points: list[dict[str, float]]) -> list[dict[str, float]]:
        for point in points:
            if not point:
                raise ValueError("a point needs at least one microparameter (the base point is run anyway)")
            for name, value in point.items():
                check_parameter_values(name, [value])
        return points

    @field_validator("base")
    @classmethod
    def _base_names(cls, values: dict[str, float]) -> dict[str, float]:
        for name, value in values.items():
            check_parameter_values(name, [value])
        return values

    @field_validator("sweeps")
    @classmethod
    def _sweep_values(cls, sweeps: dict[str, list[float]]) -> dict[str, list[float]]:
        for name, values in sweeps.items():
            if not 1 <= len(values) <= MAX_SWEEP_VALUES:
                raise ValueError(f"{name}: between 1 and {MAX_SWEEP_VALUES} values, got {len(values)}")
            check_parameter_values(name, values)
        return sweeps

    @model_validator(mode="after")
    def _something_to_do(self) -> "SensitivityRequest":
        _check_distinct_specimens(self.tests)
        if not self.sweeps and not self.repeats and not self.points:
            raise ValueError("give at least one sweep, repeats > 0 or points")
        if self.repeat_nudge_relative and not self.repeats:
            raise ValueError("repeat_nudge_relative needs repeats > 0")
        return self

    def points_count(self) -> int:
        return first_given_point(self.sweeps, self.repeats) + len(self.points)

    def sphere_simulations(self) -> float:
        """What the job costs: points × simulations per point × spheres."""
        return float(self.points_count() * len({t.confining_pressure_mpa for t in self.tests}) * self.sample.replicates
                     * self.sample.geometry().estimated_spheres())

    def to_stored(self, lab_files: Sequence[dict] = ()) -> dict:
        """As a calibration's: with the sample's sizes, the strain limit and what was read from uploaded files."""
        stored = self.model_dump(mode="json")
        stored["sample"] = self.sample.resolved()
        stored["loading"] = stored_loading(self.tests)
        stored["lab_files"] = list(lab_files)
        return StoredSensitivityRequest.model_validate(stored).model_dump(mode="json")


Status = JobStatus


class LabFileReport(BaseModel):
    """What was read from one uploaded lab file, and every conversion made on the way."""

    file: str
    conversions: list[str]
    metadata: dict[str, str | float]
    warnings: list[str] = []
    """What was dropped from the data (the points of a post-peak snap-back, an artefact at the curve's start), or
    looks garbled, with its data rows."""


class LabFilePreview(LabFileReport):
    tests: list[dict]
    """The curves read, per test; confining_pressure_mpa is null when neither the file nor its metadata gives it."""


class JobCreated(BaseModel):
    id: int
    status: Status
    url: str
    lab_files: list[LabFileReport] = []
    """For a multipart submission: per file, what was read and converted."""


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


class ParameterIntervalOut(BaseModel):
    best: float
    lower: float
    upper: float
    share_of_bounds: float
    """(upper − lower) / the width of the parameter's search bounds."""


class UncertaintyOut(BaseModel):
    """How far a finished calibration can be trusted (demcal.uncertainty; docs/benchmarks.md for its coverage)."""

    method: str
    floor_multiple: float
    """z: points with R2 ≤ best + z × expected_floor cannot be told from the best."""
    replicates: int
    model_noise: float | None
    """R2 of one replicate packing against another, median over the best evaluations."""
    lab_noise: float | None
    """R2 of one lab specimen against another at the same σ3; null without two specimens at one σ3."""
    expected_floor: float | None
    """R2 the truth itself is expected to score against these lab curves: the largest of the two noises and the
    best fit's own R2."""
    best_r2: float | None
    threshold: float | None
    indistinguishable: list[int]
    """Evaluation indices within the threshold."""
    effective_points: float | None = None
    """How many evaluated points the likelihood weights exp(−ΔR2 / (z × floor)) amount to."""
    intervals: dict[str, ParameterIntervalOut]
    warnings: list[str]
    reason: str | None
    """Why there is no interval, when there is none."""
    posterior: dict | None = None
    """With the surrogate posterior: its credible intervals per level ("50", "90", "95"), mean, median, std,
    correlation matrix (in `parameters` order), up to 400 equally weighted samples, the 95 % predictive band of
    every lab value (`covers_lab`), the trade-offs between parameters and the noise's scale factor (birge_ratio)."""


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


class JobPage(BaseModel):
    items: list[JobSummary]
    total: int
    page: int
    page_size: int


class ReplicateResultOut(BaseModel):
    """One of the model's packings for this test's σ3."""

    replicate: int
    r2: float | None
    """This test against this replicate alone."""
    failure_reason: str | None
    duration_s: float
    diagnostics: dict


class TestResultOut(BaseModel):
    test_type: Literal["triaxial", "ucs"]
    """ucs at σ3 = 0."""
    confining_pressure_mpa: float
    r2: float | None
    r2_deviatoric_stress: float | None
    r2_volumetric_strain: float | None
    peak_stress_term: float | None = None
    """((peak σd simulated − lab) / lab)², when the objective has a pre_peak_fraction."""
    status: EvaluationStatus
    failure_reason: str | None
    duration_s: float
    diagnostics: dict
    """Of replicate 0; every replicate's are in `replicates`."""
    log_tail: str | None
    replicates: list[ReplicateResultOut] = []
    """With sample.replicates ≥ 2; the test's r2 is against the replicates' mean curve."""


class BrazilianReplicateOut(BaseModel):
    replicate: int
    tensile_strength_mpa: float | None
    failure_reason: str | None
    duration_s: float
    diagnostics: dict


class BrazilianResultOut(BaseModel):
    """One Brazilian lab test against the simulated discs (one per replicate packing)."""

    test_type: Literal["brazilian"] = "brazilian"
    lab_tensile_strength_mpa: float | None
    simulated_tensile_strength_mpa: float | None
    """With replicates: their mean."""
    r2: float | None
    """((simulated − lab) / lab)², this test's term in the objective."""
    status: EvaluationStatus
    failure_reason: str | None
    duration_s: float
    diagnostics: dict
    """Of replicate 0 (bonds, time step, iterations, the splitting measure); every replicate's are in
    `replicates`."""
    log_tail: str | None
    replicates: list[BrazilianReplicateOut] = []


class EvaluationOut(BaseModel):
    index: int
    """Order of completion in the calibration."""
    run: int
    run_index: int
    """Order within its run."""
    optimizer_fields: dict[str, float]
    """The optimizer's own bookkeeping: GSA's Markov chain (0 is the start point) and visiting temperature;
    TPE's trial number."""
    parameters: dict[str, float]
    microparameters: dict[str, float]
    r2: float | None
    r2_lower_bound: float | None = None
    """For an evaluation stopped early (status stopped_early, r2 null): what its R2 certainly is at least, from its
    curves so far; the value its optimizer was told."""
    replicate_noise: float | None = None
    """With replicates: the R2 one replicate scores against another (mean over pairs), this evaluation's noise:
    what the truth itself would score against a specimen made on another packing."""
    status: EvaluationStatus
    failure_reason: str | None
    duration_s: float
    cpu_seconds: float | None = None
    """CPU time of its simulations, all tests together (null for evaluations stored before revision 0007)."""
    created_at: datetime
    tests: list[TestResultOut]
    brazilian_tests: list[BrazilianResultOut] = []


class EvaluationPage(BaseModel):
    items: list[EvaluationOut]
    next_after: int | None
    """Pass as `after` to get the following page; null when this page was the last one stored."""


class AcceptedPointOut(BaseModel):
    index: int
    run: int
    evaluation_index: int
    optimizer_fields: dict[str, float]
    r2: float
    parameters: dict[str, float]


class CurvesOut(BaseModel):
    axial_strain: list[float]
    deviatoric_stress_mpa: list[float]
    volumetric_strain: list[float] | None
    """Null for a lab test of σd–εa alone."""


class BrazilianCurveOut(BaseModel):
    platen_displacement_mm: list[float]
    force_kn: list[float]


class BestBrazilianOut(BaseModel):
    lab_tensile_strength_mpa: float
    simulated_tensile_strength_mpa: float
    r2: float
    experimental: BrazilianCurveOut | None
    """The lab's load curve, when it was given."""
    replicates: list[BrazilianCurveOut]
    """Each simulated disc's load curve."""
    diagnostics: dict


class BestTestOut(BaseModel):
    test_type: Literal["triaxial", "ucs"]
    confining_pressure_mpa: float
    r2: float | None
    experimental: CurvesOut
    simulated: CurvesOut
    """What the test was scored against: with replicates, their mean."""
    replicates: list[CurvesOut] = []
    """With replicates: each packing's curves, for the spread around the mean."""
    diagnostics: dict


class MacroComparisonOut(BaseModel):
    """The thesis's Tables 4.2/4.5: what the lab measured against what the best fit gives."""

    experimental: dict
    simulated: dict
    relative_difference: dict[str, float | None]
    """(simulated − experimental)/|experimental| for E, ν, φ, C0, each test's peak σd and, with the tests that give
    them, the UCS, the tensile strength and their ratio."""


class BestOut(BaseModel):
    calibration_id: int
    evaluation_index: int
    r2: float
    parameters: dict[str, float]
    microparameters: dict[str, float]
    tests: list[BestTestOut]
    brazilian_tests: list[BestBrazilianOut] = []
    macro_properties: MacroComparisonOut
    uncertainty: UncertaintyOut | None = None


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
