"""A peak strength: one specimen's (σ3, peak σ1), a point of the rock's strength envelope.

It is scored on the peak deviatoric stress, σ1 − σ3, which the model's compression test at σ3 gives: the same
quantity the curve tests' σd–εa pair and the surrogate's peak feature use, so that a strength and a curve at one
σ3 say the same thing about the peak.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from demcal.curves import LabTestType, TriaxialCurves
from demcal.labtests.base import ValueTest, relative_squared_error

PEAK = "peak_deviatoric_stress_mpa"


def peak_deviatoric_stress(curves: TriaxialCurves) -> float:
    stress = curves.deviatoric_stress_mpa
    return float(np.max(stress)) if len(stress) and np.all(np.isfinite(stress)) else math.nan


@dataclass(frozen=True)
class StrengthTest(ValueTest):
    confining_pressure_mpa: float
    peak_axial_stress_mpa: float
    """σ1 at the peak, MPa (compression positive)."""
    test_type = LabTestType.STRENGTH

    def lab_values(self) -> dict[str, float]:
        return {PEAK: self.peak_axial_stress_mpa - self.confining_pressure_mpa}

    def read(self, curves: TriaxialCurves) -> dict[str, float] | str:
        peak = peak_deviatoric_stress(curves)
        return {PEAK: peak} if math.isfinite(peak) else "the simulated curve has no finite peak"

    def features(self) -> dict[str, tuple[str, Callable[[TriaxialCurves], float]]]:
        return {PEAK: (f"σ3 = {self.confining_pressure_mpa:g} MPa: {PEAK}", peak_deviatoric_stress)}

    def lower_bound(self, partial: TriaxialCurves) -> float:
        # The peak only grows while the run goes on: a peak so far above the lab's is a floor of the error.
        lab = self.lab_values()[PEAK]
        so_far = peak_deviatoric_stress(partial)
        return relative_squared_error(lab, so_far) if math.isfinite(so_far) and so_far > lab else 0.0

    def to_dict(self) -> dict:
        return {"test_type": self.test_type.value, "confining_pressure_mpa": self.confining_pressure_mpa,
                "peak_axial_stress_mpa": self.peak_axial_stress_mpa}

    @classmethod
    def from_dict(cls, document: dict) -> "StrengthTest":
        return cls(float(document["confining_pressure_mpa"]), float(document["peak_axial_stress_mpa"]))
