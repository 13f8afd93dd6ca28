"""Replicate packings and several lab specimens per σ3, on the analytic fake."""

import numpy as np
import pytest

from demcal.calibration import SimulationOutcome, evaluate_microparameters
from demcal.curves import LabTest, TriaxialCurves, mean_curves
from demcal.objective import pairwise_r2, score_test
from demcal.parameters import complete_microparameters
from tests.fakes import FakeSimulator, analytic_curves, lab_tests

TRUTH = complete_microparameters({})
NEAR = complete_microparameters({"em_gpa": 45.0})


def test_the_mean_curve_is_pointwise_over_the_range_every_replicate_reaches():
    short = TriaxialCurves.from_lists([0.0, 0.001, 0.002], [0.0, 10.0, 20.0], [0.0, 1e-4, 2e-4])
    long = TriaxialCurves.from_lists([0.0, 0.001, 0.002, 0.003], [0.0, 20.0, 40.0, 60.0], [0.0, 3e-4, 6e-4, 9e-4])
    mean = mean_curves([short, long])
    assert mean.axial_strain[0] == 0.0 and mean.axial_strain[-1] == 0.002 and len(mean.axial_strain) == 4
    np.testing.assert_allclose(mean.deviatoric_stress_mpa, 15000.0 * mean.axial_strain)
    np.testing.assert_allclose(mean.volumetric_strain, 0.2 * mean.axial_strain)
    assert mean_curves([short]) is short


def test_replicates_are_scored_as_their_mean_and_their_spread_is_the_evaluations_noise():
    simulator = FakeSimulator()
    record = evaluate_microparameters(lab_tests(TRUTH), simulator, NEAR, {"em_gpa": 45.0}, 0, replicates=3)
    assert len(record.outcomes) == 6 and [o.replicate for o in record.outcomes] == [0, 1, 2, 0, 1, 2]
    replicates = [analytic_curves(NEAR, 5.0, r) for r in range(3)]
    lab = lab_tests(TRUTH)[1]
    second = record.scores[1]
    assert second.r2 == pytest.approx(score_test(lab.curves, mean_curves(replicates), 5.0).r2)
    assert second.replicate_r2 == pytest.approx([score_test(lab.curves, c, 5.0).r2 for c in replicates])
    expected_noise = np.mean([pairwise_r2([analytic_curves(NEAR, p, r) for r in range(3)], p) for p in (1.0, 5.0)])
    assert record.replicate_noise == pytest.approx(expected_noise) and record.replicate_noise > 0
    single = evaluate_microparameters(lab_tests(TRUTH), FakeSimulator(), NEAR, {"em_gpa": 45.0}, 0)
    assert single.replicate_noise is None and single.scores[0].replicate_r2 == (single.scores[0].r2,)


def test_specimens_at_one_sigma3_share_its_simulations_and_each_is_a_term_of_the_objective():
    specimens = [LabTest(5.0, analytic_curves(TRUTH, 5.0, r)) for r in (0, 3)] + lab_tests(TRUTH, (10.0,))
    simulator = FakeSimulator()
    record = evaluate_microparameters(specimens, simulator, NEAR, {}, 0, replicates=2)
    assert simulator.pressures == [[5.0, 10.0]]
    assert len(record.scores) == 3 and record.scores[0].r2 != record.scores[1].r2
    assert record.r2 == pytest.approx(np.mean([s.r2 for s in record.scores]))


def test_one_failed_replicate_fails_the_evaluation_and_says_which():
    class OneReplicateFails(FakeSimulator):
        def __call__(self, microparameters, pressures, replicates=1):
            outcomes = super().__call__(microparameters, pressures, replicates)
            outcomes[1] = SimulationOutcome(1.0, None, failure="Yade exited with code 3", replicate=1)
            return outcomes

    record = evaluate_microparameters(lab_tests(TRUTH), OneReplicateFails(), NEAR, {}, 0, replicates=2)
    assert record.r2 is None and record.failure == "σ3 = 1 MPa, replicate 1: Yade exited with code 3"
    assert record.scores[0] is None and record.scores[1] is not None
