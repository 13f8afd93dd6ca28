"""The calibration loop: an optimizer over microparameters, scored by R2.

It knows a simulator only through the executor protocol of `demcal.executor`
(microparameters and confining pressures to one outcome per test and
replicate), so it runs the same against Yade, Dask or a fake, and a search
method only through the ask-and-tell protocol of `demcal.optimizer`.
"""

from __future__ import annotations

import math
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Callable, Mapping, Sequence

import numpy as np

from demcal.bayes import POSTERIOR_CONVERGED
from demcal.curves import LabTest, TriaxialCurves, mean_curves
from demcal.early_stopping import r2_lower_bound
from demcal.executor import Replicates, Simulator, packing_indices, simulations_of
from demcal.executor import SimulationOutcome as SimulationOutcome
from demcal.executor import SimulatorUnavailable as SimulatorUnavailable
from demcal.executor import simulation_runs as simulation_runs
from demcal.labtests import SimulatedTest, ValueScore, ValueTest
from demcal.objective import (
    CurvesDoNotOverlap,
    ObjectiveSettings,
    TestScore,
    WeighedScore,
    lab_test_weight,
    objective_value,
    pairwise_r2,
    score_test,
)
from demcal.observations import observation, outcome_curves
from demcal.optimizer import (
    Acceptance,
    OptimizerResult,
    OptimizerSettings,
    Proposal,
)
from demcal.optimizers import create_optimizer
from demcal.parameters import complete_microparameters
from demcal.scatter_prior import ScatterPrior
from demcal.statuses import EvaluationStatus
from demcal.surrogate import FeatureSpace, Observation
from demcal.uncertainty import EvaluatedPoint, lab_specimen_noise, local_design, noise_floor

# What the annealer is told about an evaluation whose simulation failed. Any
# curve worth keeping scores far below it (R2 ≈ 1 already means the simulated
# curve misses the measured one by its own size), so the search moves away.
FAILED_EVALUATION_R2 = 100.0

# Fewer points than this cannot be scored meaningfully.
MIN_CURVE_POINTS = 10


@dataclass(frozen=True)
class EvaluationRecord:
    index: int
    optimizer_fields: dict[str, float]
    """The optimizer's own bookkeeping for this proposal (GSA: chain, temperature)."""
    parameters: dict[str, float]
    """The free microparameters, in their API units."""
    microparameters: dict[str, float]
    """All seven, as simulated."""
    r2: float | None
    """The objective's value, or None when the evaluation failed."""
    scores: list[TestScore | None]
    """Per lab test, in order; None where its simulations failed."""
    outcomes: list[SimulationOutcome]
    failure: str | None
    duration_s: float
    replicates: int = 1
    replicate_noise: float | None = None
    """With M ≥ 2: the objective one replicate scores against another, as if one were the lab specimen and the
    other the model (mean over ordered pairs, weighted mean over lab tests). What packing differences alone cost:
    this evaluation's noise estimate."""
    simulated_tests: tuple[SimulatedTest, ...] = ()
    """The problem's tests with a simulation of their own (the Brazilian discs), which `simulated_scores` score."""
    simulated_scores: list[WeighedScore | None] = field(default_factory=list)
    """Per simulated test, in order; None where its simulations failed."""
    value_tests: tuple[ValueTest, ...] = ()
    """The problem's value tests (peak strengths, moduli), which `value_scores` score."""
    value_scores: list[ValueScore | None] = field(default_factory=list)
    """Per value test, in order; None where its simulations failed."""
    r2_lower_bound: float | None = None
    """Set when the evaluation was stopped early: what its R2 certainly is at least (r2 None)."""

    @property
    def stopped_early(self) -> bool:
        return self.r2_lower_bound is not None

    @property
    def cpu_seconds(self) -> float | None:
        """The simulations' CPU time, where the simulator measured it."""
        measured = [o.cpu_seconds for o in self.outcomes if o.cpu_seconds is not None]
        return float(sum(measured)) if measured else None


@dataclass(frozen=True)
class CalibrationProblem:
    lab_tests: list[LabTest]
    """Triaxial and unconfined (σ3 = 0) tests."""
    bounds: dict[str, tuple[float, float]]
    """Free microparameters and their (lower, upper) bounds, API units."""
    start: dict[str, float] = field(default_factory=dict)
    fixed: dict[str, float] = field(default_factory=dict)
    max_consecutive_failures: int = 5
    objective: ObjectiveSettings = ObjectiveSettings()
    replicates: int = 1
    """M: every lab test is simulated on M packings and scored against their mean curve."""
    stop_within_noise_chains: int | None = None
    """Stop once the best objective has improved by no more than the expected floor (demcal.uncertainty) over
    this many Markov chains; None never stops for it."""
    local_evaluations: int = 0
    """After the search: this many evaluations around its best (`demcal.uncertainty.local_design`), so that the
    interval rests on the best's neighbourhood; 0 evaluates none."""
    simulated_tests: list[SimulatedTest] = field(default_factory=list)
    """Tests with a simulation of their own (demcal.labtests: the Brazilian discs), each scored on its runs."""
    value_tests: list[ValueTest] = field(default_factory=list)
    """Peak strengths and elastic moduli (demcal.labtests), each scored on the compression test at its σ3."""
    scatter_prior: ScatterPrior | None = None
    """The packing scatter measured once for the sample (`demcal.scatter_prior.scatter_prior_for`): the prior of
    the surrogate's noise. None: what the evaluations measure alone."""

    def feature_space(self) -> FeatureSpace:
        """The features the surrogate of this problem compares (`demcal.surrogate.FeatureSpace`)."""
        return FeatureSpace.of(self.lab_tests, self.simulated_tests, self.value_tests, self.scatter_prior)

    @cached_property
    def lab_noise(self) -> float | None:
        return lab_specimen_noise(self.lab_tests, self.objective, self.simulated_tests)

    @property
    def names(self) -> list[str]:
        return list(self.bounds)

    @property
    def simulations_per_point(self) -> int:
        """Simulations one evaluation runs: each distinct σ3 (of curves and value tests) and each simulation of its
        own (the Brazilian disc), on every packing."""
        pressures = {t.confining_pressure_mpa for t in self.lab_tests} | \
            {t.confining_pressure_mpa for t in self.value_tests}
        return (len(pressures) + len(simulations_of(self.simulated_tests))) * self.replicates

    def start_point(self, random_seed: int | None = None) -> list[float]:
        """Given starts, the middle of the bounds for a parameter without one; or a random point for the seed."""
        if random_seed is not None:
            rng = np.random.default_rng(random_seed)
            return [float(rng.uniform(low, high)) for low, high in self.bounds.values()]
        return [self.start.get(name, 0.5 * (low + high)) for name, (low, high) in self.bounds.items()]


def unscorable_reason(curves: TriaxialCurves) -> str | None:
    if len(curves.axial_strain) < MIN_CURVE_POINTS:
        return f"simulated curve too short to score: {len(curves.axial_strain)} points (< {MIN_CURVE_POINTS})"
    for name, values in curves.to_lists().items():
        if values is None:
            return f"simulated {name} missing"
        if not all(math.isfinite(v) for v in values):
            return f"simulated {name} contains NaN or infinite values"
    return None


def _failure_reason(outcome: SimulationOutcome) -> str | None:
    if outcome.failure or outcome.curves is None:
        return outcome.failure or "no curves"
    return None if outcome.simulation is not None else unscorable_reason(outcome.triaxial)


def evaluate_microparameters(
    lab_tests: Sequence[LabTest],
    simulator: Simulator,
    microparameters: dict[str, float],
    parameters: dict[str, float],
    index: int,
    optimizer_fields: dict[str, float] | None = None,
    objective: ObjectiveSettings = ObjectiveSettings(),
    replicates: Replicates = 1,
    simulated_tests: Sequence[SimulatedTest] = (),
    stop_at: float | None = None,
    value_tests: Sequence[ValueTest] = (),
) -> EvaluationRecord:
    """Simulate every distinct σ3 (and each simulation of its own the simulated tests ask for: the Brazilian disc)
    on M packings (`replicates`: M, or the packings by index, `demcal.executor.packing_indices`) and score each
    lab test against the mean of its replicates. A value test (peak strength, moduli) reads its values off the
    compression test at its σ3, simulated once for every test at that σ3.

    Several lab specimens at one σ3, or several specimens of one simulated type, share its
    simulations and are each a test of the objective's mean.

    With `stop_at` (one packing only), the simulations stop as soon as their curves so far prove the objective
    to be at least `stop_at` (`demcal.early_stopping`); the record then holds that bound and no objective."""
    started = time.monotonic()
    packings, replicates = replicates, len(packing_indices(replicates))  # from here on, how many
    pressures = list(dict.fromkeys([t.confining_pressure_mpa for t in lab_tests]
                                   + [t.confining_pressure_mpa for t in value_tests]))
    simulations = simulations_of(simulated_tests)
    options: dict = {"simulations": simulations} if simulations else {}
    if stop_at is not None and replicates == 1:
        threshold = stop_at

        def stop_early(so_far: list[SimulationOutcome]) -> bool:
            return r2_lower_bound(lab_tests, simulated_tests, so_far, objective, value_tests) >= threshold

        options["stop_early"] = stop_early
    outcomes = simulator(microparameters, pressures, packings, **options)
    if any(o.stopped_early for o in outcomes) and not any(o.failure for o in outcomes):
        return EvaluationRecord(
            index=index, optimizer_fields=dict(optimizer_fields or {}), parameters=parameters,
            microparameters=microparameters, r2=None, scores=[None] * len(lab_tests), outcomes=outcomes,
            failure=None, duration_s=time.monotonic() - started, replicates=replicates,
            simulated_tests=tuple(simulated_tests), simulated_scores=[None] * len(simulated_tests),
            value_tests=tuple(value_tests), value_scores=[None] * len(value_tests),
            r2_lower_bound=r2_lower_bound(lab_tests, simulated_tests, outcomes, objective, value_tests))
    triaxial = {p: [o for o in outcomes if o.simulation is None and o.confining_pressure_mpa == p] for p in pressures}
    own = {name: [o for o in outcomes if o.simulation == name] for name in simulations}
    labels = {test.simulation: test.label for test in simulated_tests}
    failures: dict[float | str, str] = {}
    for outcome in outcomes:
        reason = None if outcome.stopped_early else _failure_reason(outcome)
        key = outcome.confining_pressure_mpa if outcome.simulation is None else outcome.simulation
        if reason and key not in failures:
            where = f", replicate {outcome.replicate}" if replicates > 1 else ""
            which = f"σ3 = {outcome.confining_pressure_mpa:g} MPa" if outcome.simulation is None else \
                labels.get(outcome.simulation, outcome.simulation)
            failures[key] = f"{which}{where}: {reason}"
    scores: list[TestScore | None] = []
    for test in lab_tests:
        pressure = test.confining_pressure_mpa
        if pressure in failures or any(o.stopped_early for o in triaxial[pressure]):
            scores.append(None)
            continue
        runs = [o.triaxial for o in triaxial[pressure]]
        try:
            score = score_test(test.curves, mean_curves(runs), pressure, objective)
            per_replicate = [score_test(test.curves, c, pressure, objective).r2 for c in runs] if replicates > 1 \
                else [score.r2]
            scores.append(replace(score, replicate_r2=tuple(per_replicate)))
        except CurvesDoNotOverlap as error:
            failures[pressure] = f"σ3 = {pressure:g} MPa: {error}"
            scores.append(None)
    value_scores = [_value_score(test, triaxial[test.confining_pressure_mpa], failures) for test in value_tests]
    scorable = {name: name not in failures and not any(o.stopped_early for o in runs) for name, runs in own.items()}
    simulated_scores = [test.score([o.specimen for o in own[test.simulation]]) if scorable[test.simulation] else None
                        for test in simulated_tests]
    failure = "; ".join(failures.values()) or None
    replicate_noise = None
    if replicates > 1 and not failure:
        # Each test's noise on the curve pairs it is scored on: σd–εa alone for a lab test without εv.
        terms = [pairwise_r2([o.triaxial for o in triaxial[test.confining_pressure_mpa]],
                             test.confining_pressure_mpa, objective, test.curves.has_volumetric_strain)
                 for test in lab_tests]
        terms += [type(test).pairwise_term([o.specimen for o in own[test.simulation]]) for test in simulated_tests]
        terms += [test.pairwise_term([o.triaxial for o in triaxial[test.confining_pressure_mpa]])
                  for test in value_tests]
        weights = [lab_test_weight(objective.test_weights, test.test_type, test.curve_pairs) for test in lab_tests] \
            + [test.weight(objective.test_weights) for test in simulated_tests] \
            + [test.weight(objective.test_weights) for test in value_tests]
        replicate_noise = float(np.average(terms, weights=weights))
    return EvaluationRecord(
        index=index,
        optimizer_fields=dict(optimizer_fields or {}),
        parameters=parameters,
        microparameters=microparameters,
        r2=None if failure else objective_value(
            [s for s in (*scores, *simulated_scores, *value_scores) if s is not None], objective.test_weights),
        scores=scores,
        outcomes=outcomes,
        failure=failure,
        duration_s=time.monotonic() - started,
        replicates=replicates,
        replicate_noise=replicate_noise,
        simulated_tests=tuple(simulated_tests),
        simulated_scores=simulated_scores,
        value_tests=tuple(value_tests),
        value_scores=value_scores,
    )


def _value_score(test: ValueTest, runs: Sequence[SimulationOutcome], failures: dict) -> ValueScore | None:
    """A value test's score off its σ3's runs; None, and its reason among `failures`, where they cannot give it."""
    pressure = test.confining_pressure_mpa
    if pressure in failures or any(o.stopped_early for o in runs):
        return None
    score = test.score([o.triaxial for o in runs])
    if isinstance(score, str):
        failures[f"{test.test_type.value} {pressure}"] = score
        return None
    return score


def evaluate(problem: CalibrationProblem, simulator: Simulator, proposal: Proposal,
             stop_at: float | None = None) -> EvaluationRecord:
    """One proposal: its free parameters completed with the fixed ones."""
    parameters = dict(zip(problem.names, proposal.x, strict=True))
    return evaluate_microparameters(
        problem.lab_tests, simulator, complete_microparameters(parameters, problem.fixed), parameters,
        proposal.evaluation_index, proposal.fields, problem.objective, proposal.packings_of(problem.replicates),
        problem.simulated_tests, stop_at, problem.value_tests,
    )


class ReplayDiverged(RuntimeError):
    """A resumed search proposed other parameters than the stored evaluation."""


@dataclass(frozen=True)
class StoredEvaluation:
    x: tuple[float, ...]
    r2: float | None
    """None for a failed evaluation, and for one stopped early."""
    replicate_noise: float | None = None
    r2_lower_bound: float | None = None
    """For an evaluation stopped early: the bound its optimizer was told."""
    evaluation_index: int | None = None
    """Its index within the run; None: its position in the replay."""
    curves_by_pressure: dict[float, list[TriaxialCurves]] | None = None
    """Each replicate's simulated curves per σ3, as stored (for the methods that model features)."""
    simulated_specimens: Mapping[str, Sequence[SimulatedTest]] = field(default_factory=dict)
    """Per simulation of its own: each replicate's specimen, as stored (a disc's tensile strength)."""


WITHIN_NOISE = "within_noise"


def calibrate(
    problem: CalibrationProblem,
    simulator: Simulator,
    settings: OptimizerSettings,
    on_evaluation: Callable[[EvaluationRecord], None] = lambda record: None,
    on_accept: Callable[[Acceptance], None] = lambda point: None,
    should_stop: Callable[[], str | None] = lambda: None,
    replay: Sequence[StoredEvaluation] = (),
    start: Sequence[float] | None = None,
    low_fidelity_simulator: Simulator | None = None,
) -> OptimizerResult:
    """Run the optimizer `settings.method` until convergence, its limits, a stop request or too many failures.

    `on_evaluation` sees each evaluation before the optimizer gets its value,
    so a caller that stores it there never loses a simulated point.

    The optimizer asks a round of points at a time (`Optimizer.ask_round`: one
    for GSA and TPE); a round's points are simulated concurrently, within the
    simulator's own budget, and told in index order.

    `replay` resumes an interrupted calibration: the optimizer is deterministic
    for a seed, so it proposes the stored evaluations again, and is told their
    stored values without simulating; new simulations start after (or, within
    an interrupted round, fill its gaps).

    With `settings.early_stopping` and one packing, an evaluation whose curves so
    far prove that the optimizer will reject it and that it cannot be a new best
    (`Optimizer.rejection_bound`) is stopped, and the optimizer is told the
    bound: it decides exactly as it would have with the final value, so the
    proposals, accepted points and best are those of a run without it.

    A proposal marked `low_fidelity` (the bayesian method's cheap sample) runs on
    `low_fidelity_simulator`; it enters neither the stop within the noise nor
    the best point.
    """
    space = problem.feature_space()
    optimizer = create_optimizer(settings, list(problem.bounds.values()),
                                 problem.start_point() if start is None else start, space)
    stored = {k if e.evaluation_index is None else e.evaluation_index: e for k, e in enumerate(replay)}
    consecutive_failures = 0
    history: list[EvaluatedPoint] = []
    """Every evaluation so far, replayed ones included, for the stop within the noise."""

    def within_noise() -> bool:
        # A GSA chain is 2·D evaluations; other methods are held to the same window.
        window = (problem.stop_within_noise_chains or 0) * 2 * len(problem.bounds)
        if not window or len(history) <= window:
            return False
        earlier = [p.r2 for p in history[:-window] if p.r2 is not None]
        scored = [p.r2 for p in history if p.r2 is not None]
        # The measured noise only: the best fit's residual would stop a search that is still improving.
        floor = noise_floor(history, problem.lab_noise, residual_floor=False)[1]
        return bool(earlier) and floor is not None and min(earlier) - min(scored) <= floor

    def replayed(proposal: Proposal) -> _Evaluated:
        evaluation = stored[proposal.evaluation_index]
        if not all(math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
                   for a, b in zip(evaluation.x, proposal.x, strict=True)):
            raise ReplayDiverged(
                f"evaluation {proposal.evaluation_index}: stored {evaluation.x}, proposed {proposal.x}")
        seen = None if evaluation.r2_lower_bound is not None else observation(
            space, proposal.x, evaluation.r2 is None, evaluation.curves_by_pressure, evaluation.simulated_specimens)
        return _Evaluated(evaluation.r2, evaluation.r2_lower_bound, evaluation.replicate_noise, seen)

    def simulator_for(proposal: Proposal) -> Simulator:
        if not proposal.low_fidelity:
            return simulator
        if low_fidelity_simulator is None:
            raise ValueError("the optimizer asked for the cheap sample, and calibrate was given no simulator of it")
        return low_fidelity_simulator

    def simulated(record: EvaluationRecord) -> _Evaluated:
        on_evaluation(record)
        seen = None if record.stopped_early else observation(
            space, tuple(record.parameters.values()), record.r2 is None, *outcome_curves(record.outcomes))
        return _Evaluated(record.r2, record.r2_lower_bound, record.replicate_noise, seen)

    def evaluate_round(proposals: list[Proposal], stop_at: float | None) -> list[_Evaluated]:
        """Replays what is stored and simulates the rest, all at once; each new record is handed to
        `on_evaluation` as it finishes."""
        results: dict[int, _Evaluated] = {p.evaluation_index: replayed(p) for p in proposals
                                          if p.evaluation_index in stored}
        new = [p for p in proposals if p.evaluation_index not in stored]
        if len(new) == 1:
            results[new[0].evaluation_index] = simulated(evaluate(problem, simulator_for(new[0]), new[0], stop_at))
        elif new:
            with ThreadPoolExecutor(max_workers=len(new), thread_name_prefix="round") as pool:
                futures = {pool.submit(evaluate, problem, simulator_for(p), p): p for p in new}
                for future in as_completed(futures):
                    results[futures[future].evaluation_index] = simulated(future.result())
        return [results[p.evaluation_index] for p in proposals]

    def run_round(proposals: list[Proposal]) -> None:
        nonlocal consecutive_failures
        stop_at = optimizer.rejection_bound(proposals[0]) if settings.early_stopping and len(proposals) == 1 \
            else None
        for proposal, result in zip(proposals, evaluate_round(proposals, stop_at), strict=True):
            # A stopped evaluation enters the history at its bound: it is no better than the best, which is all
            # the stop within the noise asks of it (with one packing there is no replicate noise to miss). A cheap
            # sample's R2 is not the calibration's: it stays out (and its optimizer accepts none of them).
            if not proposal.low_fidelity:
                history.append(EvaluatedPoint(proposal.evaluation_index, {},
                                              result.r2 if result.bound is None else result.bound,
                                              result.replicate_noise))
            if result.bound is not None:
                consecutive_failures = 0
                accepted = optimizer.tell(proposal, result.bound, EvaluationStatus.STOPPED_EARLY, result.observation)
            elif result.r2 is None:
                consecutive_failures += 1
                accepted = optimizer.tell(proposal, FAILED_EVALUATION_R2, EvaluationStatus.FAILED,
                                          result.observation)
            else:
                consecutive_failures = 0
                accepted = optimizer.tell(proposal, result.r2, EvaluationStatus.SUCCEEDED, result.observation)
            if accepted is not None:
                on_accept(accepted)

    while True:
        if consecutive_failures >= problem.max_consecutive_failures:
            optimizer.stop(f"{consecutive_failures} evaluations failed in a row")
        reason = should_stop() or (WITHIN_NOISE if within_noise() else None)
        if reason:
            optimizer.stop(reason)
        proposals = optimizer.ask_round()
        if not proposals:
            break
        run_round(proposals)
    result = optimizer.result()
    if not problem.local_evaluations or result.stop_reason not in SEARCH_ENDS or result.best_r2 >= \
            FAILED_EVALUATION_R2:
        return result
    design = local_design(result.best_x, list(problem.bounds.values()), problem.local_evaluations, settings.seed)
    local = [Proposal(result.evaluations + k, x, {"local": k}) for k, x in enumerate(design)]
    # Its points are independent: as many at once as the simulator runs (one where it runs one point's tests).
    # (A plain function, as the benchmarks' caches are, runs one.)
    at_once = max(1, getattr(simulator, "max_parallel_simulations", 1) // problem.simulations_per_point)
    for start_at in range(0, len(local), at_once):
        reason = should_stop()
        if reason:
            return replace(result, stop_reason=reason)
        evaluate_round(local[start_at:start_at + at_once], None)
    return result


@dataclass(frozen=True)
class _Evaluated:
    r2: float | None
    bound: float | None
    replicate_noise: float | None
    observation: Observation | None
    """None for an evaluation stopped early: its curves are partial."""


SEARCH_ENDS = ("converged", "max_evaluations", "max_chains", WITHIN_NOISE, POSTERIOR_CONVERGED)
"""How a search may end and still be followed by its local exploration (a stop request is not one)."""

