"""The thesis's R2 reliability factor (section 2.4, appendix C).

For a curve pair (experimental Ie, calculated Ic) over axial strain x:
common range, resampled on 2·max(len) evenly spaced points by linear
interpolation, R = ∫(Ie − Ic)² dx / ∫Ie² dx by the trapezoid rule. A test
scores 0.5·R(σd–εa) + 0.5·R(εv–εa); the objective is the mean over tests.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from demcal.curves import LabTest, TriaxialCurves


class CurvesDoNotOverlap(ValueError):
    """The simulated and experimental strain ranges share no interval."""


def r2_curve(
    experimental_x: np.ndarray,
    experimental_y: np.ndarray,
    calculated_x: np.ndarray,
    calculated_y: np.ndarray,
) -> float:
    start = max(experimental_x[0], calculated_x[0])
    end = min(experimental_x[-1], calculated_x[-1])
    if not end > start:
        raise CurvesDoNotOverlap(
            f"strain ranges [{experimental_x[0]:.3g}, {experimental_x[-1]:.3g}] and "
            f"[{calculated_x[0]:.3g}, {calculated_x[-1]:.3g}] do not overlap"
        )
    x = np.linspace(start, end, 2 * max(len(experimental_x), len(calculated_x)))
    experimental = np.interp(x, experimental_x, experimental_y)
    calculated = np.interp(x, calculated_x, calculated_y)
    experimental_area = np.trapezoid(experimental**2, x)
    if experimental_area == 0.0:
        raise ValueError("the experimental curve is zero over the common strain range")
    return float(np.trapezoid((experimental - calculated) ** 2, x) / experimental_area)


@dataclass(frozen=True)
class TestScore:
    confining_pressure_mpa: float
    r2: float
    r2_deviatoric_stress: float
    r2_volumetric_strain: float


def score_test(experimental: TriaxialCurves, simulated: TriaxialCurves, confining_pressure_mpa: float) -> TestScore:
    r_stress = r2_curve(
        experimental.axial_strain, experimental.deviatoric_stress_mpa,
        simulated.axial_strain, simulated.deviatoric_stress_mpa,
    )
    r_volume = r2_curve(
        experimental.axial_strain, experimental.volumetric_strain,
        simulated.axial_strain, simulated.volumetric_strain,
    )
    return TestScore(confining_pressure_mpa, 0.5 * r_stress + 0.5 * r_volume, r_stress, r_volume)


def objective_value(scores: Sequence[TestScore]) -> float:
    return float(np.mean([score.r2 for score in scores]))


def score_tests(lab_tests: Sequence[LabTest], simulated: Sequence[TriaxialCurves]) -> list[TestScore]:
    return [
        score_test(test.curves, curves, test.confining_pressure_mpa)
        for test, curves in zip(lab_tests, simulated, strict=True)
    ]
