import numpy as np
import pytest

from demcal.curves import LabTest, TriaxialCurves
from demcal.objective import (
    CurvesDoNotOverlap,
    ObjectiveSettings,
    objective_value,
    pre_peak_end,
    r2_curve,
    score_test,
    score_tests,
)


def test_identical_curves_score_zero():
    x = np.linspace(0.0, 0.01, 50)
    y = 80.0 * np.sin(300.0 * x)
    assert r2_curve(x, y, x, y) == 0.0


def test_hand_computed_value_uses_2_max_len_resampling_and_trapezoids():
    # Resampled on 2·max(2, 3) = 6 points x = 0, 0.2, …, 1:
    # Ie = x, Ic = tent through (0.5, 1); Σtrap (Ie − Ic)² = 0.18, Σtrap Ie² = 0.34.
    experimental_x, experimental_y = np.array([0.0, 1.0]), np.array([0.0, 1.0])
    calculated_x, calculated_y = np.array([0.0, 0.5, 1.0]), np.array([0.0, 1.0, 0.0])
    assert r2_curve(experimental_x, experimental_y, calculated_x, calculated_y) == pytest.approx(9.0 / 17.0, rel=1e-12)


def test_partial_overlap_scores_only_the_common_strain_range():
    # Strain in units of 0.1 %: the lab covers [0, 10], the simulation [5, 20].
    experimental_x = np.arange(11.0)
    calculated_x = np.arange(5.0, 21.0)
    # Outside the common range [5, 10] the curves disagree wildly; inside, 2 against 1.5.
    experimental_y = np.where(experimental_x >= 5.0, 2.0, 1000.0)
    calculated_y = np.where(calculated_x <= 10.0, 1.5, -1000.0)
    assert r2_curve(experimental_x, experimental_y, calculated_x, calculated_y) == pytest.approx(0.5**2 / 2.0**2)


def test_disjoint_curves_are_an_error():
    with pytest.raises(CurvesDoNotOverlap):
        r2_curve(np.array([0.0, 1.0]), np.array([1.0, 1.0]), np.array([2.0, 3.0]), np.array([1.0, 1.0]))


def test_test_score_is_half_of_each_curve_and_objective_is_the_mean():
    x = np.linspace(0.0, 0.01, 20)
    experimental = TriaxialCurves(x, np.full(20, 2.0), np.full(20, 0.004))
    simulated = TriaxialCurves(x, np.full(20, 1.0), np.full(20, 0.004))
    score = score_test(experimental, simulated, 5.0)
    assert (score.r2_deviatoric_stress, score.r2_volumetric_strain) == (pytest.approx(0.25), 0.0)
    assert score.r2 == pytest.approx(0.125)
    scores = score_tests([LabTest(5.0, experimental), LabTest(10.0, experimental)], [simulated, experimental])
    assert objective_value(scores) == pytest.approx(0.0625)


def test_pre_peak_variant_scores_the_curves_up_to_a_fraction_of_the_peak_strain_plus_the_peak():
    # Lab: σd rises linearly to 100 MPa at εa = 0.004, then drops; εv constant.
    x = np.linspace(0.0, 0.006, 601)
    lab_stress = np.where(x <= 0.004, 25_000.0 * x, 100.0 - 40_000.0 * (x - 0.004))
    lab = TriaxialCurves(x, lab_stress, np.full(601, 0.001))
    # Simulated: the same up to εa = 0.0035, then a different failure with a peak of 90 MPa.
    sim_stress = np.where(x <= 0.0035, 25_000.0 * x,
                          np.minimum(25_000.0 * x, 90.0) - 60_000.0 * np.maximum(x - 0.0045, 0))
    simulated = TriaxialCurves(x, sim_stress, np.where(x <= 0.0035, 0.001, 0.002))
    whole = score_test(lab, simulated, 5.0)
    assert whole.r2 > 0.05 and whole.peak_stress_term is None
    variant = score_test(lab, simulated, 5.0, ObjectiveSettings(pre_peak_fraction=0.8))
    # Up to 0.8 × 0.004 = 0.0032 the curves agree: only the peak term is left, (90 − 100)² / 100².
    assert variant.r2_deviatoric_stress == pytest.approx(0.0, abs=1e-12)
    assert variant.r2_volumetric_strain == pytest.approx(0.0, abs=1e-12)
    assert variant.peak_stress_term == pytest.approx(0.01)
    assert variant.r2 == pytest.approx(0.01)
    # A fraction that reaches into the difference scores it.
    assert score_test(lab, simulated, 5.0, ObjectiveSettings(pre_peak_fraction=1.0)).r2_volumetric_strain > 0.0


def test_pre_peak_variant_stops_at_the_labs_onset_of_dilatancy():
    # εv compacts up to εa = 0.002 (the onset of dilatancy), then dilates; σd peaks at 0.004.
    x = np.linspace(0.0, 0.005, 501)
    lab = TriaxialCurves(x, np.where(x <= 0.004, 25_000.0 * x, 100.0), np.where(x <= 0.002, 0.5 * x, 0.002 - 0.5 * x))
    # The simulation dilates later: its curves differ only after the lab's onset.
    simulated = TriaxialCurves(x, lab.deviatoric_stress_mpa, np.where(x <= 0.003, 0.5 * x, 0.003 - 0.5 * x))
    assert pre_peak_end(lab, 0.8) == pytest.approx(0.002)
    assert pre_peak_end(lab, 0.4) == pytest.approx(0.0016)
    score = score_test(lab, simulated, 5.0, ObjectiveSettings(pre_peak_fraction=0.8))
    assert score.r2 == pytest.approx(0.0, abs=1e-12)
    assert score_test(lab, simulated, 5.0).r2_volumetric_strain > 0.1
