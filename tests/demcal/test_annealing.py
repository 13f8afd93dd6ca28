import numpy as np
import pytest
from scipy.optimize._dual_annealing import EnergyState, StrategyChain, VisitingDistribution
from scipy.stats import ks_2samp

from demcal.annealing import (
    AnnealingSettings,
    GeneralizedSimulatedAnnealing,
    TsallisVisiting,
    acceptance_probability,
    anneal,
    schedule_temperature,
)
from demcal.optimizer import OptimizerSettings

BOUNDS = [(-5.0, 5.0), (0.0, 10.0)]
TARGET = np.array([1.3, 7.2])


def sphere(proposal):
    return float(np.sum((np.array(proposal.x) - TARGET) ** 2))


def test_finds_the_minimum_of_a_bowl_and_says_it_converged():
    result = anneal(sphere, BOUNDS, OptimizerSettings(target_r2=1e-3, max_evaluations=5000, seed=7))
    assert result.stop_reason == "converged"
    assert result.best_r2 <= 1e-3
    assert np.allclose(result.best_x, TARGET, atol=0.05)


def test_same_seed_same_search_and_every_visit_within_bounds():
    visits_by_run = []
    for _ in range(2):
        visits = []
        anneal(lambda p, visits=visits: visits.append(p.x) or sphere(p), BOUNDS,
               OptimizerSettings(max_evaluations=200, seed=3))
        visits_by_run.append(visits)
    assert visits_by_run[0] == visits_by_run[1]
    points = np.array(visits_by_run[0])
    assert np.all(points[:, 0] >= -5.0) and np.all(points[:, 0] <= 5.0)
    assert np.all(points[:, 1] >= 0.0) and np.all(points[:, 1] <= 10.0)


def test_chains_have_2d_steps_and_temperature_follows_the_schedule():
    proposals = []
    anneal(lambda p: proposals.append(p) or sphere(p), BOUNDS,
           OptimizerSettings(target_r2=0.0, method_settings=AnnealingSettings(max_chains=3, initial_temperature=10.0)))
    assert [p.fields["chain"] for p in proposals] == [0] + [1] * 4 + [2] * 4 + [3] * 4
    qv = 2.2
    expected_t2 = 10.0 * (2 ** (qv - 1) - 1) / (3 ** (qv - 1) - 1)
    assert proposals[5].fields["temperature"] == pytest.approx(expected_t2)
    assert proposals[1].fields["temperature"] == pytest.approx(10.0)


def test_start_is_evaluated_first_and_accepted_and_downhill_moves_are_always_accepted():
    values, accepted = [], []

    def objective(p):
        values.append(sphere(p))
        return values[-1]

    anneal(objective, BOUNDS, OptimizerSettings(max_evaluations=60, seed=11, target_r2=0.0),
           start=[0.0, 0.0], on_accept=accepted.append)
    assert accepted[0].evaluation_index == 0 and accepted[0].x == (0.0, 0.0)
    current = values[0]
    accepted_indices = {a.evaluation_index for a in accepted}
    for i, value in enumerate(values[1:], start=1):
        if value < current:
            assert i in accepted_indices
        if i in accepted_indices:
            current = value


def test_should_stop_ends_the_search_between_evaluations():
    calls = []
    result = anneal(lambda p: calls.append(p) or sphere(p), BOUNDS, OptimizerSettings(seed=1),
                    should_stop=lambda: "cancelled" if len(calls) >= 5 else None)
    assert result.stop_reason == "cancelled" and result.evaluations == 5 == len(calls)


def test_evaluation_limit():
    result = anneal(sphere, BOUNDS, OptimizerSettings(max_evaluations=17, target_r2=0.0))
    assert (result.stop_reason, result.evaluations) == ("max_evaluations", 17)


# ------------------------------------------------------------- against scipy's dual_annealing

@pytest.mark.parametrize("visiting_q", [1.5, 2.2, 2.62])
@pytest.mark.parametrize("temperature", [0.05, 1.0, 10.0, 500.0])
def test_visiting_steps_follow_scipys_visiting_distribution(visiting_q, temperature):
    scipy_visits = VisitingDistribution(np.zeros(1), np.ones(1), visiting_q, np.random.default_rng(1))
    theirs = np.concatenate([scipy_visits.visit_fn(temperature, 1) for _ in range(20_000)])
    ours = TsallisVisiting(visiting_q, np.random.default_rng(2)).steps(temperature, 20_000)
    assert ks_2samp(theirs, ours).pvalue > 1e-3


def test_the_legacy_student_t_is_not_scipys_distribution_and_is_kept_only_to_replay():
    scipy_visits = VisitingDistribution(np.zeros(1), np.ones(1), 2.2, np.random.default_rng(1))
    theirs = np.concatenate([scipy_visits.visit_fn(1.0, 1) for _ in range(20_000)])
    legacy = TsallisVisiting(2.2, np.random.default_rng(2), legacy_student_t=True).steps(1.0, 20_000)
    assert ks_2samp(theirs, legacy).pvalue < 1e-6
    assert np.median(np.abs(theirs)) / np.median(np.abs(legacy)) == pytest.approx(1.23, abs=0.03)


@pytest.mark.parametrize("visiting_q", [1.5, 2.2, 2.62])
def test_the_schedule_is_scipys(visiting_q):
    # scipy: T = T0·(2^(qv−1) − 1)/((i + 2)^(qv−1) − 1) for its chain i = 0, 1, …; demcal's chain t = i + 1.
    for i in range(50):
        scipy_temperature = 7.0 * (np.exp((visiting_q - 1) * np.log(2.0)) - 1.0) / (
            np.exp((visiting_q - 1) * np.log(i + 2.0)) - 1.0)
        assert schedule_temperature(7.0, visiting_q, i + 1) == pytest.approx(scipy_temperature, rel=1e-12)


def test_the_acceptance_rule_is_scipys():
    """scipy's StrategyChain.accept_reject with a known uniform draw against demcal's probability."""

    class Draw:
        def __init__(self, value):
            self.value = value

        def uniform(self, *args, **kwargs):
            return self.value

    energy = EnergyState(np.zeros(2), np.ones(2), None)
    for qa in (-5.0, -1.0, 0.5):
        for delta, temperature in ((0.01, 0.5), (0.08, 0.5), (0.2, 0.1), (1.0, 10.0)):
            probability = acceptance_probability(delta, temperature, qa)
            for draw in (0.0, probability * 0.999, probability * 1.001 + 1e-12, 0.999):
                energy.current_energy, energy.current_location = 1.0, np.zeros(2)
                chain = StrategyChain(qa, None, None, None, Draw(draw), energy)
                chain.temperature_step = temperature
                chain.accept_reject(1, 1.0 + delta, np.ones(2))
                scipy_accepted = energy.current_energy == 1.0 + delta
                assert scipy_accepted == (draw <= probability), (qa, delta, temperature, draw)
    # Δf ≥ T_A/(1 − qa): rejected with certainty, which the rejection bound of early stopping relies on.
    assert acceptance_probability(0.5 / 6.0, 0.5, -5.0) == 0.0


def test_a_restart_resets_the_schedule_as_scipy_does():
    settings = OptimizerSettings(target_r2=-1.0, seed=5, max_evaluations=10_000, method_settings=AnnealingSettings(
        max_chains=12, restart_temperature_ratio=0.3, initial_temperature=10.0))
    proposals = []
    anneal(lambda p: proposals.append(p) or sphere(p), BOUNDS, settings)
    temperatures = {}
    for p in proposals:
        temperatures.setdefault(p.fields["chain"], []).append(p.fields["temperature"])
    # T(t)/T0 falls below 0.3 at t = 4 (0.28): chain 4 restarts at T0, chain 5 is the schedule's second step, …
    assert [temperatures[c][-1] for c in range(1, 8)] == pytest.approx(
        [schedule_temperature(10.0, 2.2, t) for t in (1, 2, 3, 1, 2, 3, 1)])
    assert len(temperatures[4]) == 1 + 4  # the restart point, then the chain's 2·D steps
    assert min(p.fields["temperature"] for p in proposals) >= 0.3 * 10.0


def test_a_candidate_at_or_above_the_rejection_bound_is_rejected():
    optimizer = GeneralizedSimulatedAnnealing(BOUNDS, OptimizerSettings(seed=3, target_r2=-1.0), [0.0, 0.0])
    start = optimizer.ask()
    assert optimizer.rejection_bound(start) is None  # the start is accepted whatever it scores
    optimizer.tell(start, 1.0)
    for _ in range(20):
        candidate = optimizer.ask()
        bound = optimizer.rejection_bound(candidate)
        assert bound == pytest.approx(1.0 + optimizer._acceptance_temperature / 6.0)
        assert optimizer.tell(candidate, bound) is None


def test_the_whole_search_matches_scipys_dual_annealing_in_distribution():
    """Same settings, many seeds: the best found after 200 evaluations is distributed alike."""
    def bumpy(x):
        return float(np.sum((np.asarray(x) - TARGET) ** 2) + 2.0 * np.sum(np.sin(3.0 * np.asarray(x)) ** 2))

    from scipy.optimize import dual_annealing

    ours, theirs = [], []
    for seed in range(40):
        ours.append(anneal(lambda p: bumpy(p.x), BOUNDS, OptimizerSettings(
            seed=seed, max_evaluations=200, target_r2=-1.0,
            method_settings=AnnealingSettings(visiting_q=2.62, initial_temperature=5230.0))
        ).best_r2)
        theirs.append(dual_annealing(bumpy, BOUNDS, maxfun=200, no_local_search=True, rng=1000 + seed).fun)
    assert ks_2samp(ours, theirs).pvalue > 1e-3
