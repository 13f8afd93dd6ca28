"""The two-fidelity surrogate on an analytic problem whose expensive model is a scaled, tilted cheap one."""

import numpy as np
from scipy.stats import qmc

from demcal.multifidelity import TwoFidelitySurrogate
from demcal.posterior import sample_posterior
from demcal.surrogate import FeatureSpace, FeatureSurrogate, Observation

BOUNDS = [(0.0, 10.0), (0.0, 10.0)]
TRUTH = np.array([3.0, 7.0])


def cheap(x: np.ndarray) -> np.ndarray:
    return np.array([10 + 3 * x[0] + 0.2 * x[1] ** 2, 5 + x[0] * x[1] / 5, 2 + np.sin(x[0] / 3) + x[1] / 4])


def expensive(x: np.ndarray) -> np.ndarray:
    """A size effect: 30 % stronger, and more so along x0."""
    return 1.3 * cheap(x) + 0.5 + 0.1 * x[0]


def observations(model, count: int, seed: int) -> list[Observation]:
    design = qmc.scale(qmc.Sobol(2, seed=seed).random(count), [0, 0], [10, 10])
    return [Observation(tuple(x), model(x)) for x in design]


SPACE = FeatureSpace(("f0", "f1", "f2"), (), (), expensive(TRUTH), np.arange(3))


def test_a_few_expensive_runs_correct_many_cheap_ones_better_than_they_model_alone():
    low, high = observations(cheap, 32, seed=1), observations(expensive, 8, seed=2)
    two = TwoFidelitySurrogate(BOUNDS, SPACE, seed=0).fit(low, high)
    alone = FeatureSurrogate(BOUNDS, SPACE, seed=0, min_points=3).fit(high)
    test = qmc.scale(qmc.Sobol(2, seed=3).random(64), [0, 0], [10, 10])
    exact = np.array([expensive(x) for x in test])
    two_error = np.sqrt(np.mean((two.predict(test)[0] - exact) ** 2, axis=0))
    alone_error = np.sqrt(np.mean((alone.predict(test)[0] - exact) ** 2, axis=0))
    assert two.modelled == [0, 1, 2]
    assert np.all(two_error < 0.3 * alone_error), (two_error, alone_error)
    assert np.all(np.abs(two.scale - 1.3) < 0.3), two.scale


def test_its_posterior_finds_the_expensive_models_truth_where_the_cheap_one_alone_misses_it():
    low, high = observations(cheap, 32, seed=1), observations(expensive, 8, seed=2)
    two = sample_posterior(TwoFidelitySurrogate(BOUNDS, SPACE, seed=0).fit(low, high), names=["x0", "x1"])
    cheap_only = sample_posterior(FeatureSurrogate(BOUNDS, SPACE, seed=0).fit(low), names=["x0", "x1"])
    for name, value in zip(["x0", "x1"], TRUTH, strict=True):
        interval = two.intervals[name]["95"]
        assert interval.lower <= value <= interval.upper and interval.share_of_bounds < 0.5, (name, interval)
    # The cheap model alone has the wrong strength: its best point is far from the truth.
    assert np.linalg.norm(np.array(cheap_only.maximum) - TRUTH) > 3 * np.linalg.norm(np.array(two.maximum) - TRUTH)


def test_too_few_expensive_runs_model_nothing_and_failures_count_from_either_fidelity():
    low, high = observations(cheap, 16, seed=1), observations(expensive, 2, seed=2)
    failed = Observation((9.5, 9.5), None)
    two = TwoFidelitySurrogate(BOUNDS, SPACE, seed=0).fit(low, [*high, failed])
    assert two.modelled == []
    assert sample_posterior(two) is None
    assert two.failure_probability(np.array([[9.5, 9.5]]))[0] > 0.4
    assert two.failure_probability(np.array([[0.5, 0.5]]))[0] < 0.05


def test_the_noise_is_the_samples_packing_scatter_not_a_share_of_the_residuals():
    # Three of the expensive runs simulated 3 packings each, each feature 5 % apart between them: the discrepancy
    # (residuals near 0) must carry that scatter as the sample's, 5 % of the lab's value, as one fidelity does.
    rng = np.random.default_rng(4)
    low, high = observations(cheap, 32, seed=1), observations(expensive, 8, seed=2)
    for k in range(3):
        specimens = high[k].features * (1 + 0.05 * rng.standard_normal((3, 3)))
        high[k] = Observation(high[k].x, specimens.mean(axis=0), specimens.var(axis=0, ddof=1), 3, specimens)
    two = TwoFidelitySurrogate(BOUNDS, SPACE, seed=0).fit(low, high)
    alone = FeatureSurrogate(BOUNDS, SPACE, seed=0, min_points=3).fit(high)
    np.testing.assert_allclose(two.replicate_variance, alone.replicate_variance)
    relative_sd = np.sqrt(two.replicate_variance) / expensive(TRUTH)
    assert np.all((relative_sd > 0.02) & (relative_sd < 0.1)), relative_sd
