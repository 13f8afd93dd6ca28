"""Macro properties a rock mechanic reads off a triaxial series.

- E: slope of σd–εa between 40 % and 60 % of the peak, before it (tangent
  modulus at 50 % of the peak, by least squares over that window);
- ν: −Δε_lateral/Δε_axial in the same window, with ε_lateral = (εv − εa)/2
  (εv = εa + 2·ε_lateral for a cylinder or a square prism, compression positive);
- the peak σd of each test;
- the Mohr–Coulomb envelope through the peaks, σ1 = C0 + k·σ3 by least
  squares: φ = asin((k − 1)/(k + 1)), cohesion c = C0·(1 − sin φ)/(2 cos φ),
  with R² of the fit (three tests or more);
- from an unconfined (σ3 = 0) test, the UCS (its peak σ1); from Brazilian
  tests, the tensile strength σt; and UCS/σt, which rocks have at about
  10–20 and bonded-particle models with contact-range bonds at about 3–5
  (Potyondy & Cundall 2004); JCFpm's interaction range γint > 1 is meant to
  raise it (Scholtès & Donzé 2013), so its users watch it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Sequence

import numpy as np

from demcal.curves import LabTest, TriaxialCurves

WINDOW = (0.4, 0.6)
"""Fractions of the peak σd delimiting the elastic window."""


@dataclass(frozen=True)
class TestProperties:
    confining_pressure_mpa: float
    peak_deviatoric_stress_mpa: float
    axial_strain_at_peak: float
    youngs_modulus_gpa: float | None
    poissons_ratio: float | None


@dataclass(frozen=True)
class MohrCoulomb:
    friction_angle_deg: float
    ucs_mpa: float
    """C0, the σ1 intercept at σ3 = 0."""
    cohesion_mpa: float
    r_squared: float | None
    """None for two tests: the line passes through both."""


@dataclass(frozen=True)
class MacroProperties:
    tests: list[TestProperties]
    youngs_modulus_gpa: float | None
    """Mean over tests."""
    poissons_ratio: float | None
    mohr_coulomb: MohrCoulomb | None
    ucs_mpa: float | None = None
    """Mean peak σ1 of the unconfined tests (the envelope's C0 is `mohr_coulomb.ucs_mpa`)."""
    tensile_strength_mpa: float | None = None
    """Mean of the Brazilian tests."""
    ucs_to_tensile_ratio: float | None = None

    def to_dict(self) -> dict:
        return asdict(self)


def properties_of_test(confining_pressure_mpa: float, curves: TriaxialCurves) -> TestProperties:
    stress, axial = curves.deviatoric_stress_mpa, curves.axial_strain
    peak_index = int(np.argmax(stress))
    peak = float(stress[peak_index])
    before_peak = np.arange(len(stress)) <= peak_index
    window = before_peak & (stress >= WINDOW[0] * peak) & (stress <= WINDOW[1] * peak)
    modulus = poisson = None
    if np.count_nonzero(window) >= 2 and np.ptp(axial[window]) > 0:
        modulus = float(np.polyfit(axial[window], stress[window], 1)[0]) / 1000.0
        lateral = 0.5 * (curves.volumetric_strain[window] - axial[window])
        poisson = -float(np.polyfit(axial[window], lateral, 1)[0])
    return TestProperties(confining_pressure_mpa, peak, float(axial[peak_index]), modulus, poisson)


def mohr_coulomb(confining_pressures_mpa: Sequence[float], peaks_mpa: Sequence[float]) -> MohrCoulomb | None:
    sigma3 = np.asarray(confining_pressures_mpa, dtype=float)
    if len(np.unique(sigma3)) < 2:
        return None
    sigma1 = sigma3 + np.asarray(peaks_mpa, dtype=float)
    slope, intercept = np.polyfit(sigma3, sigma1, 1)
    if slope <= 1.0:
        return None  # strength not rising with confinement: no friction angle
    sin_phi = (slope - 1.0) / (slope + 1.0)
    phi = math.asin(sin_phi)
    r_squared = None
    if len(sigma3) > 2:
        residual = sigma1 - (slope * sigma3 + intercept)
        r_squared = float(1.0 - np.sum(residual**2) / np.sum((sigma1 - sigma1.mean()) ** 2))
    return MohrCoulomb(math.degrees(phi), float(intercept), float(intercept * (1 - sin_phi) / (2 * math.cos(phi))),
                       r_squared)


def _mean(values: list[float | None]) -> float | None:
    known = [v for v in values if v is not None]
    return float(np.mean(known)) if known else None


def macro_properties(tests: Sequence[LabTest], tensile_strengths_mpa: Sequence[float] = ()) -> MacroProperties:
    per_test = [properties_of_test(t.confining_pressure_mpa, t.curves) for t in tests]
    ucs = _mean([t.peak_deviatoric_stress_mpa for t in per_test if t.confining_pressure_mpa == 0])
    tensile = _mean(list(tensile_strengths_mpa))
    return MacroProperties(
        tests=per_test,
        youngs_modulus_gpa=_mean([t.youngs_modulus_gpa for t in per_test]),
        poissons_ratio=_mean([t.poissons_ratio for t in per_test]),
        mohr_coulomb=mohr_coulomb([t.confining_pressure_mpa for t in per_test],
                                  [t.peak_deviatoric_stress_mpa for t in per_test]),
        ucs_mpa=ucs,
        tensile_strength_mpa=tensile,
        ucs_to_tensile_ratio=ucs / tensile if ucs is not None and tensile else None,
    )


def relative_difference(simulated: float | None, experimental: float | None) -> float | None:
    if simulated is None or experimental is None or experimental == 0:
        return None
    return (simulated - experimental) / abs(experimental)
