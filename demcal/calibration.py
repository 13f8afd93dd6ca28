"""The calibration loop: annealing over microparameters, scored by R2.

It knows a simulator only as a callable from microparameters and confining
pressures to one outcome per test, so it runs the same against Yade or a fake.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Mapping, Sequence

import numpy as np

from demcal.annealing import (
    AcceptedPoint,
    AnnealingResult,
    AnnealingSettings,
    Proposal,
    anneal,
)
from demcal.curves import LabTest, TriaxialCurves
from demcal.objective import CurvesDoNotOverlap, ObjectiveSettings, TestScore, objective_value, score_test
from demcal.parameters import complete_microparameters

# What the annealer is told about an evaluation whose simulation failed. Any
# curve worth keeping scores far below it (R2 ≈ 1 already means the simulated
# curve misses the measured one by its own size), so the search moves away.
FAILED_EVALUATION_OBJECTIVE = 100.0

# Fewer points than this cannot be scored meaningfully.
MIN_CURVE_POINTS = 10


@dataclass(frozen=True)
class SimulationOutcome:
    confining_pressure_mpa: float
    curves: TriaxialCurves | None
    diagnostics: dict = field(default_factory=dict)
    failure: str | None = None
    log_tail: str = ""
    duration_s: float = 0.0


Simulator = Callable[[Mapping[str, float], Sequence[float]], list[SimulationOutcome]]


@dataclass(frozen=True)
class EvaluationRecord:
    index: int
    chain: int
    temperature: float
    parameters: dict[str, float]
    """The free microparameters, in their API units."""
    microparameters: dict[str, float]
    """All seven, as simulated."""
    objective: float | None
    """R2, or None when the evaluation failed."""
    scores: list[TestScore]
    outcomes: list[SimulationOutcome]
    failure: str | None
    duration_s: float

    @property
    def value_for_optimizer(self) -> float:
        return FAILED_EVALUATION_OBJECTIVE if self.objective is None else self.objective


@dataclass(frozen=True)
class CalibrationProblem:
    lab_tests: list[LabTest]
    bounds: dict[str, tuple[float, float]]
    """Free microparameters and their (lower, upper) bounds, API units."""
    start: dict[str, float] = field(default_factory=dict)
    fixed: dict[str, float] = field(default_factory=dict)
    max_consecutive_failures: int = 5
    objective: ObjectiveSettings = ObjectiveSettings()

    @property
    def names(self) -> list[str]:
        return list(self.bounds)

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
        if not all(math.isfinite(v) for v in values):
            return f"simulated {name} contains NaN or infinite values"
    return None


def evaluate_microparameters(
    lab_tests: Sequence[LabTest],
    simulator: Simulator,
    microparameters: dict[str, float],
    parameters: dict[str, float],
    index: int,
    chain: int = 0,
    temperature: float = 0.0,
    objective: ObjectiveSettings = ObjectiveSettings(),
) -> EvaluationRecord:
    """Simulate every lab test with these microparameters and score it against the lab."""
    started = time.monotonic()
    outcomes = simulator(microparameters, [test.confining_pressure_mpa for test in lab_tests])
    failures = []
    scores: list[TestScore] = []
    for test, outcome in zip(lab_tests, outcomes, strict=True):
        reason = outcome.failure or (outcome.curves is None and "no curves") or unscorable_reason(outcome.curves)
        if reason:
            failures.append(f"σ3 = {test.confining_pressure_mpa:g} MPa: {reason}")
            continue
        try:
            scores.append(score_test(test.curves, outcome.curves, test.confining_pressure_mpa, objective))
        except CurvesDoNotOverlap as error:
            failures.append(f"σ3 = {test.confining_pressure_mpa:g} MPa: {error}")
    failure = "; ".join(failures) or None
    return EvaluationRecord(
        index=index,
        chain=chain,
        temperature=temperature,
        parameters=parameters,
        microparameters=microparameters,
        objective=None if failure else objective_value(scores),
        scores=scores,
        outcomes=outcomes,
        failure=failure,
        duration_s=time.monotonic() - started,
    )


def evaluate(problem: CalibrationProblem, simulator: Simulator, proposal: Proposal) -> EvaluationRecord:
    """One annealing proposal: its free parameters completed with the fixed ones."""
    parameters = dict(zip(problem.names, proposal.x))
    return evaluate_microparameters(
        problem.lab_tests, simulator, complete_microparameters(parameters, problem.fixed), parameters,
        proposal.evaluation_index, proposal.chain, proposal.temperature, problem.objective,
    )


class ReplayDiverged(RuntimeError):
    """A resumed search proposed other parameters than the stored evaluation."""


@dataclass(frozen=True)
class StoredEvaluation:
    x: tuple[float, ...]
    objective: float | None
    """None for a failed evaluation."""


def calibrate(
    problem: CalibrationProblem,
    simulator: Simulator,
    settings: AnnealingSettings,
    on_evaluation: Callable[[EvaluationRecord], None] = lambda record: None,
    on_accept: Callable[[AcceptedPoint], None] = lambda point: None,
    should_stop: Callable[[], str | None] = lambda: None,
    replay: Sequence[StoredEvaluation] = (),
    start: Sequence[float] | None = None,
) -> AnnealingResult:
    """Run GSA until convergence, the evaluation limit, a stop request or too many failures.

    `on_evaluation` sees each evaluation before the annealer gets its value,
    so a caller that stores it there never loses a simulated point.

    `replay` resumes an interrupted calibration: the search is deterministic
    for a seed, so it proposes the stored evaluations again, in order, and
    gets their stored values without simulating; new simulations start after.
    """
    consecutive_failures = 0

    def objective(proposal: Proposal) -> float:
        nonlocal consecutive_failures
        if proposal.evaluation_index < len(replay):
            stored = replay[proposal.evaluation_index]
            if not all(math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12) for a, b in zip(stored.x, proposal.x)):
                raise ReplayDiverged(
                    f"evaluation {proposal.evaluation_index}: stored {stored.x}, proposed {proposal.x}"
                )
            failed = stored.objective is None
            value = FAILED_EVALUATION_OBJECTIVE if failed else stored.objective
        else:
            record = evaluate(problem, simulator, proposal)
            on_evaluation(record)
            failed, value = record.failure is not None, record.value_for_optimizer
        consecutive_failures = consecutive_failures + 1 if failed else 0
        return value

    def stop_requested() -> str | None:
        if consecutive_failures >= problem.max_consecutive_failures:
            return f"{consecutive_failures} evaluations failed in a row"
        return should_stop()

    return anneal(
        objective,
        bounds=list(problem.bounds.values()),
        settings=settings,
        start=problem.start_point() if start is None else start,
        on_accept=on_accept,
        should_stop=stop_requested,
    )
