"""The requests that make a sensitivity job: one given in full (SensitivityRequest: sweeps, repeats and points around
a base point, what it costs, and its stored form, valid as storage's StoredSensitivityRequest), and the two a finished
calibration's follow-ups turn into one (NoiseFloorRequest, PredictionRequest)."""

from __future__ import annotations

from typing import Sequence

from pydantic import Field, field_validator, model_validator

from demcal.sensitivity import first_given_point
from demcal.service.schemas.base import StrictModel
from demcal.service.schemas.lab_tests import MAX_TESTS, LabTestIn, check_distinct_specimens, stored_loading
from demcal.service.schemas.objective import ObjectiveIn
from demcal.service.schemas.parameters import check_parameter_values
from demcal.service.schemas.sample import SampleIn
from demcal.storage.stored_requests import StoredSensitivityRequest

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
    peak_noise_share: float | None = Field(
        None, ge=0.0, le=1.0, description="for a prediction: a lab specimen's noise about the model's peak σd, as a "
        "share of it (the calibration's measured packing scatter); the prediction's 95 % band adds it to the "
        "spread of the draws' peaks")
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
        check_distinct_specimens(self.tests)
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
