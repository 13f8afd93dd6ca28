"""Peak strengths and elastic moduli as lab tests (demcal.labtests): scored by hand, in the objective, in the early
stopping bound, in the surrogate's features, and through a calibration of the fake simulator."""

import math

import numpy as np
import pytest

from demcal.calibration import CalibrationProblem, calibrate, evaluate_microparameters
from demcal.curves import LabTestType, TriaxialCurves
from demcal.early_stopping import r2_lower_bound
from demcal.labtests import VALUE_TEST_TYPES, ModulusTest, StrengthTest, value_test_from_dict
from demcal.objective import LabTestWeights, objective_value, score_test
from demcal.observations import outcome_curves
from demcal.optimizer import OptimizerSettings
from demcal.parameters import complete_microparameters
from demcal.surrogate import FeatureSpace, compression_features
from tests.fakes import FakeSimulator, analytic_curves, lab_tests

TRUTH = complete_microparameters({})
NEAR = complete_microparameters({"em_gpa": 30.0, "t_mpa": 6.0})


def elastic_curves(modulus_gpa: float, poissons_ratio: float, peak_mpa: float) -> TriaxialCurves:
    """Linear to the peak at strain peak/E, then softening; εv = εa(1 − 2ν) before the peak."""
    strain = np.linspace(0.0, 2 * peak_mpa / (modulus_gpa * 1000), 81)
    stress = np.minimum(modulus_gpa * 1000 * strain, peak_mpa * (2 - modulus_gpa * 1000 * strain / peak_mpa))
    return TriaxialCurves(strain, stress, strain * (1 - 2 * poissons_ratio))


def test_a_strength_scores_the_peak_deviatoric_stress_by_hand():
    lab = StrengthTest(10.0, 110.0)  # σd at the peak: 100 MPa
    assert lab.lab_values() == {"peak_deviatoric_stress_mpa": 100.0}
    low, high = elastic_curves(20.0, 0.25, 90.0), elastic_curves(20.0, 0.25, 110.0)
    alone = lab.score([low])
    assert alone.r2 == pytest.approx(0.01) and alone.simulated == {"peak_deviatoric_stress_mpa": pytest.approx(90.0)}
    # Two packings: their mean peak is the lab's; each alone is 10 % off.
    both = lab.score([low, high])
    assert both.r2 == pytest.approx(0.0) and both.replicate_r2 == (pytest.approx(0.01), pytest.approx(0.01))
    assert lab.pairwise_term([low, high]) == pytest.approx(np.mean([(20 / 90) ** 2, (20 / 110) ** 2]))
    assert both.test_type == LabTestType.STRENGTH and both.weight(LabTestWeights()) == 0.5


def test_moduli_are_read_over_the_labs_range_and_scored_per_value_by_hand():
    curves = elastic_curves(20.0, 0.25, 100.0)
    lab = ModulusTest(5.0, youngs_modulus_gpa=25.0, poissons_ratio=0.2, stress_range_mpa=(20.0, 60.0))
    assert lab.read(curves) == {"youngs_modulus_gpa": pytest.approx(20.0), "poissons_ratio": pytest.approx(0.25)}
    score = lab.score([curves])
    assert score.r2 == pytest.approx(0.5 * (0.2**2 + 0.25**2))
    # Two values: each weighs one curve pair.
    assert score.weight(LabTestWeights()) == 1.0 and ModulusTest(5.0, 25.0).weight(LabTestWeights()) == 0.5
    # Without a range: 40–60 % of the simulated peak, the compression features' tangent modulus.
    default = ModulusTest(5.0, 20.0)
    assert default.read(curves) == {"youngs_modulus_gpa": pytest.approx(20.0)}
    assert default.score([curves]).r2 == pytest.approx(0.0)
    # A range above the simulated peak cannot be read: the reason names the range and the peak.
    reason = ModulusTest(5.0, 20.0, stress_range_mpa=(120.0, 150.0)).score([curves])
    assert isinstance(reason, str) and "120" in reason and "moduli test at σ3 = 5 MPa" in reason
    # ν needs εv: a curve without it gives a reason for ν, not a number.
    no_volume = TriaxialCurves(curves.axial_strain, curves.deviatoric_stress_mpa, None)
    assert "poissons_ratio" in lab.read(no_volume)


def test_value_tests_round_trip_through_their_stored_form():
    tests = [StrengthTest(4.0, 250.0), ModulusTest(0.0, 60.0, 0.25, (30.0, 90.0)), ModulusTest(10.0, 70.0)]
    assert [value_test_from_dict(t.to_dict()) for t in tests] == tests
    assert set(VALUE_TEST_TYPES) == {"strength", "moduli"}


def test_the_objective_weighs_a_value_as_one_curve_pair():
    curves = elastic_curves(20.0, 0.25, 100.0)
    lab_curve = elastic_curves(22.0, 0.25, 100.0)
    triaxial = score_test(lab_curve, curves, 5.0)
    strength = StrengthTest(5.0, 125.0).score([curves])  # (100 − 120)/120
    moduli = ModulusTest(5.0, 25.0, 0.2).score([curves])
    expected = (triaxial.r2 * 1.0 + strength.r2 * 0.5 + moduli.r2 * 1.0) / 2.5
    assert objective_value([triaxial, strength, moduli]) == pytest.approx(expected)
    weights = LabTestWeights(strength=2.0, moduli=0.0)
    assert objective_value([triaxial, strength, moduli], weights) == pytest.approx(
        (triaxial.r2 + 2.0 * strength.r2) / 3.0)


def test_a_partial_peak_above_the_labs_bounds_the_strength_term():
    curves = analytic_curves(NEAR, 10.0)
    peak = float(np.max(curves.deviatoric_stress_mpa))
    strength = StrengthTest(10.0, 10.0 + 0.5 * peak)  # the lab's peak σd is half the simulated one
    partial = TriaxialCurves(curves.axial_strain[:40], curves.deviatoric_stress_mpa[:40],
                             curves.volumetric_strain[:40])
    so_far = float(np.max(partial.deviatoric_stress_mpa))
    assert strength.lower_bound(partial) == pytest.approx((so_far / (0.5 * peak) - 1) ** 2)
    assert strength.lower_bound(partial) <= strength.score([curves]).r2
    # Below the lab's peak so far: nothing is known yet.
    assert StrengthTest(10.0, 10.0 + 2 * peak).lower_bound(partial) == 0.0
    from demcal.calibration import SimulationOutcome
    outcome = SimulationOutcome(10.0, partial, stopped_early=True)
    assert r2_lower_bound([], [], [outcome], value_tests=[strength]) == pytest.approx(strength.lower_bound(partial))


def test_an_evaluation_simulates_the_value_tests_own_pressures_once():
    simulator = FakeSimulator()
    strength = StrengthTest(20.0, 20.0 + float(np.max(analytic_curves(TRUTH, 20.0).deviatoric_stress_mpa)))
    moduli = ModulusTest(5.0, compression_features(analytic_curves(TRUTH, 5.0))[2])
    record = evaluate_microparameters(lab_tests(TRUTH, (5.0,)), simulator, NEAR, {}, 0, value_tests=[strength, moduli])
    assert simulator.pressures == [[5.0, 20.0]]  # σ3 = 5 MPa serves the curve and the moduli
    near = {p: analytic_curves(NEAR, p) for p in (5.0, 20.0)}
    curve = score_test(lab_tests(TRUTH, (5.0,))[0].curves, near[5.0], 5.0)
    values = [strength.score([near[20.0]]), moduli.score([near[5.0]])]
    assert [s.r2 for s in record.value_scores] == [pytest.approx(v.r2) for v in values]
    assert record.r2 == pytest.approx((curve.r2 + 0.5 * values[0].r2 + 0.5 * values[1].r2) / 2.0)
    assert record.value_tests == (strength, moduli)


def test_a_value_that_cannot_be_read_fails_the_evaluation_with_its_reason():
    record = evaluate_microparameters(lab_tests(TRUTH, (5.0,)), FakeSimulator(), NEAR, {}, 0,
                                      value_tests=[ModulusTest(5.0, 30.0, stress_range_mpa=(9000.0, 9500.0))])
    assert record.r2 is None and record.value_scores == [None]
    assert "moduli test at σ3 = 5 MPa" in record.failure and "9000" in record.failure


def test_strengths_and_moduli_alone_are_a_problem_the_loop_calibrates():
    strengths = [StrengthTest(p, p + float(np.max(analytic_curves(TRUTH, p).deviatoric_stress_mpa)))
                 for p in (0.0, 5.0, 10.0)]
    moduli = [ModulusTest(0.0, compression_features(analytic_curves(TRUTH, 0.0))[2])]
    problem = CalibrationProblem([], {"em_gpa": (30.0, 70.0)}, value_tests=[*strengths, *moduli])
    result = calibrate(problem, FakeSimulator(), OptimizerSettings(seed=3, max_evaluations=30))
    assert result.best_x[0] == pytest.approx(TRUTH["em_gpa"], rel=0.03)


def test_the_surrogate_shares_a_feature_the_curves_already_give_and_adds_the_others():
    curve_tests = lab_tests(TRUTH, (5.0,))
    strength_same = StrengthTest(5.0, 100.0)
    strength_new = StrengthTest(20.0, 200.0)
    moduli_range = ModulusTest(5.0, 30.0, 0.2, (10.0, 30.0))
    space = FeatureSpace.of(curve_tests, (), [strength_same, strength_new, moduli_range])
    plain = FeatureSpace.of(curve_tests)
    new = [n for n in space.names if n not in plain.names]
    assert new == ["σ3 = 20 MPa: peak_deviatoric_stress_mpa", "σ3 = 5 MPa: youngs_modulus_gpa over σd 10–30 MPa",
                   "σ3 = 5 MPa: poissons_ratio over σd 10–30 MPa"]
    peak_5 = space.names.index("σ3 = 5 MPa: peak_deviatoric_stress_mpa")
    assert sorted(space.lab_values[space.lab_feature == peak_5]) == sorted(
        [95.0, float(np.max(curve_tests[0].curves.deviatoric_stress_mpa))])
    record = evaluate_microparameters(curve_tests, FakeSimulator(), NEAR, {}, 0,
                                      value_tests=[strength_same, strength_new, moduli_range])
    by_pressure, _ = outcome_curves(record.outcomes)
    mean, variance = space.simulated(by_pressure)
    assert variance is None and len(mean) == len(space.names)
    assert mean[space.names.index(new[0])] == pytest.approx(np.max(analytic_curves(NEAR, 20.0)
                                                                   .deviatoric_stress_mpa))
    assert math.isfinite(mean[space.names.index(new[1])]) and math.isfinite(mean[space.names.index(new[2])])


def test_peak_strengths_join_the_curves_peaks_in_the_envelope_and_the_ucs():
    from demcal.macro import macro_properties
    curve = elastic_curves(20.0, 0.25, 100.0)  # at σ3 = 5 MPa: σ1 = 105
    from demcal.curves import LabTest
    alone = macro_properties([LabTest(5.0, curve)])
    assert alone.mohr_coulomb is None and alone.ucs_mpa is None
    both = macro_properties([LabTest(5.0, curve)], peak_strengths=[(0.0, 60.0), (10.0, 140.0)])  # (σ3, peak σd)
    assert both.ucs_mpa == 60.0
    # σ1 = 60, 105, 150 at σ3 = 0, 5, 10: k = 9, C0 = 60, φ = asin(8/10).
    assert both.mohr_coulomb.ucs_mpa == pytest.approx(60.0)
    assert both.mohr_coulomb.friction_angle_deg == pytest.approx(math.degrees(math.asin(0.8)))
    assert macro_properties([], peak_strengths=[(0.0, None)]).not_computable["mohr_coulomb"] == "a test has no peak"
