"""The bayesian method with a cheap sample: its design on the cheap simulator, its rounds on the calibration's, on a
fake whose cheap sample has a size effect (weaker and softer, as a smaller DEM prism is)."""

from dataclasses import replace

import pytest

from demcal.bayes import BayesianSettings
from demcal.calibration import CalibrationProblem, StoredEvaluation, calibrate
from demcal.observations import observation, outcome_curves, posterior_uncertainty
from demcal.optimizer import LOW_FIDELITY, OptimizerSettings
from demcal.parameters import complete_microparameters
from demcal.surrogate import FeatureSpace
from demcal.uncertainty import EvaluatedPoint
from tests.fakes import FakeSimulator, lab_tests

TRUTH = complete_microparameters({"em_gpa": 60.0, "phi_b_deg": 30.0, "t_mpa": 6.0})
BOUNDS = {"em_gpa": (5.0, 120.0), "phi_b_deg": (10.0, 50.0), "t_mpa": (1.0, 15.0)}


class SmallerSample(FakeSimulator):
    """The fake's curves, 30 % weaker and with a 20 % lower modulus: a size effect that ρ and δ must learn."""

    def __call__(self, microparameters, pressures, replicates=1, simulations=(), stop_early=None):
        outcomes = super().__call__(microparameters, pressures, replicates, simulations, stop_early)
        return [o if o.curves is None or o.simulation else
                replace(o, curves=replace(o.curves, deviatoric_stress_mpa=0.7 * o.curves.deviatoric_stress_mpa
                                          * (1 - 0.1 * o.curves.axial_strain / 0.006)))
                for o in outcomes]


def settings(max_evaluations, **own):
    return OptimizerSettings(method="bayesian", max_evaluations=max_evaluations, target_r2=0.0, method_settings=
                             BayesianSettings(batch_size=4, low_fidelity_scale=0.7, low_fidelity_points=16,
                                              posterior_tolerance=0.0, **own))


def two_fidelity_run(max_evaluations=28):
    problem = CalibrationProblem(lab_tests(TRUTH), BOUNDS)
    high, low, records = FakeSimulator(), SmallerSample(), []
    result = calibrate(problem, high, settings(max_evaluations), records.append, low_fidelity_simulator=low)
    return problem, high, low, sorted(records, key=lambda r: r.index), result


def test_the_cheap_design_runs_on_the_cheap_sample_and_never_is_the_best():
    problem, high, low, records, result = two_fidelity_run()
    cheap = [r for r in records if r.optimizer_fields.get(LOW_FIDELITY)]
    assert [r.index for r in cheap] == list(range(16))
    assert len(low.calls) == 16 and len(high.calls) == 12
    # The cheap sample fits the lab worse everywhere it is weaker; its R2 is not the calibration's.
    best = min((r for r in records if not r.optimizer_fields.get(LOW_FIDELITY)), key=lambda r: r.r2)
    assert result.best_r2 == best.r2 and result.best_x == tuple(best.parameters.values())
    assert min(r.r2 for r in cheap) > result.best_r2


def test_the_two_fidelity_posterior_covers_the_truth_narrowly_where_the_cheap_sample_alone_misses_it():
    problem, _, _, records, _ = two_fidelity_run()
    space = FeatureSpace.of(problem.lab_tests)
    seen = {True: [], False: []}
    for r in records:
        seen[bool(r.optimizer_fields.get(LOW_FIDELITY))].append(
            observation(space, tuple(r.parameters.values()), r.failure is not None, *outcome_curves(r.outcomes)))
    points = [EvaluatedPoint(r.index, r.parameters, r.r2, None) for r in records
              if not r.optimizer_fields.get(LOW_FIDELITY)]
    two = posterior_uncertainty(problem.lab_tests, [], BOUNDS, seen[False], points, 1,
                                low_fidelity_observations=seen[True]).posterior
    cheap_alone = posterior_uncertainty(problem.lab_tests, [], BOUNDS, seen[True], points, 1).posterior
    for name in BOUNDS:
        interval = two["intervals"][name]["90"]
        assert interval["lower"] <= TRUTH[name] <= interval["upper"] and interval["share_of_bounds"] < 0.1, \
            (name, interval)
    # The cheap sample's own posterior answers for the cheap sample: its modulus is off by the size effect.
    missed = [name for name in BOUNDS if not cheap_alone["intervals"][name]["90"]["lower"] <= TRUTH[name]
              <= cheap_alone["intervals"][name]["90"]["upper"]]
    assert "em_gpa" in missed, cheap_alone["intervals"]


def test_a_resumed_two_fidelity_search_replays_both_samples_and_ends_as_an_uninterrupted_one():
    problem, _, _, records, uninterrupted = two_fidelity_run()
    # Killed in the first round on the calibration's sample: the cheap design and one expensive point stored.
    stored = [StoredEvaluation(tuple(r.parameters.values()), r.r2, None, None, r.index, *outcome_curves(r.outcomes))
              for r in records if r.index <= 16]
    high, low, resumed_records = FakeSimulator(), SmallerSample(), []
    resumed = calibrate(problem, high, settings(28), resumed_records.append, replay=stored,
                        low_fidelity_simulator=low)
    assert low.calls == [] and len(high.calls) == 11
    by_index = {r.index: r.parameters for r in records}
    assert all(r.parameters == by_index[r.index] for r in resumed_records)
    assert resumed == uninterrupted


def test_a_cheap_proposal_without_a_cheap_simulator_is_refused_by_name():
    problem = CalibrationProblem(lab_tests(TRUTH), BOUNDS)
    with pytest.raises(ValueError, match="cheap sample"):
        calibrate(problem, FakeSimulator(), settings(8))
