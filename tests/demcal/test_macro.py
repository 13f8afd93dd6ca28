import json
import math
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from demcal.curves import LabTest, TriaxialCurves
from demcal.macro import (
    line_fit,
    macro_properties,
    mohr_coulomb,
    properties_of_test,
    relative_difference,
)

E_MPA, NU = 24_700.0, 0.25
PHI_DEG, UCS_MPA = 50.0, 60.0
K = (1 + math.sin(math.radians(PHI_DEG))) / (1 - math.sin(math.radians(PHI_DEG)))


def elastic_brittle_curves(sigma3):
    """Linear elastic to the Mohr–Coulomb peak, then a drop; εv = εa(1 − 2ν) while elastic."""
    peak = UCS_MPA + (K - 1) * sigma3
    strain = np.linspace(0.0, 1.2 * peak / E_MPA, 200)
    stress = np.where(strain <= peak / E_MPA, E_MPA * strain, 0.5 * peak)
    volumetric = np.where(strain <= peak / E_MPA, strain * (1 - 2 * NU), -strain)
    return TriaxialCurves(strain, stress, volumetric)


def test_modulus_poisson_and_peak_of_an_elastic_brittle_curve():
    properties = properties_of_test(5.0, elastic_brittle_curves(5.0))
    assert properties.youngs_modulus_gpa == pytest.approx(E_MPA / 1000.0, rel=1e-9)
    assert properties.poissons_ratio == pytest.approx(NU, rel=1e-9)
    assert properties.peak_deviatoric_stress_mpa == pytest.approx(UCS_MPA + (K - 1) * 5.0, rel=1e-2)


def test_mohr_coulomb_envelope_through_exact_peaks():
    sigma3 = [1.0, 5.0, 10.0]
    envelope = mohr_coulomb(sigma3, [UCS_MPA + (K - 1) * s for s in sigma3])
    assert envelope.friction_angle_deg == pytest.approx(PHI_DEG)
    assert envelope.ucs_mpa == pytest.approx(UCS_MPA)
    expected_cohesion = UCS_MPA * (1 - math.sin(math.radians(PHI_DEG))) / (2 * math.cos(math.radians(PHI_DEG)))
    assert envelope.cohesion_mpa == pytest.approx(expected_cohesion)
    assert envelope.r_squared == pytest.approx(1.0)


def test_series_properties_and_single_test_has_no_envelope():
    series = macro_properties([LabTest(s, elastic_brittle_curves(s)) for s in (1.0, 5.0, 10.0)])
    assert series.youngs_modulus_gpa == pytest.approx(24.7)
    assert series.mohr_coulomb.friction_angle_deg == pytest.approx(PHI_DEG, abs=0.5)
    assert macro_properties([LabTest(5.0, elastic_brittle_curves(5.0))]).mohr_coulomb is None
    assert mohr_coulomb([1.0, 5.0], [50.0, 40.0]) is None  # weaker when confined: no friction angle


def test_relative_difference():
    assert relative_difference(24.4, 24.7) == pytest.approx(-0.3 / 24.7)
    assert relative_difference(None, 24.7) is None


def test_a_near_vertical_curve_has_its_exact_slope_or_is_not_computable_instead_of_an_error():
    """np.polyfit's SVD failed ("did not converge") on such windows; the fit gives the slope while it is a float
    and names why there is none beyond."""
    strain = np.linspace(0.0, 1e-300, 20)
    steep = properties_of_test(5.0, TriaxialCurves(strain, np.linspace(0.0, 100.0, 20), strain))
    assert steep.youngs_modulus_gpa == pytest.approx(1e299) and steep.poissons_ratio == pytest.approx(0.0)
    vertical = properties_of_test(5.0, TriaxialCurves(strain, np.linspace(0.0, 1e10, 20), strain))
    assert vertical.peak_deviatoric_stress_mpa == 1e10 and vertical.youngs_modulus_gpa is None
    assert vertical.not_computable["youngs_modulus_gpa"].startswith("not computable")
    assert "beyond floating point" in vertical.not_computable["youngs_modulus_gpa"]


@pytest.mark.parametrize("stress, reason", [
    (np.full(20, 5.0), "fewer than two points"),  # constant: the whole window is the peak's point
    (np.zeros(20), "not positive"),
    (-np.linspace(0.0, 100.0, 20), "not positive"),
])
def test_degenerate_curves_give_reasons(stress, reason):
    series = macro_properties([LabTest(s, TriaxialCurves(np.linspace(0, 0.01, 20), stress, np.full(20, 1e-4)))
                               for s in (0.0, 1.0, 5.0)])
    assert series.youngs_modulus_gpa is None and reason in series.tests[0].not_computable["youngs_modulus_gpa"]
    assert "youngs_modulus_gpa" in series.not_computable
    json.dumps(series.to_dict(), allow_nan=False)


def test_an_envelope_of_two_tests_or_equal_peaks_has_no_r_squared_and_one_pressure_says_why():
    assert mohr_coulomb([1.0, 5.0], [60.0, 80.0]).r_squared is None
    single = macro_properties([LabTest(5.0, elastic_brittle_curves(5.0))])
    assert single.mohr_coulomb is None and "two or more confining pressures" in single.not_computable["mohr_coulomb"]


FINITE = st.floats(allow_nan=False, allow_infinity=False)
PRESSURES = st.sampled_from([0.0, 1.0, 5.0, 10.0, 1e-300, 1e300])


@st.composite
def finite_tests(draw):
    """Any finite curves, of any length from 0, at any σ3: what the macro fit must survive."""
    points = draw(st.integers(0, 30))
    arrays = [np.asarray(draw(st.lists(FINITE, min_size=points, max_size=points)), dtype=float) for _ in range(3)]
    if draw(st.booleans()):
        arrays[0] = np.sort(arrays[0])
    return LabTest(draw(PRESSURES), TriaxialCurves(*arrays))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(finite_tests(), min_size=1, max_size=4), st.lists(st.floats(1e-3, 500.0), max_size=3))
def test_any_finite_curves_give_properties_that_are_finite_or_null_with_a_reason(tests, tensile):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow or division by zero passes unnoticed
        series = macro_properties(tests, tensile)
        lab = macro_properties(tests[::-1], tensile)
        difference = relative_difference(series.youngs_modulus_gpa, lab.youngs_modulus_gpa)
    document = series.to_dict()
    json.dumps(document, allow_nan=False)  # what /best, /export and the plots send
    assert difference is None or math.isfinite(difference)
    for test in document["tests"]:
        for name in ("peak_deviatoric_stress_mpa", "youngs_modulus_gpa", "poissons_ratio"):
            assert test[name] is not None or name in test["not_computable"], test


@settings(max_examples=200, deadline=None)
@given(st.floats(1e-2, 1e3), st.floats(0.0, 0.49), st.floats(1e-6, 1e-1), st.floats(1e-3, 1e4))
def test_a_linear_elastic_window_of_any_scale_gives_its_modulus(modulus_gpa, poisson, strain_at_peak, unit):
    """The scaled closed-form fit recovers E and ν whatever the scale of the strains (`unit`)."""
    strain = np.linspace(0.0, strain_at_peak, 50)
    stress = modulus_gpa * 1000.0 * strain
    properties = properties_of_test(1.0, TriaxialCurves(strain, stress, strain * (1 - 2 * poisson)))
    assert properties.youngs_modulus_gpa == pytest.approx(modulus_gpa, rel=1e-6)
    assert properties.poissons_ratio == pytest.approx(poisson, rel=1e-6, abs=1e-9)
    assert line_fit(strain * unit, stress)[0] == pytest.approx(modulus_gpa * 1000.0 / unit, rel=1e-6)
