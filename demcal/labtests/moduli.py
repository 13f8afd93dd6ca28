"""Elastic moduli: one specimen's Young's modulus E and, optionally, Poisson's ratio ν at σ3, with the stress range
they were read over.

The model's values are read over the same range of its own curve at σ3, before its peak: the range in MPa of σd
where the lab gives one (a lab's "E between 50 and 150 MPa"), else 40–60 % of the peak, the tangent modulus at
50 % of the strength that demcal's macro properties and the ISRM suggested method use. E is the least-squares
slope of σd against εa over the range; ν = −Δε_lateral/Δε_axial with ε_lateral = (εv − εa)/2, as
`demcal.macro` reads them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from demcal.curves import LabTestType, TriaxialCurves
from demcal.labtests.base import ValueTest
from demcal.macro import WINDOW, line_fit

YOUNGS_MODULUS = "youngs_modulus_gpa"
POISSONS_RATIO = "poissons_ratio"


def window_of(curves: TriaxialCurves, stress_range_mpa: tuple[float, float] | None) -> np.ndarray | str:
    """Which points before the peak lie within the range (σd in MPa, or WINDOW's fractions of the peak)."""
    stress = curves.deviatoric_stress_mpa
    if len(stress) < 2 or not (np.all(np.isfinite(stress)) and np.all(np.isfinite(curves.axial_strain))):
        return "the simulated curve is too short or not finite"
    peak_index = int(np.argmax(stress))
    peak = float(stress[peak_index])
    low, high = stress_range_mpa if stress_range_mpa is not None else (WINDOW[0] * peak, WINDOW[1] * peak)
    window = (np.arange(len(stress)) <= peak_index) & (stress >= low) & (stress <= high)
    if np.count_nonzero(window) < 2:
        return (f"fewer than two points of the simulated curve before its peak ({peak:.4g} MPa) between σd = "
                f"{low:.4g} and {high:.4g} MPa")
    return window


def modulus_over(curves: TriaxialCurves, stress_range_mpa: tuple[float, float] | None) -> float:
    """E in GPa over the range, NaN where it cannot be read."""
    window = window_of(curves, stress_range_mpa)
    if isinstance(window, str):
        return math.nan
    fit = line_fit(curves.axial_strain[window], curves.deviatoric_stress_mpa[window])
    return math.nan if isinstance(fit, str) else fit[0] / 1000.0


def poisson_over(curves: TriaxialCurves, stress_range_mpa: tuple[float, float] | None) -> float:
    """ν over the range, NaN where it cannot be read (no εv, no window)."""
    window = window_of(curves, stress_range_mpa)
    if isinstance(window, str) or curves.volumetric_strain is None:
        return math.nan
    axial = curves.axial_strain[window]
    fit = line_fit(axial, 0.5 * (curves.volumetric_strain[window] - axial))
    return math.nan if isinstance(fit, str) else -fit[0]


@dataclass(frozen=True)
class ModulusTest(ValueTest):
    confining_pressure_mpa: float
    youngs_modulus_gpa: float
    poissons_ratio: float | None = None
    stress_range_mpa: tuple[float, float] | None = None
    """The σd range (MPa) the lab read the moduli over; None: 40–60 % of the peak."""
    test_type = LabTestType.MODULI

    def lab_values(self) -> dict[str, float]:
        values = {YOUNGS_MODULUS: self.youngs_modulus_gpa}
        if self.poissons_ratio is not None:
            values[POISSONS_RATIO] = self.poissons_ratio
        return values

    def _range_name(self) -> str:
        if self.stress_range_mpa is None:
            return ""
        return f" over σd {self.stress_range_mpa[0]:g}–{self.stress_range_mpa[1]:g} MPa"

    def read(self, curves: TriaxialCurves) -> dict[str, float] | str:
        window = window_of(curves, self.stress_range_mpa)
        if isinstance(window, str):
            return window
        values = {YOUNGS_MODULUS: modulus_over(curves, self.stress_range_mpa)}
        if self.poissons_ratio is not None:
            values[POISSONS_RATIO] = poisson_over(curves, self.stress_range_mpa)
        missing = [name for name, value in values.items() if not math.isfinite(value)]
        return f"the simulated curve gives no {', '.join(missing)}{self._range_name()}" if missing else values

    def features(self) -> dict[str, tuple[str, Callable[[TriaxialCurves], float]]]:
        prefix = f"σ3 = {self.confining_pressure_mpa:g} MPa: "
        stress_range = self.stress_range_mpa
        # Over 40–60 % of the peak, E is the compression tests' own tangent-modulus feature.
        modulus_name = "tangent_modulus_gpa" if stress_range is None else f"{YOUNGS_MODULUS}{self._range_name()}"
        features = {YOUNGS_MODULUS: (prefix + modulus_name, lambda c: modulus_over(c, stress_range))}
        if self.poissons_ratio is not None:
            features[POISSONS_RATIO] = (prefix + POISSONS_RATIO + (self._range_name() or " at 40–60 % of the peak"),
                                        lambda c: poisson_over(c, stress_range))
        return features

    def to_dict(self) -> dict:
        return {"test_type": self.test_type.value, "confining_pressure_mpa": self.confining_pressure_mpa,
                "youngs_modulus_gpa": self.youngs_modulus_gpa, "poissons_ratio": self.poissons_ratio,
                "stress_range_mpa": None if self.stress_range_mpa is None else list(self.stress_range_mpa)}

    @classmethod
    def from_dict(cls, document: dict) -> "ModulusTest":
        stress_range = document.get("stress_range_mpa")
        ratio = document.get("poissons_ratio")
        return cls(float(document["confining_pressure_mpa"]), float(document["youngs_modulus_gpa"]),
                   None if ratio is None else float(ratio),
                   None if stress_range is None else (float(stress_range[0]), float(stress_range[1])))
