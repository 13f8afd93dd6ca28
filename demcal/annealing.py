"""Generalized Simulated Annealing (Tsallis & Stariolo 1996), no local search.

This is the annealing half of scipy's `dual_annealing` with
`no_local_search=True`, written out so that the calibration can see what
scipy keeps to itself: every accepted point, the Markov chain and the
temperature of each evaluation, and a stop between any two evaluations.

- Visiting temperature T(t) = T0·(2^(qv−1) − 1)/((1+t)^(qv−1) − 1), t = 1, 2, …
- A Markov chain has 2·D steps: the first D move every coordinate, the next D
  one coordinate each. Steps come from the one-dimensional Tsallis visiting
  distribution, which is a Student t with ν = (3 − qv)/(qv − 1) degrees of
  freedom scaled by T^(1/(3−qv))/√(3 − qv); a step leaving the bounds wraps
  around, as in scipy.
- Acceptance: always downhill; uphill with probability
  [1 − (1 − qa)·Δf/T_A]^(1/(1−qa)) (0 when the bracket is negative),
  T_A = T/t.
- Below `restart_temperature_ratio`·T0 the search restarts from a random point.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

# A visiting step is clipped here, as scipy does, to keep the wrap finite.
_VISITING_TAIL_LIMIT = 1.0e8


@dataclass(frozen=True)
class AnnealingSettings:
    visiting_q: float = 2.2
    acceptance_q: float = -5.0
    initial_temperature: float = 10.0
    max_chains: int = 120
    seed: int = 419303
    target_objective: float = 2.0e-4
    max_evaluations: int = 1000
    restart_temperature_ratio: float = 2.0e-5


@dataclass(frozen=True)
class Proposal:
    """A point the annealer asks to evaluate, and where in the search it is."""

    evaluation_index: int
    x: tuple[float, ...]
    chain: int
    temperature: float


@dataclass(frozen=True)
class AcceptedPoint:
    evaluation_index: int
    x: tuple[float, ...]
    objective: float
    chain: int
    temperature: float


@dataclass(frozen=True)
class AnnealingResult:
    best_x: tuple[float, ...]
    best_objective: float
    evaluations: int
    chains: int
    stop_reason: str
    """'converged', 'max_evaluations', 'max_chains' or the reason `should_stop` gave."""


Objective = Callable[[Proposal], float]


class _Stop(Exception):
    def __init__(self, reason: str):
        self.reason = reason


def anneal(
    objective: Objective,
    bounds: Sequence[tuple[float, float]],
    settings: AnnealingSettings,
    start: Sequence[float] | None = None,
    on_accept: Callable[[AcceptedPoint], None] = lambda point: None,
    should_stop: Callable[[], str | None] = lambda: None,
) -> AnnealingResult:
    """Minimise `objective` over the box `bounds`.

    `should_stop` is asked before every evaluation; a string it returns ends
    the search with that reason.
    """
    lower = np.array([b[0] for b in bounds], dtype=float)
    upper = np.array([b[1] for b in bounds], dtype=float)
    if np.any(lower >= upper):
        raise ValueError("every lower bound must be below its upper bound")
    span = upper - lower
    dim = len(bounds)
    qv, qa = settings.visiting_q, settings.acceptance_q
    rng = np.random.default_rng(settings.seed)
    student_dof = (3.0 - qv) / (qv - 1.0)
    schedule_numerator = 2.0 ** (qv - 1.0) - 1.0

    evaluations = 0
    best_x: np.ndarray | None = None
    best_objective = np.inf

    def evaluate(x: np.ndarray, chain: int, temperature: float) -> float:
        nonlocal evaluations, best_x, best_objective
        reason = should_stop()
        if reason:
            raise _Stop(reason)
        if evaluations >= settings.max_evaluations:
            raise _Stop("max_evaluations")
        value = float(objective(Proposal(evaluations, tuple(float(v) for v in x), chain, temperature)))
        evaluations += 1
        if value < best_objective:
            best_objective, best_x = value, x.copy()
        if best_objective <= settings.target_objective:
            raise _Stop("converged")
        return value

    def accept(x: np.ndarray, value: float, chain: int, temperature: float) -> None:
        on_accept(AcceptedPoint(evaluations - 1, tuple(float(v) for v in x), value, chain, temperature))

    def visit(current: np.ndarray, step: int, temperature: float) -> np.ndarray:
        scale = temperature ** (1.0 / (3.0 - qv)) / np.sqrt(3.0 - qv)
        if step < dim:
            moved = current + np.clip(scale * rng.standard_t(student_dof, size=dim),
                                      -_VISITING_TAIL_LIMIT, _VISITING_TAIL_LIMIT)
        else:
            moved = current.copy()
            moved[step - dim] += np.clip(scale * rng.standard_t(student_dof),
                                         -_VISITING_TAIL_LIMIT, _VISITING_TAIL_LIMIT)
        return lower + np.mod(moved - lower, span)

    def random_point() -> np.ndarray:
        return lower + rng.uniform(size=dim) * span

    chain = 0
    try:
        current = np.asarray(start, dtype=float) if start is not None else random_point()
        current_value = evaluate(current, chain, settings.initial_temperature)
        accept(current, current_value, chain, settings.initial_temperature)
        for chain in range(1, settings.max_chains + 1):
            temperature = settings.initial_temperature * schedule_numerator / ((1.0 + chain) ** (qv - 1.0) - 1.0)
            if temperature < settings.restart_temperature_ratio * settings.initial_temperature:
                current = random_point()
                current_value = evaluate(current, chain, temperature)
                accept(current, current_value, chain, temperature)
            acceptance_temperature = temperature / chain
            for step in range(2 * dim):
                candidate = visit(current, step, temperature)
                value = evaluate(candidate, chain, temperature)
                if value < current_value:
                    accepted = True
                else:
                    bracket = 1.0 - (1.0 - qa) * (value - current_value) / acceptance_temperature
                    probability = bracket ** (1.0 / (1.0 - qa)) if bracket > 0.0 else 0.0
                    accepted = rng.uniform() <= probability
                if accepted:
                    current, current_value = candidate, value
                    accept(current, current_value, chain, temperature)
        stop_reason = "max_chains"
    except _Stop as stop:
        stop_reason = stop.reason
    return AnnealingResult(
        best_x=tuple(float(v) for v in best_x) if best_x is not None else tuple(float(v) for v in lower * np.nan),
        best_objective=float(best_objective),
        evaluations=evaluations,
        chains=chain,
        stop_reason=stop_reason,
    )
