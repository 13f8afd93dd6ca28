import numpy as np
import pytest

from demcal.annealing import AnnealingSettings, anneal

BOUNDS = [(-5.0, 5.0), (0.0, 10.0)]
TARGET = np.array([1.3, 7.2])


def sphere(proposal):
    return float(np.sum((np.array(proposal.x) - TARGET) ** 2))


def test_finds_the_minimum_of_a_bowl_and_says_it_converged():
    result = anneal(sphere, BOUNDS, AnnealingSettings(target_objective=1e-3, max_evaluations=5000, seed=7))
    assert result.stop_reason == "converged"
    assert result.best_objective <= 1e-3
    assert np.allclose(result.best_x, TARGET, atol=0.05)


def test_same_seed_same_search_and_every_visit_within_bounds():
    visits_by_run = []
    for _ in range(2):
        visits = []
        anneal(lambda p: visits.append(p.x) or sphere(p), BOUNDS, AnnealingSettings(max_evaluations=200, seed=3))
        visits_by_run.append(visits)
    assert visits_by_run[0] == visits_by_run[1]
    points = np.array(visits_by_run[0])
    assert np.all(points[:, 0] >= -5.0) and np.all(points[:, 0] <= 5.0)
    assert np.all(points[:, 1] >= 0.0) and np.all(points[:, 1] <= 10.0)


def test_chains_have_2d_steps_and_temperature_follows_the_schedule():
    proposals = []
    anneal(lambda p: proposals.append(p) or sphere(p), BOUNDS,
           AnnealingSettings(max_chains=3, target_objective=0.0, initial_temperature=10.0))
    assert [p.chain for p in proposals] == [0] + [1] * 4 + [2] * 4 + [3] * 4
    qv = 2.2
    expected_t2 = 10.0 * (2 ** (qv - 1) - 1) / (3 ** (qv - 1) - 1)
    assert proposals[5].temperature == pytest.approx(expected_t2)
    assert proposals[1].temperature == pytest.approx(10.0)


def test_start_is_evaluated_first_and_accepted_and_downhill_moves_are_always_accepted():
    values, accepted = [], []

    def objective(p):
        values.append(sphere(p))
        return values[-1]

    anneal(objective, BOUNDS, AnnealingSettings(max_evaluations=60, seed=11, target_objective=0.0),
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
    result = anneal(lambda p: calls.append(p) or sphere(p), BOUNDS, AnnealingSettings(seed=1),
                    should_stop=lambda: "cancelled" if len(calls) >= 5 else None)
    assert result.stop_reason == "cancelled" and result.evaluations == 5 == len(calls)


def test_evaluation_limit():
    result = anneal(sphere, BOUNDS, AnnealingSettings(max_evaluations=17, target_objective=0.0))
    assert (result.stop_reason, result.evaluations) == ("max_evaluations", 17)
