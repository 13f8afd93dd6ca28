"""The value tests a request may carry (demcal.labtests): peak strengths (σ3, peak σ1), the points of a strength
envelope, and elastic moduli (E, and ν where measured, with the stress range they were read over), each refused
with the likely mistake where its numbers cannot be a rock's; and their stored form."""

from __future__ import annotations

from pydantic import Field, model_validator

from demcal.service.schemas.base import StrictModel
from demcal.service.schemas.lab_tests import MAX_DEVIATORIC_STRESS_MPA

MAX_YOUNGS_MODULUS_GPA = 1200.0
"""Diamond's: a larger number is in other units (MPa?)."""
MIN_YOUNGS_MODULUS_GPA = 0.01
MAX_VALUE_TESTS = 50


class StrengthTestIn(StrictModel):
    """One specimen's peak strength: σ1 at failure under σ3 (a point of the strength envelope). It is scored on
    the peak deviatoric stress σ1 − σ3 of the model's compression test at σ3: the squared relative error, at the
    weight of one curve pair (objective.test_weights.strength)."""

    confining_pressure_mpa: float = Field(ge=0, le=1000, description="σ3, MPa; 0 for the UCS")
    peak_axial_stress_mpa: float = Field(gt=0, le=MAX_DEVIATORIC_STRESS_MPA, description="σ1 at the peak, MPa")

    @model_validator(mode="after")
    def _above_confinement(self) -> "StrengthTestIn":
        if self.peak_axial_stress_mpa <= self.confining_pressure_mpa:
            raise ValueError(
                f"peak_axial_stress_mpa {self.peak_axial_stress_mpa:g} is not above confining_pressure_mpa "
                f"{self.confining_pressure_mpa:g}: σ1 at the peak exceeds σ3 (a deviatoric stress σ1 − σ3? add σ3)")
        return self

    def to_stored(self) -> dict:
        return {"test_type": "strength", **self.model_dump()}


class ModulusTestIn(StrictModel):
    """One specimen's elastic moduli at σ3: E, and ν where measured, with the range of σd (MPa) they were read
    over. The model's are read over the same range of its own curve before the peak (40–60 % of its peak without
    a range); each value is scored by its squared relative error, at the weight of one curve pair
    (objective.test_weights.moduli)."""

    confining_pressure_mpa: float = Field(ge=0, le=1000, description="σ3, MPa; 0 for a UCS test")
    youngs_modulus_gpa: float = Field(ge=MIN_YOUNGS_MODULUS_GPA, le=MAX_YOUNGS_MODULUS_GPA,
                                      description="E, GPa (a number above diamond's 1,200 is likely in MPa)")
    poissons_ratio: float | None = Field(None, gt=0, lt=0.5, description="ν; null where not measured")
    stress_range_mpa: tuple[float, float] | None = Field(
        None, description="[lower, upper] σd, MPa, that E and ν were read over; null: 40–60 % of the peak")

    @model_validator(mode="after")
    def _range_is_a_range(self) -> "ModulusTestIn":
        if self.stress_range_mpa is not None:
            low, high = self.stress_range_mpa
            if not 0 <= low < high <= MAX_DEVIATORIC_STRESS_MPA:
                raise ValueError(f"stress_range_mpa [{low:g}, {high:g}] must be a σd range in MPa with "
                                 f"0 ≤ lower < upper ≤ {MAX_DEVIATORIC_STRESS_MPA:g}")
        return self

    def to_stored(self) -> dict:
        return {"test_type": "moduli", **self.model_dump(mode="json")}
