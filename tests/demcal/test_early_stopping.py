"""The lower bound of R2 from partial curves, and calibrations that stop evaluations early."""

import json
from pathlib import Path

import numpy as np
import pytest

from demcal.annealing import AnnealingSettings, GeneralizedSimulatedAnnealing, acceptance_probability
from demcal.calibration import CalibrationProblem, SimulationOutcome, StoredEvaluation, calibrate
from demcal.curves import LabTest, TriaxialCurves
from demcal.early_stopping import r2_curve_lower_bound, r2_lower_bound, score_lower_bound
from demcal.labtests import BrazilianTest
from demcal.objective import ObjectiveSettings, r2_curve, score_test
from demcal.optimizer import OptimizerSettings
from demcal.parameters import complete_microparameters
from tests.fakes import FakeSimulator, lab_tests

DATA = Path(__file__).resolve().parents[2] / "docs" / "data"


def real_yade_curves() -> list[TriaxialCurves]:
    """Six curves Yade made (tiny and small presets, three σ3 each), kept by the Table 3.2 benchmark."""
    curves = []
    for name in ("table32_tiny.json", "table32_small.json"):
        for test in json.loads((DATA / name).read_text())["tests"]:
            c = test["curves"]
            curves.append(TriaxialCurves.from_lists(c["axial_strain"], c["deviatoric_stress_mpa"],
                                                    c["volumetric_strain"]))
    return curves


def random_curve(rng, points, end):
    x = np.sort(rng.uniform(0.0, end, points - 1))
    x = np.concatenate([[0.0], x])
    if np.any(np.diff(x) <= 0):
        x = np.linspace(0.0, end, points)
    return x, rng.normal(size=points).cumsum() + rng.uniform(-3, 3)


def prefixes(x, y):
    for k in range(1, len(x) + 1):
        yield x[:k], y[:k]


@pytest.mark.parametrize("seed", range(60))
def test_the_bound_is_never_above_the_final_r2_of_random_curves(seed):
    rng = np.random.default_rng(seed)
    lab_x, lab_y = random_curve(rng, int(rng.integers(3, 40)), rng.uniform(0.5, 2.0))
    sim_x, sim_y = random_curve(rng, int(rng.integers(3, 80)), rng.uniform(0.3, 2.5))
    end_at = np.inf if seed % 3 else float(rng.uniform(0.2, 1.0))
    if not min(lab_x[-1], sim_x[-1], end_at) > 0:
        pytest.skip("no common range")
    final = r2_curve(lab_x, lab_y, sim_x, sim_y, end_at)
    for partial_x, partial_y in prefixes(sim_x, sim_y):
        assert r2_curve_lower_bound(lab_x, lab_y, partial_x, partial_y, end_at) <= final


@pytest.mark.slow  # about 32 CPU s each: the bound at every prefix of six Yade curves of 344-962 points
@pytest.mark.parametrize("variant", [None, 0.8])
def test_the_bound_is_never_above_the_final_score_of_real_yade_curves_and_closes_in_on_it(variant):
    curves, settings = real_yade_curves(), ObjectiveSettings(pre_peak_fraction=variant)
    near_the_end = []
    for i, lab in enumerate(curves):
        for j, simulated in enumerate(curves):
            if i == j:
                continue
            final = score_test(lab, simulated, 5.0, settings).r2
            bounds = [score_lower_bound(lab, TriaxialCurves(x, simulated.deviatoric_stress_mpa[:len(x)],
                                                                 simulated.volumetric_strain[:len(x)]), settings)
                      for x, _ in prefixes(simulated.axial_strain, simulated.axial_strain)]
            assert max(bounds) <= final
            assert bounds == sorted(bounds) or max(np.diff(bounds)) > 0  # it does grow as the curve comes in
            near_the_end.append(bounds[-1] / final)
    # Not vacuous: once the whole curve is in, the bound is the score but for the resampling allowance.
    assert np.median(near_the_end) > 0.9


def test_r2_is_not_monotone_in_the_curves_length_but_the_bound_holds():
    # A simulated curve that misses the lab's early and matches it later: R2 over a longer range is smaller.
    lab_x = np.linspace(0.0, 1.0, 21)
    lab_y = lab_x.copy()
    sim_y = np.where(lab_x < 0.3, 0.0, lab_x)
    r2_short = r2_curve(lab_x, lab_y, lab_x[:8], sim_y[:8])
    r2_long = r2_curve(lab_x, lab_y, lab_x, sim_y)
    assert r2_long < r2_short
    for k in range(2, 22):
        assert r2_curve_lower_bound(lab_x, lab_y, lab_x[:k], sim_y[:k]) <= r2_long


def test_the_objectives_bound_weighs_tests_as_the_objective_does_and_counts_unfinished_ones_zero():
    truth, other = complete_microparameters({}), complete_microparameters({"em_gpa": 80.0})
    labs = lab_tests(truth, (1.0, 5.0))
    simulated = lab_tests(other, (1.0, 5.0))
    finished = SimulationOutcome(1.0, simulated[0].curves)
    partial = SimulationOutcome(5.0, TriaxialCurves(*(a[:30] for a in (
        simulated[1].curves.axial_strain, simulated[1].curves.deviatoric_stress_mpa,
        simulated[1].curves.volumetric_strain))), stopped_early=True)
    exact_first = score_test(labs[0].curves, simulated[0].curves, 1.0).r2
    bound_second = score_lower_bound(labs[1].curves, partial.curves)
    assert 0 < bound_second <= score_test(labs[1].curves, simulated[1].curves, 5.0).r2
    assert r2_lower_bound(labs, [], [finished, partial]) == pytest.approx((exact_first + bound_second) / 2)
    assert r2_lower_bound(labs, [], [finished]) == pytest.approx(exact_first / 2)
    disc = SimulationOutcome(0.0, None, simulation="brazilian", stopped_early=True)
    lab_disc = BrazilianTest(5.0)
    # A Brazilian strength weighs 0.5 and counts 0 until its disc is done.
    assert r2_lower_bound(labs, [lab_disc], [finished, partial, disc]) == \
        pytest.approx((exact_first + bound_second) / 2.5)
    done = SimulationOutcome(0.0, BrazilianTest(6.0), simulation="brazilian")
    assert r2_lower_bound(labs, [lab_disc], [finished, partial, done]) == \
        pytest.approx((exact_first + bound_second + 0.5 * 0.04) / 2.5)


def test_gsas_rejection_bound_is_a_tight_value_it_certainly_rejects():
    bounds = [(0.0, 1.0), (0.0, 1.0)]
    optimizer = GeneralizedSimulatedAnnealing(bounds, OptimizerSettings(target_r2=-1.0))
    start = optimizer.ask()
    assert optimizer.rejection_bound(start) is None  # the start point is accepted whatever it scores
    optimizer.tell(start, 0.6)
    values = iter([0.5, 0.7, 0.9, 0.3, 0.6, 0.8, 0.55, 0.65] * 20)
    checked = 0
    while checked < 40:
        proposal = optimizer.ask()
        bound = optimizer.rejection_bound(proposal)
        if bound is not None:
            current, temperature = optimizer._current_value, optimizer._acceptance_temperature
            assert bound >= optimizer.best_r2
            assert acceptance_probability(bound - current, temperature, -5.0) == 0.0
            # And tight: a value a hair below it may still be accepted.
            assert acceptance_probability(bound - 1e-9 * abs(bound) - current, temperature, -5.0) > 0.0
            checked += 1
        optimizer.tell(proposal, next(values))


def settings(early_stopping, seed=7, evaluations=120):
    return OptimizerSettings(seed=seed, max_evaluations=evaluations, target_r2=0.0, early_stopping=early_stopping,
                             method_settings=AnnealingSettings(initial_temperature=1.0))


@pytest.mark.parametrize("seed", [7, 8, 9])
def test_early_stopping_changes_nothing_but_the_cost(seed):
    bounds = {"em_gpa": (5.0, 120.0), "phi_b_deg": (10.0, 50.0), "t_mpa": (1.0, 15.0)}
    problem = CalibrationProblem(lab_tests(complete_microparameters({})), bounds)
    runs = {}
    for early_stopping in (False, True):
        records, accepted = [], []
        result = calibrate(problem, FakeSimulator(), settings(early_stopping, seed), records.append, accepted.append)
        runs[early_stopping] = records, accepted, result
    (full, accepted_full, result_full), (stopped, accepted_stopped, result_stopped) = runs[False], runs[True]
    assert [r.parameters for r in stopped] == [r.parameters for r in full]
    assert accepted_stopped == accepted_full and result_stopped == result_full
    early = [(s, f) for s, f in zip(stopped, full, strict=True) if s.stopped_early]
    assert len(early) > 10
    for s, f in early:
        assert s.r2 is None and s.failure is None
        assert s.r2_lower_bound <= f.r2
    assert sum(r.cpu_seconds for r in stopped) < sum(r.cpu_seconds for r in full)


def test_a_resumed_calibration_replays_the_bounds_of_stopped_evaluations():
    bounds = {"em_gpa": (5.0, 120.0), "t_mpa": (1.0, 15.0)}
    problem = CalibrationProblem(lab_tests(complete_microparameters({})), bounds)
    full, accepted_full = [], []
    uninterrupted = calibrate(problem, FakeSimulator(), settings(True, evaluations=60), full.append,
                              accepted_full.append)
    assert any(r.stopped_early for r in full[:30])
    stored = [StoredEvaluation(tuple(r.parameters.values()), r.r2, None, r.r2_lower_bound)
              for r in full[:30]]
    simulator, resumed_records, accepted_resumed = FakeSimulator(), [], []
    resumed = calibrate(problem, simulator, settings(True, evaluations=60), resumed_records.append,
                        accepted_resumed.append, replay=stored)
    assert len(simulator.calls) == 30
    assert [r.parameters for r in resumed_records] == [r.parameters for r in full[30:]]
    assert resumed == uninterrupted and accepted_resumed == accepted_full


def test_replicates_and_methods_without_a_rejection_bound_never_stop_early():
    bounds = {"em_gpa": (5.0, 120.0), "t_mpa": (1.0, 15.0)}
    problem = CalibrationProblem(lab_tests(complete_microparameters({})), bounds, replicates=2)
    records = []
    calibrate(problem, FakeSimulator(), settings(True, evaluations=30), records.append)
    assert not any(r.stopped_early for r in records)
    problem = CalibrationProblem(lab_tests(complete_microparameters({})), bounds)
    records = []
    calibrate(problem, FakeSimulator(), OptimizerSettings(method="tpe", max_evaluations=30, target_r2=0.0),
              records.append)
    assert not any(r.stopped_early for r in records)


def test_a_lab_test_the_simulation_has_not_reached_bounds_nothing():
    lab = LabTest(5.0, lab_tests(complete_microparameters({}), (5.0,))[0].curves)
    assert r2_lower_bound([lab], [], [SimulationOutcome(5.0, None, stopped_early=True)]) == 0.0
