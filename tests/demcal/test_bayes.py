"""The surrogate, its posterior and the batch method, on fakes with a known answer."""


import numpy as np
import pytest
from scipy.stats import qmc

from demcal.bayes import POSTERIOR_CONVERGED, BatchBayesianCalibration, BayesianSettings
from demcal.calibration import CalibrationProblem, StoredEvaluation, calibrate
from demcal.curves import LabTest
from demcal.executor import simulation_runs
from demcal.observations import observation, outcome_curves, posterior_uncertainty
from demcal.optimizer import OptimizerSettings, Proposal
from demcal.parameters import complete_microparameters
from demcal.posterior import PosteriorSettings, sample_posterior
from demcal.presets import SAMPLE_PRESETS
from demcal.scatter_prior import scatter_prior_for
from demcal.surrogate import FeatureSpace, FeatureSurrogate, Observation
from demcal.uncertainty import EvaluatedPoint
from tests.fakes import ConcurrencyProbe, FakeSimulator, analytic_curves, lab_tests

# A linear-Gaussian problem: 4 features of 2 parameters, each with its own noise. With a flat prior whose bounds
# lie far from the truth, the exact posterior is Gaussian: mean the weighted least squares fit, covariance
# (AᵀWA)⁻¹.
A = np.array([[2.0, 1.0], [1.0, -1.0], [0.0, 0.5], [0.5, 0.5]])
OFFSET = np.array([1.0, 5.0, 0.0, 2.0])
NOISE_SD = np.array([0.3, 0.2, 0.1, 0.2])
LINEAR_BOUNDS = [(0.0, 10.0), (0.0, 10.0)]


def linear_problem(seed):
    rng = np.random.default_rng(seed)
    truth = np.array([4.0, 6.0])
    lab = A @ truth + OFFSET + NOISE_SD * rng.standard_normal(4)
    space = FeatureSpace(tuple(f"f{j}" for j in range(4)), (), (), lab, np.arange(4))
    design = qmc.scale(qmc.Sobol(2, seed=seed).random(64), [0, 0], [10, 10])
    observations = [Observation(tuple(x), A @ x + OFFSET + NOISE_SD * rng.standard_normal(4)) for x in design]
    weight = np.diag(1 / NOISE_SD**2)
    covariance = np.linalg.inv(A.T @ weight @ A)
    return space, observations, covariance @ A.T @ weight @ (lab - OFFSET), covariance


@pytest.mark.parametrize("seed", [1, 2])
def test_the_posterior_of_a_linear_gaussian_problem_is_the_exact_one(seed):
    space, observations, exact_mean, exact_covariance = linear_problem(seed)
    surrogate = FeatureSurrogate(LINEAR_BOUNDS, space, seed=0).fit(observations)
    # The noise is learned from the residuals about the trend, not given.
    assert np.allclose(surrogate.noise_variance, NOISE_SD**2, rtol=0.6)
    posterior = sample_posterior(surrogate, PosteriorSettings(seed=seed), ["a", "b"])
    exact_sd = np.sqrt(np.diag(exact_covariance))
    mean = np.array(list(posterior.mean.values()))
    sd = np.array(list(posterior.std.values()))
    assert np.all(np.abs(mean - exact_mean) < 0.35 * exact_sd)
    assert np.allclose(sd, exact_sd, rtol=0.3)
    assert posterior.birge_ratio == 1.0 and posterior.effective_sample_size > 500
    # The exact 90 % interval's ends, within 30 % of its half-width (the noise is learned from 64 points, so
    # its variance is known to about ±18 %).
    for k, name in enumerate("ab"):
        interval, half_width = posterior.intervals[name]["90"], 1.645 * exact_sd[k]
        assert abs(interval.lower - (exact_mean[k] - half_width)) < 0.3 * half_width
        assert abs(interval.upper - (exact_mean[k] + half_width)) < 0.3 * half_width
    assert all(band.covers_lab for band in posterior.bands)
    # Which lab values pin each parameter: a_jk² / σ_j² over their sum (σ_j² the learned noise), f2 (no slope in
    # a) pinning nothing of a.
    exact = A**2 / surrogate.noise_variance[:, None]
    exact /= exact.sum(axis=0)
    for k, name in enumerate("ab"):
        shown = posterior.information[name]
        assert set(shown) == {f"f{j}" for j in np.argsort(exact[:, k])[::-1][:3]}
        assert all(abs(share - exact[int(value[1:]), k]) < 0.03 for value, share in shown.items())
    assert "f2" not in posterior.information["a"]


def test_a_parameter_that_one_specimen_pins_is_named_unless_its_test_has_a_second_specimen():
    # b enters f2 alone: all that the lab tells of b is f2's one specimen.
    only_f2 = A * np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 0.0]])
    rng = np.random.default_rng(3)
    truth = np.array([4.0, 6.0])
    design = qmc.scale(qmc.Sobol(2, seed=3).random(64), [0, 0], [10, 10])
    observations = [Observation(tuple(x), only_f2 @ x + OFFSET + NOISE_SD * rng.standard_normal(4)) for x in design]
    lab = only_f2 @ truth + OFFSET
    one = FeatureSpace(tuple(f"f{j}: value" for j in range(4)), (), (), lab, np.arange(4))
    posterior = sample_posterior(FeatureSurrogate(LINEAR_BOUNDS, one, seed=0).fit(observations),
                                 PosteriorSettings(seed=1), ["a", "b"])
    assert posterior.single_specimens["b"][0] == "f2" and posterior.single_specimens["b"][1] > 0.99
    assert "a" not in posterior.single_specimens  # f0, f1 and f3 share it
    # Two specimens of f2: each carries half, and the test has a second one.
    two = FeatureSpace(one.names, (), (), np.append(lab, lab[2]), np.array([0, 1, 2, 3, 2]),
                       lab_specimen=np.arange(5))
    posterior = sample_posterior(FeatureSurrogate(LINEAR_BOUNDS, two, seed=0).fit(observations),
                                 PosteriorSettings(seed=1), ["a", "b"])
    assert posterior.single_specimens == {}


def test_a_model_that_cannot_match_the_lab_widens_its_posterior_instead_of_narrowing_it():
    space, observations, _, _ = linear_problem(1)
    # The lab's first feature 30 noise widths off any θ that fits the others: a model discrepancy.
    shifted = FeatureSpace(space.names, (), (), space.lab_values + np.array([9.0, 0, 0, 0]), space.lab_feature)
    honest = sample_posterior(FeatureSurrogate(LINEAR_BOUNDS, space, seed=0).fit(observations))
    wrong = sample_posterior(FeatureSurrogate(LINEAR_BOUNDS, shifted, seed=0).fit(observations))
    assert wrong.birge_ratio > 10
    assert wrong.std["x0"] > 2 * honest.std["x0"]


TRUTH = complete_microparameters({})
BOUNDS = {"em_gpa": (5.0, 120.0), "phi_b_deg": (10.0, 50.0), "t_mpa": (1.0, 15.0)}


def fake_problem(**kwargs):
    return CalibrationProblem(lab_tests(TRUTH), BOUNDS, **kwargs)


def test_a_round_of_q_points_is_simulated_at_once_and_the_search_finds_the_truth():
    simulator, records = ConcurrencyProbe(), []
    settings = OptimizerSettings(method="bayesian", max_evaluations=40, target_r2=0.0,
                                 method_settings=BayesianSettings(batch_size=4))
    result = calibrate(fake_problem(), simulator, settings, records.append)
    assert simulator.most_at_once == 4
    assert result.stop_reason == POSTERIOR_CONVERGED and result.evaluations % 4 == 0
    rounds = sorted({r.optimizer_fields["round"] for r in records})
    assert rounds == list(range(result.evaluations // 4))
    for name, value in zip(BOUNDS, result.best_x, strict=True):
        assert value == pytest.approx(TRUTH[name], rel=0.02)


def test_a_resumed_round_fills_its_gaps_and_ends_as_an_uninterrupted_run():
    settings = OptimizerSettings(method="bayesian", max_evaluations=24, target_r2=0.0,
                                 method_settings=BayesianSettings(batch_size=4, posterior_tolerance=0.0))
    full, accepted = [], []
    uninterrupted = calibrate(fake_problem(), FakeSimulator(), settings, full.append, accepted.append)
    full.sort(key=lambda r: r.index)
    # Killed mid-round: of round 3 (evaluations 12–15) only 12 and 14 were stored.
    kept = [r for r in full if r.index < 12 or r.index in (12, 14)]
    stored = [StoredEvaluation(tuple(r.parameters.values()), r.r2, None, None, r.index, *outcome_curves(r.outcomes))
              for r in kept]
    simulator, resumed_records, resumed_accepted = FakeSimulator(), [], []
    resumed = calibrate(fake_problem(), simulator, settings, resumed_records.append, resumed_accepted.append,
                        replay=stored)
    assert sorted(r.index for r in resumed_records) == [13, 15, *range(16, 24)]
    by_index = {r.index: r.parameters for r in full}
    assert all(r.parameters == by_index[r.index] for r in resumed_records)
    assert resumed == uninterrupted and resumed_accepted == accepted


def test_failed_simulations_are_a_region_to_avoid_and_the_search_goes_on():
    # Every simulation with a bond tensile strength above 12 MPa fails (4/14 of the bounds).
    simulator, records = FakeSimulator(fail_when=lambda m: "boom" if m["t_mpa"] > 12.0 else None), []
    settings = OptimizerSettings(method="bayesian", max_evaluations=32, target_r2=0.0,
                                 method_settings=BayesianSettings(batch_size=4))
    result = calibrate(fake_problem(max_consecutive_failures=100), simulator, settings, records.append)
    failed = [r for r in records if r.failure]
    assert failed and result.best_r2 < 1e-3
    design = [r for r in records if r.optimizer_fields["round"] < 2]
    later = [r for r in records if r.optimizer_fields["round"] >= 2]
    # After the design, the posterior (its failure estimate included) keeps the search out of the region.
    assert sum(r.failure is not None for r in later) <= sum(r.failure is not None for r in design)


def test_the_surrogate_posterior_of_a_calibration_covers_the_truth_narrowly():
    records = []
    settings = OptimizerSettings(method="bayesian", max_evaluations=40, target_r2=0.0,
                                 method_settings=BayesianSettings(batch_size=4))
    calibrate(fake_problem(), FakeSimulator(), settings, records.append)
    observations = [Observation(tuple(r.parameters.values()),
                                *FeatureSpace.of(lab_tests(TRUTH)).simulated(*outcome_curves(r.outcomes)))
                    for r in records]
    points = [EvaluatedPoint(r.index, r.parameters, r.r2) for r in records]
    uncertainty = posterior_uncertainty(lab_tests(TRUTH), [], BOUNDS, observations, points, replicates=1)
    assert uncertainty.method == "surrogate posterior" and uncertainty.reason is None
    for name, interval in uncertainty.intervals.items():
        assert interval.lower <= TRUTH[name] <= interval.upper
        assert interval.share_of_bounds < 0.1
    assert set(uncertainty.posterior["intervals"]["em_gpa"]) == {"50", "90", "95"}


def test_the_method_refuses_to_run_without_the_lab_features():
    with pytest.raises(ValueError, match="features"):
        BatchBayesianCalibration(list(BOUNDS.values()), OptimizerSettings(method="bayesian"))


def test_each_scatter_point_runs_on_packings_of_its_own_and_a_sample_of_more_replicates_runs_its_own():
    own = BayesianSettings(scatter_points=3, scatter_packings=4)
    assert [own.scatter_packings_of(k) for k in range(4)] == [(0, 1, 2, 3), (0, 4, 5, 6), (0, 7, 8, 9), ()]
    assert simulation_runs([1.0], (0, 4), ["brazilian"]) == [(1.0, 0), (1.0, 4), ("brazilian", 0), ("brazilian", 4)]
    point = Proposal(0, (1.0,), packings=(0, 4, 5))
    assert point.packings_of(1) == (0, 4, 5) and point.packings_of(3) == 3 and Proposal(1, (1.0,)).packings_of(2) == 2


def test_the_round_is_sized_by_the_executor_unless_given():
    assert BayesianSettings().sized_for(8, 3).batch_size == 2
    assert BayesianSettings().sized_for(2, 3).batch_size == 1
    assert BayesianSettings(batch_size=5).sized_for(8, 3).batch_size == 5
    assert BayesianSettings(batch_size=4).design_size(3) == 8  # 2·D + 2, in whole rounds
    assert BayesianSettings(batch_size=3, initial_points=4).design_size(3) == 6


def test_one_free_parameter_has_a_posterior_too():
    """The proposal's draws of one parameter come back flat from scipy: they must still be read as points."""
    records = []
    problem = CalibrationProblem(lab_tests(TRUTH), {"em_gpa": (5.0, 120.0)})
    settings = OptimizerSettings(method="bayesian", max_evaluations=12, target_r2=0.0,
                                 method_settings=BayesianSettings(batch_size=4))
    calibrate(problem, FakeSimulator(), settings, records.append)
    observations = [Observation(tuple(r.parameters.values()),
                                *FeatureSpace.of(lab_tests(TRUTH)).simulated(*outcome_curves(r.outcomes)))
                    for r in records]
    uncertainty = posterior_uncertainty(lab_tests(TRUTH), [], {"em_gpa": (5.0, 120.0)}, observations,
                                        [EvaluatedPoint(r.index, r.parameters, r.r2) for r in records], 1)
    interval = uncertainty.intervals["em_gpa"]
    assert interval.lower <= TRUTH["em_gpa"] <= interval.upper and interval.share_of_bounds < 0.1
    # With the sample's packing scatter scaled from another size (medium's, from small's), the answer says so.
    scaled = scatter_prior_for(SAMPLE_PRESETS["medium"])
    warned = posterior_uncertainty(lab_tests(TRUTH), [], {"em_gpa": (5.0, 120.0)}, observations,
                                   [EvaluatedPoint(r.index, r.parameters, r.r2) for r in records], 1,
                                   scatter_prior=scaled).warnings
    assert not any("measured on" in w for w in uncertainty.warnings)
    assert any("measured on the 15 × 30 mm prism and scaled to this sample's spheres" in w for w in warned)


def held_out_calibration(scatter_points):
    """The fake's lab tests made on packing 4 (2 % stiffer than packing 0, which the model runs on; its packings
    scatter by 1 %): the same curves on another specimen."""
    lab = [LabTest(p, analytic_curves(TRUTH, p, replicate=4)) for p in (1.0, 5.0)]
    problem = CalibrationProblem(lab, BOUNDS)
    settings = OptimizerSettings(method="bayesian", max_evaluations=32, target_r2=0.0, method_settings=BayesianSettings(
        batch_size=4, scatter_points=scatter_points, posterior_tolerance=0.0))
    records = []
    calibrate(problem, FakeSimulator(), settings, records.append)
    space = FeatureSpace.of(lab)
    seen = [observation(space, tuple(r.parameters.values()), False, *outcome_curves(r.outcomes)) for r in records]
    points = [EvaluatedPoint(r.index, r.parameters, r.r2) for r in records]
    return records, posterior_uncertainty(lab, [], BOUNDS, seen, points, replicates=1)


def test_the_design_measures_the_packing_scatter_and_the_interval_covers_a_held_out_specimen():
    records, measured = held_out_calibration(scatter_points=2)
    # The design's first two points ran on 3 packings, the rest on the sample's one.
    ordered = sorted(records, key=lambda r: r.index)
    assert [r.replicates for r in ordered][:3] == [3, 3, 1]
    # Each on packings of its own besides the sample's: two scatter points on the same 3 packings would measure
    # those 3 packings' differences twice (the scatter points of the 9 tiny problems of docs/benchmarks.md did).
    assert [sorted({o.replicate for o in r.outcomes}) for r in ordered[:3]] == [[0, 1, 2], [0, 3, 4], [0]]
    em = measured.posterior["intervals"]["em_gpa"]["90"]
    assert em["lower"] <= TRUTH["em_gpa"] <= em["upper"] and em["share_of_bounds"] < 0.1
    assert not any("sample.replicates" in w for w in measured.warnings)
    # Without it the noise is the trend's residuals alone, and only the Birge ratio's inflation (the misfit
    # read as noise after the fact) keeps the interval from shrinking around packing 0's own answer.
    _, blind = held_out_calibration(scatter_points=0)
    assert blind.posterior["birge_ratio"] > 3 * measured.posterior["birge_ratio"]
    assert any("sample.replicates" in w for w in blind.warnings)


def test_the_packing_scatter_is_pooled_relative_to_the_lab_and_correlated_between_features():
    """Two points on 3 packings whose every feature moves by the same share: the surrogate's scatter is that share
    of the lab's values, and the features are correlated; the noise of a lab value is the scatter of its specimen
    plus the model packing's bias (M = 1: twice the variance)."""
    space = FeatureSpace(("f0", "f1", "f2"), (), (), np.array([100.0, 10.0, 50.0]), np.arange(3))
    rng = np.random.default_rng(0)
    observations = []
    for k, x in enumerate(qmc.Sobol(2, seed=1).random(16) * 10):
        base = np.array([50.0 + 5 * x[0], 5.0 + x[1], 20.0 + 3 * x[0] + 2 * x[1]])
        if k < 2:  # on 3 packings: −3 %, 0, +3 % of every feature, together
            packings = base * np.array([[0.97], [1.0], [1.03]])
            observations.append(Observation(tuple(x), packings.mean(axis=0), packings.var(axis=0, ddof=1), 3,
                                            packings))
        else:
            observations.append(Observation(tuple(x), base * (1 + 0.001 * rng.standard_normal(3))))
    surrogate = FeatureSurrogate(LINEAR_BOUNDS, space, seed=0).fit(observations)
    assert np.allclose(surrogate.replicate_variance, (0.03 * space.lab_values) ** 2, rtol=1e-6)
    assert surrogate.model_packings == 1
    assert np.allclose(surrogate.noise_variance, 2 * (0.03 * space.lab_values) ** 2, rtol=1e-6)
    # As one as a few packings can show: every direction keeps a tenth of the scatter (MIN_CORRELATION_EIGENVALUE).
    assert np.all(surrogate.packing_correlation > 0.9)
    from demcal.posterior import PosteriorDensity

    covariance = PosteriorDensity(surrogate).noise_covariance
    # Each lab value its own specimen: the values share only the model's packing (1/M of the scatter).
    assert np.allclose(np.diag(covariance), surrogate.noise_variance)
    assert covariance[0, 1] == pytest.approx(0.03**2 * 100 * 10 * surrogate.packing_correlation[0, 1], rel=1e-6)
