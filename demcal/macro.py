"""Macro properties a rock mechanic reads off a triaxial series.

- E: slope of σd–εa between 40 % and 60 % of the peak, before it (tangent
  modulus at 50 % of the peak, by least squares over that window);
- ν: −Δε_lateral/Δε_axial in the same window, with ε_lateral = (εv − εa)/2
  (εv = εa + 2·ε_lateral for a cylinder or a square prism, compression positive);
- the peak σd of each test;
- the Mohr–Coulomb envelope through the peaks (the curves' and the peak
  strengths given without curves), σ1 = C0 + k·σ3 by least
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
from dataclasses import asdict, dataclass, field
from typing import Sequence

import numpy as np

from demcal.curves import LabTest, TriaxialCurves

WINDOW = (0.4, 0.6)
"""Fractions of the peak σd delimiting the elastic window."""


NOT_COMPUTABLE = "not computable"
"""How a reason in `not_computable` begins: the value is null because the curves cannot give it, not because it
was not asked for."""
NO_VOLUMETRIC_STRAIN = "the test has no volumetric strain (σd–εa alone)"


@dataclass(frozen=True)
class TestProperties:
    confining_pressure_mpa: float
    peak_deviatoric_stress_mpa: float | None
    axial_strain_at_peak: float | None
    youngs_modulus_gpa: float | None
    poissons_ratio: float | None
    not_computable: dict[str, str] = field(default_factory=dict)
    """Why a property is null, by its name: the curve is empty, constant, vertical or too flat to fit a line to."""


@dataclass(frozen=True)
class MohrCoulomb:
    friction_angle_deg: float
    ucs_mpa: float
    """C0, the σ1 intercept at σ3 = 0."""
    cohesion_mpa: float
    r_squared: float | None
    """None for two tests: the line passes through both; and for peaks that all lie on one σ1."""


@dataclass(frozen=True)
class MacroProperties:
    tests: list[TestProperties]
    youngs_modulus_gpa: float | None
    """Mean over tests."""
    poissons_ratio: float | None
    mohr_coulomb: MohrCoulomb | None
    ucs_mpa: float | None = None
    """Mean peak σ1 of the unconfined tests and strengths (the envelope's C0 is `mohr_coulomb.ucs_mpa`)."""
    tensile_strength_mpa: float | None = None
    """Mean of the Brazilian tests."""
    ucs_to_tensile_ratio: float | None = None
    not_computable: dict[str, str] = field(default_factory=dict)
    """Why a series property is null although its tests were given, by its name (e.g. `mohr_coulomb`)."""

    def to_dict(self) -> dict:
        return asdict(self)


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def line_fit(x: np.ndarray, y: np.ndarray) -> tuple[float, float] | str:
    """Least-squares (slope, intercept) of y on x, both finite; or why there is none (fewer than two points, no
    spread of x, or a line beyond floating point). Closed form on scaled values: LAPACK's SVD, which np.polyfit
    uses, fails outright ("SVD did not converge") on spreads near 1e-300 or 1e300, and a fit of lab curves must
    answer for any finite input."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if len(x) < 2:
        return "fewer than two points"
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        return "a value is not finite"
    x_scale, y_scale = float(np.max(np.abs(x))), float(np.max(np.abs(y)))
    if x_scale == 0 or float(np.ptp(x)) <= x_scale * 1e-12:
        return "the points do not spread along the axis (a vertical line)"
    if y_scale == 0:
        return 0.0, 0.0
    u, v = x / x_scale, y / y_scale
    du = u - u.mean()
    slope_scaled = float(np.dot(du, v - v.mean()) / np.dot(du, du))
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        slope = slope_scaled * (y_scale / x_scale)
        intercept = (float(v.mean()) - slope_scaled * float(u.mean())) * y_scale
    if not (math.isfinite(slope) and math.isfinite(intercept)):
        return "its slope is beyond floating point (the curve is vertical at this scale)"
    return slope, intercept


def properties_of_test(confining_pressure_mpa: float, curves: TriaxialCurves) -> TestProperties:
    """Peak, E and ν of one test; a property the curve cannot give is null, with its reason in `not_computable`."""
    stress, axial = curves.deviatoric_stress_mpa, curves.axial_strain
    if len(stress) == 0 or not np.all(np.isfinite(stress)) or not np.all(np.isfinite(axial)):
        reason = f"{NOT_COMPUTABLE}: the curve is empty or holds a value that is not finite"
        return TestProperties(confining_pressure_mpa, None, None, None, None,
                              {name: reason for name in ("peak_deviatoric_stress_mpa", "axial_strain_at_peak",
                                                         "youngs_modulus_gpa", "poissons_ratio")})
    peak_index = int(np.argmax(stress))
    peak = float(stress[peak_index])
    before_peak = np.arange(len(stress)) <= peak_index
    window = before_peak & (stress >= WINDOW[0] * peak) & (stress <= WINDOW[1] * peak)
    modulus = poisson = None
    reasons: dict[str, str] = {}
    if peak <= 0:
        reason = f"{NOT_COMPUTABLE}: the peak deviatoric stress is not positive"
        reasons = {"youngs_modulus_gpa": reason, "poissons_ratio": reason}
    elif np.count_nonzero(window) < 2:
        reason = (f"{NOT_COMPUTABLE}: fewer than two points between {WINDOW[0]:.0%} and {WINDOW[1]:.0%} of the "
                  "peak before it")
        reasons = {"youngs_modulus_gpa": reason, "poissons_ratio": reason}
    else:
        stress_fit = line_fit(axial[window], stress[window])
        if isinstance(stress_fit, str):
            reasons["youngs_modulus_gpa"] = f"{NOT_COMPUTABLE}: the elastic window's σd–εa line: {stress_fit}"
        else:
            modulus = stress_fit[0] / 1000.0
        lateral_fit = NO_VOLUMETRIC_STRAIN if curves.volumetric_strain is None else \
            line_fit(axial[window], 0.5 * (curves.volumetric_strain[window] - axial[window]))
        if isinstance(lateral_fit, str):
            reasons["poissons_ratio"] = f"{NOT_COMPUTABLE}: " + (
                lateral_fit if curves.volumetric_strain is None else
                f"the elastic window's lateral strain line: {lateral_fit}")
        else:
            poisson = -lateral_fit[0]
    return TestProperties(confining_pressure_mpa, peak, float(axial[peak_index]), modulus, poisson, reasons)


def mohr_coulomb_or_reason(confining_pressures_mpa: Sequence[float],
                           peaks_mpa: Sequence[float | None]) -> MohrCoulomb | str:
    """The envelope through the peaks, or why there is none."""
    sigma3 = np.asarray(confining_pressures_mpa, dtype=float)
    if any(peak is None for peak in peaks_mpa):
        return "a test has no peak"
    if len(np.unique(sigma3)) < 2:
        return "needs tests at two or more confining pressures"
    with np.errstate(over="ignore", invalid="ignore"):
        sigma1 = sigma3 + np.asarray(peaks_mpa, dtype=float)
    fit = line_fit(sigma3, sigma1)
    if isinstance(fit, str):
        return f"{NOT_COMPUTABLE}: the σ1–σ3 line: {fit}"
    slope, intercept = fit
    if slope <= 1.0:
        return "the strength does not rise with confinement: no friction angle"
    sin_phi = (slope - 1.0) / (slope + 1.0)
    phi = math.asin(sin_phi)
    r_squared = None
    if len(sigma3) > 2:
        with np.errstate(over="ignore", invalid="ignore"):
            residual = sigma1 - (slope * sigma3 + intercept)
            spread = float(np.sum((sigma1 - sigma1.mean()) ** 2))
            r_squared = _finite(1.0 - float(np.sum(residual**2)) / spread) if spread > 0 else None
    cohesion = _finite(intercept * (1 - sin_phi) / (2 * math.cos(phi)))
    if cohesion is None:
        return f"{NOT_COMPUTABLE}: the cohesion is beyond floating point"
    return MohrCoulomb(math.degrees(phi), float(intercept), cohesion, r_squared)


def mohr_coulomb(confining_pressures_mpa: Sequence[float], peaks_mpa: Sequence[float | None]) -> MohrCoulomb | None:
    """The envelope through the peaks; None where `mohr_coulomb_or_reason` gives a reason."""
    envelope = mohr_coulomb_or_reason(confining_pressures_mpa, peaks_mpa)
    return None if isinstance(envelope, str) else envelope


def _mean(values: list[float | None]) -> float | None:
    known = [v for v in values if v is not None]
    return _finite(float(np.mean(known, dtype=float))) if known else None


def macro_properties(tests: Sequence[LabTest], tensile_strengths_mpa: Sequence[float] = (),
                     peak_strengths: Sequence[tuple[float, float | None]] = ()) -> MacroProperties:
    """Every property the tests give; any finite curves are accepted, and a property they cannot give is null
    with its reason in `not_computable` (of the series, or of the test). `peak_strengths`, (σ3, peak σd) of
    strength tests without curves, join the curves' peaks in the envelope and the UCS."""
    per_test = [properties_of_test(t.confining_pressure_mpa, t.curves) for t in tests]
    peaks = [(t.confining_pressure_mpa, t.peak_deviatoric_stress_mpa) for t in per_test] + list(peak_strengths)
    reasons: dict[str, str] = {}
    with np.errstate(over="ignore", invalid="ignore"):
        ucs = _mean([peak for pressure, peak in peaks if pressure == 0])
        tensile = _mean(list(tensile_strengths_mpa))
        ratio = _finite(ucs / tensile) if ucs is not None and tensile else None
    envelope = mohr_coulomb_or_reason([pressure for pressure, _ in peaks], [peak for _, peak in peaks])
    if isinstance(envelope, str):
        reasons["mohr_coulomb"] = envelope
    for name in ("youngs_modulus_gpa", "poissons_ratio"):
        if per_test and all(getattr(t, name) is None for t in per_test):
            reasons[name] = f"{NOT_COMPUTABLE} for any test (see each test's not_computable)"
    return MacroProperties(
        tests=per_test,
        youngs_modulus_gpa=_mean([t.youngs_modulus_gpa for t in per_test]),
        poissons_ratio=_mean([t.poissons_ratio for t in per_test]),
        mohr_coulomb=None if isinstance(envelope, str) else envelope,
        ucs_mpa=ucs,
        tensile_strength_mpa=tensile,
        ucs_to_tensile_ratio=ratio,
        not_computable=reasons,
    )


def relative_difference(simulated: float | None, experimental: float | None) -> float | None:
    """(simulated − experimental)/|experimental|; None without both, at experimental = 0, or beyond floating
    point."""
    if simulated is None or experimental is None or experimental == 0:
        return None
    with np.errstate(over="ignore"):
        return _finite((simulated - experimental) / abs(experimental))
