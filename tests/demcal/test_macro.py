import math

import numpy as np
import pytest

from demcal.curves import LabTest, TriaxialCurves
from demcal.macro import (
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
