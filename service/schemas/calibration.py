"""The body of a calibration submission (CalibrationRequest): its parts checked together (no parameter both free and
fixed, a positive weight for a test present, distinct specimens, consistent tensile strengths); the warnings said
with the job; what the job costs in sphere-simulations; and the request as stored for the worker (`to_stored`,
valid as storage's StoredCalibrationRequest)."""

from __future__ import annotations

from typing import Sequence

from pydantic import Field, field_validator, model_validator

from demcal.cost import CostEstimate, calibration_cost
from demcal.parameters import MICROPARAMETERS
from demcal.service import plausibility
from demcal.service.optimizer_schemas import AnyOptimizerIn, default_optimizer
from demcal.service.schemas.base import StrictModel
from demcal.service.schemas.lab_tests import (
    MAX_TESTS,
    BrazilianTestIn,
    LabTestIn,
    check_distinct_specimens,
    stored_loading,
)
from demcal.service.schemas.objective import ObjectiveIn
from demcal.service.schemas.parameters import ParameterBoundsIn, check_parameter_values
from demcal.service.schemas.sample import MIN_SPHERES, SampleIn, too_narrow
from demcal.service.schemas.uncertainty import UncertaintyIn
from demcal.service.schemas.value_tests import MAX_VALUE_TESTS, ModulusTestIn, StrengthTestIn
from demcal.storage.stored_requests import StoredCalibrationRequest

_PARAMETER_DOC = "; ".join(
    f"`{p.name}`: {p.symbol}, {p.description} [{p.unit}] (Table 3.2: {p.default:g})" for p in MICROPARAMETERS.values()
)


def _check_test_weights(request: "CalibrationRequest") -> None:
    weights, tests = request.objective.test_weights, request.tests
    present = {"triaxial": any(t.confining_pressure_mpa > 0 for t in tests),
               "ucs": any(t.confining_pressure_mpa == 0 for t in tests), "brazilian": bool(request.brazilian_tests),
               "strength": bool(request.strength_tests), "moduli": bool(request.modulus_tests)}
    if not any(getattr(weights, name) > 0 for name, there in present.items() if there):
        raise ValueError("objective.test_weights: every test present has weight 0; give one of "
                         f"{', '.join(name for name, there in present.items() if there)} a positive weight")


class CalibrationRequest(StrictModel):
    name: str | None = Field(None, max_length=200)
    tests: list[LabTestIn] = Field(default_factory=list, max_length=MAX_TESTS,
                                   description="triaxial tests, and unconfined ones at σ3 = 0: their curves")
    brazilian_tests: list[BrazilianTestIn] = Field(
        default_factory=list, max_length=MAX_TESTS, description="Brazilian tests of the same rock: each scores the "
        "squared relative error of its tensile strength; they share one simulated disc per replicate")
    strength_tests: list[StrengthTestIn] = Field(
        default_factory=list, max_length=MAX_VALUE_TESTS, description="peak strengths (σ3, peak σ1), the points of "
        "a strength envelope: each scores the squared relative error of the peak σd of the compression test at its "
        "σ3, simulated once for every test at that σ3")
    modulus_tests: list[ModulusTestIn] = Field(
        default_factory=list, max_length=MAX_VALUE_TESTS, description="elastic moduli (E, and ν where measured) at "
        "σ3 over a stated σd range: each value scores its squared relative error")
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
        if not (self.tests or self.strength_tests or self.modulus_tests):
            raise ValueError("nothing to calibrate against: give tests (curves), strength_tests or modulus_tests "
                             "(a Brazilian strength alone does not constrain a compression model)")
        check_distinct_specimens(self.tests)
        _check_test_weights(self)
        plausibility.check_tensile_strengths(self.tests, self.brazilian_tests)
        both = sorted(set(self.parameters) & set(self.fixed))
        if both:
            raise ValueError(f"{', '.join(both)} cannot be both calibrated and fixed")
        cheap_sample = self.optimizer.method_settings().cheap_sample()
        if cheap_sample is not None:
            scale = cheap_sample[0]
            cheap = self.sample.geometry().scaled(scale)
            if too_narrow(cheap) or cheap.estimated_spheres() < MIN_SPHERES:
                raise ValueError(f"optimizer.low_fidelity_scale {scale:g} makes a cheap sample of "
                                 f"{cheap.width_mm:.3g} × {cheap.height_mm:.3g} mm (about {cheap.estimated_spheres()} "
                                 f"spheres): it must be at least 4 largest sphere radii wide and hold {MIN_SPHERES} "
                                 "spheres")
        return self

    def warnings(self) -> list[str]:
        """What is plausible enough to queue but likely a mistake, said with the job."""
        geometry = self.sample.geometry()
        return plausibility.lab_value_warnings(self.tests, self.brazilian_tests) \
            + plausibility.value_test_warnings(self.strength_tests, self.modulus_tests) \
            + plausibility.specimen_warnings(geometry.height_mm, geometry.width_mm)

    def confining_pressures_mpa(self) -> list[float]:
        """The distinct σ3 an evaluation simulates: of the curves, then of the value tests."""
        return list(dict.fromkeys([t.confining_pressure_mpa for t in self.tests]
                                  + [t.confining_pressure_mpa for t in self.strength_tests]
                                  + [t.confining_pressure_mpa for t in self.modulus_tests]))

    def simulations_per_evaluation(self) -> int:
        """One per distinct σ3 and replicate, and one disc per replicate with Brazilian tests."""
        return (len(self.confining_pressures_mpa()) + bool(self.brazilian_tests)) * self.sample.replicates

    def sphere_simulations(self) -> float:
        """What the job costs at most: evaluations × runs × simulations per evaluation × spheres."""
        return float((self.max_evaluations() + self.uncertainty.local_evaluations) * self.optimizer.independent_runs
                     * self.simulations_per_evaluation() * self.sample.geometry().estimated_spheres())

    def cost_estimate(self, parallel_simulations: int) -> CostEstimate:
        """The job's core-hours and wall time from the measured cost law (demcal.cost), with
        `parallel_simulations` at once (the worker's budget): every evaluation of every run, the local exploration
        and the bayesian scatter points included."""
        runs = self.optimizer.independent_runs
        own = self.optimizer.method_settings().sized_for(parallel_simulations, self.simulations_per_evaluation())
        scale, cheap_points = own.cheap_sample() or (1.0, 0)
        cheap_points = min(cheap_points, self.max_evaluations())
        tests = (self.confining_pressures_mpa(), bool(self.brazilian_tests), self.sample.replicates)
        estimate = calibration_cost(
            self.sample.geometry(), *tests,
            (self.max_evaluations() - cheap_points + self.uncertainty.local_evaluations) * runs,
            own.points_per_round() * runs, parallel_simulations,
            own.extra_point_packings(self.sample.replicates) * runs)
        if not cheap_points:
            return estimate
        return estimate.plus(calibration_cost(self.sample.geometry().scaled(scale), *tests, cheap_points * runs,
                                              own.points_per_round() * runs, parallel_simulations))

    def max_evaluations(self) -> int:
        """Per run, the local exploration after the search not included."""
        return self.optimizer.max_evaluations_per_run(len(self.parameters))

    def to_stored(self, lab_files: Sequence[dict] = ()) -> dict:
        """The request as it is stored and the worker reads it (storage/stored_requests.py): the sample's sizes,
        the evaluation limit, the method's stored-only settings (GSA's sampler) and the strain limit made explicit."""
        stored = self.model_dump(mode="json", exclude={"strength_tests", "modulus_tests"})
        stored["value_tests"] = [t.to_stored() for t in self.strength_tests] + \
            [t.to_stored() for t in self.modulus_tests]
        stored["sample"] = self.sample.resolved()
        stored["optimizer"] = self.optimizer.to_stored(len(self.parameters))
        stored["loading"] = stored_loading(self.tests)
        stored["lab_files"] = list(lab_files)
        return StoredCalibrationRequest.model_validate(stored).model_dump(mode="json")
