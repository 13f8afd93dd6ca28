"""Every optimizer behind the protocol, on the analytic fake: bounds, start, seeds, limits, resume by replay."""

import pytest

from demcal.annealing import AnnealingSettings
from demcal.bayes import BayesianSettings
from demcal.calibration import CalibrationProblem, StoredEvaluation, calibrate
from demcal.observations import outcome_curves
from demcal.optimizer import OptimizerSettings
from demcal.optimizers import OPTIMIZERS, create_optimizer
from demcal.parameters import complete_microparameters
from demcal.statuses import EvaluationStatus
from demcal.surrogate import FeatureSpace
from demcal.tpe import TpeSettings
from tests.fakes import FakeSimulator, lab_tests

TRUTH = complete_microparameters({})
BOUNDS = {"em_gpa": (5.0, 120.0), "phi_b_deg": (10.0, 50.0), "t_mpa": (1.0, 15.0)}
START = {"em_gpa": 38.9, "phi_b_deg": 31.4, "t_mpa": 9.0}


def settings_of(method, **common):
    """With a tolerance of 0, the bayesian method's posterior never counts as settled: it too runs to the limit."""
    own = BayesianSettings(batch_size=4, posterior_tolerance=0.0) if method == "bayesian" else None
    return OptimizerSettings(method=method, method_settings=own, **common)


def problem():
    return CalibrationProblem(lab_tests(TRUTH), BOUNDS, START)


@pytest.mark.parametrize("method", sorted(OPTIMIZERS))
def test_starts_where_told_stays_in_bounds_and_stops_at_the_limit(method):
    records = []
    result = calibrate(problem(), FakeSimulator(), settings_of(method, max_evaluations=30, target_r2=0.0),
                       records.append)
    records.sort(key=lambda r: r.index)  # a round's evaluations are handed over as they finish
    assert (result.stop_reason, result.evaluations, len(records)) == ("max_evaluations", 30, 30)
    assert records[0].parameters == START
    for record in records:
        for name, (low, high) in BOUNDS.items():
            assert low <= record.parameters[name] <= high
    assert result.best_r2 == min(r.r2 for r in records if r.r2 is not None)


@pytest.mark.parametrize("method", sorted(OPTIMIZERS))
def test_the_same_seed_gives_the_same_search_and_another_seed_another(method):
    def visits(seed):
        records = []
        calibrate(problem(), FakeSimulator(), settings_of(method, seed=seed, max_evaluations=25, target_r2=0.0),
                  records.append)
        return [tuple(r.parameters.values()) for r in sorted(records, key=lambda r: r.index)]

    assert visits(4) == visits(4) != visits(5)


@pytest.mark.parametrize("method", sorted(OPTIMIZERS))
def test_a_resumed_search_replays_and_ends_exactly_as_an_uninterrupted_one(method):
    settings = settings_of(method, max_evaluations=36, target_r2=0.0)
    full, accepted_full = [], []
    uninterrupted = calibrate(problem(), FakeSimulator(), settings, full.append, accepted_full.append)
    full.sort(key=lambda r: r.index)
    stored = [StoredEvaluation(tuple(r.parameters.values()), r.r2, None, r.r2_lower_bound, r.index,
                               *outcome_curves(r.outcomes)) for r in full[:20]]
    simulator, resumed_records, accepted_resumed = FakeSimulator(), [], []
    resumed = calibrate(problem(), simulator, settings, resumed_records.append, accepted_resumed.append,
                        replay=stored)
    assert len(simulator.calls) == 16
    resumed_records.sort(key=lambda r: r.index)
    assert [r.parameters for r in resumed_records] == [r.parameters for r in full[20:]]
    assert resumed == uninterrupted and accepted_resumed == accepted_full


@pytest.mark.parametrize("method", sorted(OPTIMIZERS))
def test_finds_its_way_down_on_the_fake(method):
    records = []
    # The surrogate's method needs a few rounds where the others need many evaluations (and its rounds cost a
    # second of CPU each): 24 evaluations, 4 rounds after the design, against 80.
    budget = 24 if method == "bayesian" else 80
    calibrate(problem(), FakeSimulator(), settings_of(method, max_evaluations=budget, target_r2=0.0),
              records.append)
    records.sort(key=lambda r: r.index)  # the start point first, whichever of its round finished first
    assert min(r.r2 for r in records if r.r2 is not None) < records[0].r2 / 10


def test_tpe_reports_each_new_best_as_its_accepted_point_and_its_trial_number():
    optimizer = create_optimizer(OptimizerSettings(method="tpe", target_r2=-1.0), list(BOUNDS.values()))
    best = float("inf")
    for value in (5.0, 7.0, 3.0, 3.5, 1.0):
        proposal = optimizer.ask()
        assert proposal.fields == {"trial": proposal.evaluation_index}
        point = optimizer.tell(proposal, value)
        if value < best:
            best = value
            assert point is not None and point.r2 == value
        else:
            assert point is None
    assert optimizer.rejection_bound(optimizer.ask()) is None  # every value informs TPE


def test_an_unknown_method_names_the_known_ones():
    with pytest.raises(ValueError, match="known: gsa, tpe"):
        create_optimizer(OptimizerSettings(method="random"), list(BOUNDS.values()))


def test_an_optimizer_must_be_told_the_point_it_asked():
    optimizer = create_optimizer(OptimizerSettings(), list(BOUNDS.values()))
    proposal = optimizer.ask()
    with pytest.raises(RuntimeError, match="was asked and not told"):
        optimizer.ask()
    optimizer.tell(proposal, 1.0, EvaluationStatus.FAILED)
    with pytest.raises(RuntimeError, match="not the one asked"):
        optimizer.tell(proposal, 1.0)


@pytest.mark.parametrize("method", sorted(OPTIMIZERS))
def test_each_method_has_defaults_and_documents_its_own_settings(method):
    settings = OPTIMIZERS[method].settings
    defaults = settings()  # every field has a default
    assert create_optimizer(OptimizerSettings(method=method, method_settings=defaults), list(BOUNDS.values()),
                            features=FeatureSpace.of(lab_tests(TRUTH))).ask()
    for name, field in settings.model_fields.items():
        assert field.description, f"{method}'s {name} has no docstring"
    assert set(settings.requested_fields()) <= set(settings.stored_fields()) <= set(settings.model_fields)


def test_each_method_has_its_own_default_evaluation_limit():
    assert AnnealingSettings(max_chains=7).default_max_evaluations(3) == 2 * 3 * 7 + 1
    assert TpeSettings().default_max_evaluations(3) == 2 * 3 * 120 + 1  # the thesis's GSA budget


def test_a_method_refuses_another_methods_settings():
    with pytest.raises(TypeError, match="optimizer 'tpe' takes TpeSettings, not AnnealingSettings"):
        create_optimizer(OptimizerSettings(method="tpe", method_settings=AnnealingSettings()), list(BOUNDS.values()))


def test_a_method_runs_with_its_own_settings():
    # GSA's own max_chains, not a shared field, ends its search: 2·D evaluations per chain after the start.
    settings = OptimizerSettings(max_evaluations=10_000, target_r2=-1.0,
                                 method_settings=AnnealingSettings(max_chains=2))
    result = calibrate(problem(), FakeSimulator(), settings)
    assert (result.stop_reason, result.evaluations) == ("max_chains", 2 * 2 * len(BOUNDS) + 1)


def test_own_settings_are_checked_where_they_are_made():
    with pytest.raises(ValueError, match="less than 3"):
        AnnealingSettings(visiting_q=3.5)
    with pytest.raises(ValueError, match="Extra inputs"):
        TpeSettings(initial_temperature=5.0)
