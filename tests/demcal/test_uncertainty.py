"""The interval per parameter: its computation by hand, and on a calibration with the analytic fake."""

import numpy as np
import pytest

from demcal.calibration import (
    WITHIN_NOISE,
    CalibrationProblem,
    StoredEvaluation,
    calibrate,
)
from demcal.curves import LabTest
from demcal.objective import pairwise_r2
from demcal.optimizer import OptimizerSettings
from demcal.parameters import complete_microparameters
from demcal.uncertainty import (
    INDISTINGUISHABLE_SET,
    NOISE_LIKELIHOOD,
    R2_METHODS,
    EvaluatedPoint,
    estimate_uncertainty,
    lab_specimen_noise,
    local_design,
)
from tests.fakes import ConcurrencyProbe, FakeSimulator, analytic_curves, lab_tests

BOUNDS = {"em_gpa": (5.0, 120.0), "phi_b_deg": (10.0, 50.0)}


# The indistinguishable set, z = 1, the replicates' noise only: the simplest reading, checked by hand.
SET_BY_REPLICATES = {"method": INDISTINGUISHABLE_SET, "floor_multiple": 1.0, "residual_floor": False}


def held_out_problem(lab_replicate: int, **options) -> CalibrationProblem:
    """Table 3.2 on the fake, its lab specimen another packing (replicate) than the model's 0 and 1."""
    truth = complete_microparameters({})
    lab = [LabTest(p, analytic_curves(truth, p, lab_replicate)) for p in (1.0, 5.0)]
    return CalibrationProblem(lab, BOUNDS, {"em_gpa": 38.9, "phi_b_deg": 31.4}, replicates=2, **options)


def point(index, em, phi, objective, noise=0.01):
    return EvaluatedPoint(index, {"em_gpa": em, "phi_b_deg": phi}, objective, noise)


def test_the_interval_spans_the_points_within_the_floor_of_the_best():
    points = [point(0, 40.0, 30.0, 0.050), point(1, 48.0, 20.0, 0.012), point(2, 55.0, 16.0, 0.020),
              point(3, 52.0, 25.0, 0.021), point(4, 90.0, 40.0, 0.300), point(5, 60.0, 12.0, None, None)]
    uncertainty = estimate_uncertainty(points, BOUNDS, replicates=2, **SET_BY_REPLICATES)
    assert uncertainty.model_noise == 0.01 and uncertainty.expected_floor == 0.01
    assert uncertainty.threshold == pytest.approx(0.022)
    assert uncertainty.indistinguishable == [1, 2, 3]
    assert uncertainty.intervals["em_gpa"].lower == 48.0 and uncertainty.intervals["em_gpa"].upper == 55.0
    assert uncertainty.intervals["phi_b_deg"].best == 20.0
    assert (uncertainty.intervals["phi_b_deg"].lower, uncertainty.intervals["phi_b_deg"].upper) == (16.0, 25.0)
    assert uncertainty.intervals["phi_b_deg"].share_of_bounds == pytest.approx(9.0 / 40.0)
    wider = estimate_uncertainty(points, BOUNDS, replicates=2, **{**SET_BY_REPLICATES, "floor_multiple": 4.0})
    assert wider.indistinguishable == [1, 2, 3, 0] and wider.intervals["phi_b_deg"].upper == 30.0


def test_the_model_noise_is_the_median_over_the_best_evaluations():
    points = [point(i, 50.0, 20.0, 0.01 * (i + 1), noise=0.001 * (i + 1)) for i in range(30)]
    assert estimate_uncertainty(points, BOUNDS, replicates=2).model_noise == pytest.approx(0.0055)


def test_the_floor_is_at_least_the_best_fits_own_r2_by_default():
    points = [point(0, 40.0, 30.0, 0.050, 0.002), point(1, 48.0, 20.0, 0.012, 0.002)]
    assert estimate_uncertainty(points, BOUNDS, 2).expected_floor == 0.012
    assert estimate_uncertainty(points, BOUNDS, 2, residual_floor=False).expected_floor == 0.002


def test_without_measured_noise_the_interval_rests_on_the_residual_and_says_so():
    points = [point(0, 40.0, 30.0, 0.05, None), point(1, 48.0, 20.0, 0.01, None)]
    uncertainty = estimate_uncertainty(points, BOUNDS, replicates=1)
    assert uncertainty.expected_floor == 0.01 and set(uncertainty.intervals) == set(BOUNDS)
    assert any("only the best fit's own R2" in w and "sample.replicates ≥ 2" in w for w in uncertainty.warnings)
    measured_only = estimate_uncertainty(points, BOUNDS, replicates=1, residual_floor=False)
    assert measured_only.intervals == {} and "sample.replicates ≥ 2" in measured_only.reason
    assert "no evaluation succeeded" in estimate_uncertainty([], BOUNDS, 2).reason


def test_a_wide_interval_and_an_unexplored_best_are_warned_about():
    points = [point(0, 6.0, 30.0, 0.011), point(1, 115.0, 20.0, 0.010), point(2, 50.0, 20.0, 0.5)]
    warnings = estimate_uncertainty(points, BOUNDS, 2, **SET_BY_REPLICATES).warnings
    assert any(w.startswith("em_gpa: the interval spans 95 % of its bounds") for w in warnings)
    lonely = estimate_uncertainty([point(0, 50.0, 20.0, 0.01, 0.001), point(1, 90.0, 40.0, 0.5)], BOUNDS, 2,
                                  **SET_BY_REPLICATES)
    assert any("only the best point" in w for w in lonely.warnings)


def test_lab_specimens_at_one_sigma3_give_the_lab_side_of_the_noise():
    truth = complete_microparameters({})
    specimens = [LabTest(5.0, analytic_curves(truth, 5.0, r)) for r in (0, 2)] + lab_tests(truth, (10.0,))
    expected = pairwise_r2([analytic_curves(truth, 5.0, r) for r in (0, 2)], 5.0)
    assert lab_specimen_noise(specimens) == pytest.approx(expected) and expected > 0
    assert lab_specimen_noise(lab_tests(truth)) is None
    # Lab specimens alone give an interval even on one packing.
    points = [point(0, 40.0, 30.0, 0.05, None), point(1, 48.0, 20.0, 0.01, None)]
    assert estimate_uncertainty(points, BOUNDS, 1, lab_noise=0.1, **SET_BY_REPLICATES).indistinguishable == [1, 0]


def test_the_likelihood_method_weighs_each_point_by_its_misfit_in_floors():
    points = [point(0, 40.0, 30.0, 0.010), point(1, 50.0, 20.0, 0.020), point(2, 60.0, 16.0, 0.040)]
    uncertainty = estimate_uncertainty(points, BOUNDS, replicates=2, method=NOISE_LIKELIHOOD, floor_multiple=1.0,
                                       residual_floor=False)
    weights = np.exp(-np.array([0.0, 1.0, 3.0]))  # ΔR2 of 0, 1 and 3 floors (0.01)
    em = np.array([40.0, 50.0, 60.0])
    mean = np.average(em, weights=weights)
    spread = np.sqrt(np.average((em - mean) ** 2, weights=weights))
    interval = uncertainty.intervals["em_gpa"]
    assert (interval.lower, interval.upper) == pytest.approx((mean - 2 * spread, mean + 2 * spread))
    assert uncertainty.effective_points == pytest.approx(weights.sum() ** 2 / (weights**2).sum())
    assert uncertainty.method == NOISE_LIKELIHOOD and uncertainty.indistinguishable == [0, 1]
    clipped = estimate_uncertainty([point(0, 6.0, 30.0, 0.01), point(1, 30.0, 20.0, 0.01)], BOUNDS, 2,
                                   method=NOISE_LIKELIHOOD)
    assert clipped.intervals["em_gpa"].lower == 5.0  # never beyond the bounds
    with pytest.raises(ValueError, match="known: indistinguishable set, noise likelihood"):
        estimate_uncertainty(points, BOUNDS, 2, method="bootstrap")


def test_on_a_fake_calibration_with_replicates_the_interval_widens_with_z():
    problem = held_out_problem(lab_replicate=2)
    records = []
    calibrate(problem, FakeSimulator(), OptimizerSettings(max_evaluations=120, target_r2=0.0), records.append)
    points = [EvaluatedPoint(r.index, r.parameters, r.r2, r.replicate_noise) for r in records]
    for method in R2_METHODS:
        widths = []
        for z in (1.0, 3.0, 10.0):
            uncertainty = estimate_uncertainty(points, problem.bounds, 2, problem.lab_noise, z, method,
                                               residual_floor=False)
            within = [r for r in records if r.r2 is not None and r.r2 <= uncertainty.threshold]
            assert sorted(uncertainty.indistinguishable) == [r.index for r in within]
            best_ten = sorted((r for r in records if r.r2 is not None), key=lambda r: r.r2)[:10]
            assert uncertainty.expected_floor == pytest.approx(np.median([r.replicate_noise for r in best_ten]))
            widths.append(uncertainty.intervals["em_gpa"].upper - uncertainty.intervals["em_gpa"].lower)
        # The set only grows with z; the weighted spread need not, but a wider likelihood reaches further.
        assert widths[-1] > widths[0], (method, widths)
        assert method != R2_METHODS[0] or widths == sorted(widths), widths


def test_a_calibration_may_stop_once_its_best_stays_within_the_noise():
    settings = OptimizerSettings(max_evaluations=400, target_r2=0.0)
    result = calibrate(held_out_problem(lab_replicate=3, stop_within_noise_chains=3), FakeSimulator(), settings)
    assert result.stop_reason == WITHIN_NOISE and result.evaluations < 400
    never = calibrate(held_out_problem(lab_replicate=3), FakeSimulator(), settings)
    assert never.stop_reason == "max_evaluations"


def test_the_local_design_is_a_latin_hypercube_around_the_best_within_the_bounds():
    design = local_design((50.0, 12.0), [(5.0, 120.0), (10.0, 50.0)], 10, seed=3)
    assert design == local_design((50.0, 12.0), [(5.0, 120.0), (10.0, 50.0)], 10, seed=3) != \
        local_design((50.0, 12.0), [(5.0, 120.0), (10.0, 50.0)], 10, seed=4)
    em, phi = np.array(design).T
    assert np.all((em >= 50.0 - 17.25) & (em <= 50.0 + 17.25))
    assert np.all((phi >= 10.0) & (phi <= 12.0 + 6.0))  # clipped at the lower bound
    # One point in each tenth of each range.
    assert sorted(np.floor((em - 32.75) / 3.45).astype(int)) == list(range(10))
    assert sorted(np.floor((phi - 10.0) / 0.8).astype(int)) == list(range(10))


def test_the_local_exploration_follows_the_search_and_replays():
    problem = held_out_problem(lab_replicate=2, local_evaluations=6)
    settings = OptimizerSettings(max_evaluations=20, target_r2=0.0)
    records = []
    result = calibrate(problem, FakeSimulator(), settings, records.append)
    assert result.evaluations == 20 and len(records) == 26
    assert [r.optimizer_fields for r in records[20:]] == [{"local": k} for k in range(6)]
    best = min(records[:20], key=lambda r: r.r2)
    for record in records[20:]:
        for name, (low, high) in BOUNDS.items():
            assert abs(record.parameters[name] - best.parameters[name]) <= 0.15 * (high - low) + 1e-9
    stored = [StoredEvaluation(tuple(r.parameters.values()), r.r2, r.replicate_noise) for r in records[:23]]
    simulator, resumed = FakeSimulator(), []
    calibrate(problem, simulator, settings, resumed.append, replay=stored)
    assert len(simulator.calls) == 3 and [r.parameters for r in resumed] == [r.parameters for r in records[23:]]
    stopped = []
    result = calibrate(problem, FakeSimulator(), settings, stopped.append,
                       should_stop=lambda: "cancelled" if len(stopped) >= 22 else None)
    assert result.stop_reason == "cancelled" and len(stopped) == 22


def test_the_local_exploration_runs_as_many_points_at_once_as_the_simulator_runs():
    class EightAtOnce(ConcurrencyProbe):
        """Eight simulations at once: two σ3 × two packings is four a point, so two points a round."""

        max_parallel_simulations = 8

    problem = held_out_problem(lab_replicate=2, local_evaluations=6)
    simulator, records = EightAtOnce(), []
    calibrate(problem, simulator, OptimizerSettings(max_evaluations=10, target_r2=0.0), records.append)
    assert problem.simulations_per_point == 4 and simulator.most_at_once == 2
    assert sorted(r.optimizer_fields["local"] for r in records[10:]) == list(range(6))
