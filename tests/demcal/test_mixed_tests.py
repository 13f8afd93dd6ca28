"""Triaxial, unconfined (σ3 = 0) and Brazilian tests in one objective."""

import numpy as np
import pytest

from demcal.calibration import CalibrationProblem, calibrate, evaluate_microparameters
from demcal.curves import LabTest, LabTestType, TriaxialCurves
from demcal.labtests import BrazilianTest
from demcal.labtests.brazilian import score_brazilian
from demcal.objective import (
    LabTestWeights,
    ObjectiveSettings,
    objective_value,
    score_test,
)
from demcal.optimizer import OptimizerSettings
from demcal.parameters import complete_microparameters
from demcal.uncertainty import lab_specimen_noise
from tests.fakes import FakeSimulator, analytic_tensile_strength, lab_tests

TRUTH = complete_microparameters({})
NEAR = complete_microparameters({"t_mpa": 6.0})


def flat_curves(stress_mpa: float) -> TriaxialCurves:
    x = np.linspace(0.0, 0.01, 20)
    return TriaxialCurves(x, np.full(20, stress_mpa), np.full(20, 0.004))


def test_each_type_is_a_term_weighted_by_its_type_by_hand():
    triaxial = score_test(flat_curves(2.0), flat_curves(1.0), 5.0)   # 0.5 × 0.25 + 0.5 × 0 = 0.125
    ucs = score_test(flat_curves(4.0), flat_curves(3.0), 0.0)        # 0.5 × (1/4)² = 0.03125
    brazilian = score_brazilian(BrazilianTest(5.0), [BrazilianTest(4.0), BrazilianTest(6.0)])
    assert (triaxial.r2, ucs.r2) == (pytest.approx(0.125), pytest.approx(0.03125))
    assert [s.test_type for s in (triaxial, ucs, brazilian)] == [LabTestType.TRIAXIAL, LabTestType.UCS,
                                                                 LabTestType.BRAZILIAN]
    # The replicates' mean strength (5 MPa) is the lab's: no term; each replicate alone is 20 % off.
    assert brazilian.simulated_tensile_strength_mpa == 5.0 and brazilian.r2 == 0.0
    assert brazilian.replicate_r2 == (pytest.approx(0.04), pytest.approx(0.04))
    off = score_brazilian(BrazilianTest(5.0), [BrazilianTest(4.0)])
    assert off.r2 == pytest.approx(0.04) and off.replicate_r2 == ()
    # Defaults: triaxial and UCS weigh 1, a strength weighs like one curve pair (0.5).
    assert objective_value([triaxial, ucs, off]) == pytest.approx((0.125 + 0.03125 + 0.5 * 0.04) / 2.5)
    weights = LabTestWeights(triaxial=1.0, ucs=2.0, brazilian=3.0)
    assert objective_value([triaxial, ucs, off], weights) == pytest.approx((0.125 + 2 * 0.03125 + 3 * 0.04) / 6)
    # Triaxial tests alone keep the thesis's plain mean.
    assert objective_value([triaxial, triaxial, ucs]) == pytest.approx(np.mean([0.125, 0.125, 0.03125]))


def test_the_disc_is_simulated_only_when_there_are_brazilian_tests_and_every_specimen_shares_it():
    simulator = FakeSimulator()
    plain = evaluate_microparameters(lab_tests(TRUTH, (0.0, 5.0)), simulator, NEAR, {}, 0)
    assert plain.simulated_scores == [] and not any(o.simulation for o in plain.outcomes)

    lab_strengths = [BrazilianTest(2.6), BrazilianTest(2.8)]
    record = evaluate_microparameters(lab_tests(TRUTH, (0.0, 5.0)), simulator, NEAR, {}, 1, replicates=2,
                                      simulated_tests=lab_strengths)
    discs = [o for o in record.outcomes if o.simulation == "brazilian"]
    assert [o.replicate for o in discs] == [0, 1] and len(record.outcomes) == 6
    simulated = np.mean([analytic_tensile_strength(NEAR, r) for r in (0, 1)])
    assert [s.simulated_tensile_strength_mpa for s in record.simulated_scores] == [pytest.approx(simulated)] * 2
    terms = [((simulated - lab.tensile_strength_mpa) / lab.tensile_strength_mpa) ** 2 for lab in lab_strengths]
    curve_terms = [s.r2 for s in record.scores]
    assert record.r2 == pytest.approx((sum(curve_terms) + 0.5 * sum(terms)) / 3.0)
    assert record.scores[0].test_type == LabTestType.UCS


def test_a_failed_disc_fails_the_evaluation_with_its_reason():
    simulator = FakeSimulator(lambda m: "Yade exited with code 3")
    record = evaluate_microparameters(lab_tests(TRUTH, (5.0,)), simulator, NEAR, {}, 0,
                                      simulated_tests=[BrazilianTest(2.7)])
    assert record.r2 is None and record.simulated_scores == [None]
    assert "Brazilian test: Yade exited with code 3" in record.failure


def test_the_noise_counts_the_discs_and_the_brazilian_specimens_scatter():
    record = evaluate_microparameters(lab_tests(TRUTH, (5.0,)), FakeSimulator(), NEAR, {}, 0, replicates=2,
                                      simulated_tests=[BrazilianTest(2.7)])
    without = evaluate_microparameters(lab_tests(TRUTH, (5.0,)), FakeSimulator(), NEAR, {}, 0, replicates=2)
    strengths = [analytic_tensile_strength(NEAR, r) for r in (0, 1)]
    disc_noise = np.mean([((a - b) / b) ** 2 for a, b in (strengths, strengths[::-1])])
    assert record.replicate_noise == pytest.approx((without.replicate_noise + 0.5 * disc_noise) / 1.5)
    specimens = [BrazilianTest(2.0), BrazilianTest(2.5)]
    expected = np.mean([(0.5 / 2.5) ** 2, (0.5 / 2.0) ** 2])
    assert lab_specimen_noise([LabTest(5.0, flat_curves(1.0))], ObjectiveSettings(), specimens) == \
        pytest.approx(expected)


def test_a_calibration_over_mixed_tests_finds_the_bond_strength():
    # The fake's curves feel t only through εv; its disc strength is 0.6·t.
    lab = lab_tests(TRUTH, (0.0, 5.0))
    bounds = {"em_gpa": (5.0, 120.0), "t_mpa": (1.0, 13.0)}
    settings = OptimizerSettings(max_evaluations=150, seed=3)
    with_disc = calibrate(CalibrationProblem(lab, bounds, simulated_tests=[
        BrazilianTest(analytic_tensile_strength(TRUTH))]), FakeSimulator(), settings)
    assert with_disc.best_x[1] == pytest.approx(TRUTH["t_mpa"], rel=0.05)
