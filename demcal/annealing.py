"""Generalized Simulated Annealing (Tsallis & Stariolo 1996), no local search.

This is the annealing half of scipy's `dual_annealing` with
`no_local_search=True`, behind the ask-and-tell protocol of `demcal.optimizer`,
so that the calibration sees what scipy keeps to itself: every accepted point,
the Markov chain and the temperature of each evaluation, a stop between any two
evaluations, and the objective above which a pending proposal is certainly
rejected. Tests compare it with scipy's own pieces (tests/demcal/test_annealing.py).

- Visiting temperature T(t) = T0·(2^(qv−1) − 1)/((1+t)^(qv−1) − 1), t = 1, 2, …
- A Markov chain has 2·D steps: the first D move every coordinate, the next D
  one coordinate each. Steps come from Tsallis's visiting distribution, drawn
  as scipy draws it (a ratio of two normal deviates); a step leaving the
  bounds wraps around, as in scipy. Calibrations stored before migration 0005
  drew a Student t instead (`visiting_distribution="student_t_legacy"`), which
  is 1.23 times narrower at qv = 2.2 and of another shape at qv = 2.62: they
  keep it, so that they resume by replay.
- Acceptance: always downhill; uphill with probability
  [1 − (1 − qa)·Δf/T_A]^(1/(1−qa)) (0 when the bracket is negative),
  T_A = T/t.
- Below `restart_temperature_ratio`·T0 the search restarts from a random point
  and the schedule starts again at T0, as scipy's does.
"""

from __future__ import annotations

import math
from typing import ClassVar, Generator, Literal, Sequence

import numpy as np
from pydantic import Field

from demcal.optimizer import (
    THESIS_MAX_CHAINS,
    Acceptance,
    MethodSettings,
    OptimizerResult,
    OptimizerSettings,
    Proposal,
    SequentialOptimizer,
    minimize,
)

# A visiting step beyond this is replaced by a random fraction of it, as in scipy, to keep the wrap finite.
_VISITING_TAIL_LIMIT = 1.0e8
# A visit that lands on a lower bound is nudged inside it, as in scipy.
_MIN_VISIT_BOUND = 1.0e-10

__all__ = ["Acceptance", "AnnealingSettings", "GeneralizedSimulatedAnnealing", "OptimizerResult", "Proposal", "anneal",
           "schedule_temperature", "acceptance_probability", "TsallisVisiting"]


class AnnealingSettings(MethodSettings):
    """GSA's own settings; the defaults are the thesis's (section 4.1)."""

    stored_only: ClassVar[frozenset[str]] = frozenset({"visiting_distribution"})
    unrequested: ClassVar[frozenset[str]] = frozenset({"restart_temperature_ratio"})

    visiting_q: float = Field(2.2, gt=1.0, lt=3.0)
    """qv, the visiting distribution's shape"""
    acceptance_q: float = Field(-5.0, gt=-10_000.0, le=1.0)
    """qa, the acceptance's shape (1 accepts every finite uphill move)"""
    initial_temperature: float = Field(10.0, gt=0.01, le=50_000.0)
    """T0"""
    max_chains: int = Field(THESIS_MAX_CHAINS, ge=1, le=10_000)
    """Markov chains (2·D evaluations each)"""
    restart_temperature_ratio: float = Field(2.0e-5, gt=0.0, lt=1.0)
    """Below this fraction of T0 the search restarts from a random point, as scipy's does"""
    visiting_distribution: Literal["tsallis", "student_t_legacy"] = "tsallis"
    """"tsallis" (scipy's); "student_t_legacy" replays calibrations stored before migration 0005, when demcal
    drew a Student t"""

    def default_max_evaluations(self, dimensions: int) -> int:
        """Every chain to its end, after the start point: 2·D·max_chains + 1."""
        return 2 * dimensions * self.max_chains + 1


def schedule_temperature(initial_temperature: float, visiting_q: float, step: int) -> float:
    """T(t) = T0·(2^(qv−1) − 1)/((1+t)^(qv−1) − 1), t = 1, 2, … since the start or the last restart."""
    return initial_temperature * (2.0 ** (visiting_q - 1.0) - 1.0) / ((1.0 + step) ** (visiting_q - 1.0) - 1.0)


def acceptance_probability(delta: float, acceptance_temperature: float, acceptance_q: float) -> float:
    """Of an uphill move by Δf ≥ 0: [1 − (1 − qa)·Δf/T_A]^(1/(1−qa)), 0 when the bracket is not positive."""
    bracket = 1.0 - (1.0 - acceptance_q) * delta / acceptance_temperature
    return bracket ** (1.0 / (1.0 - acceptance_q)) if bracket > 0.0 else 0.0


class TsallisVisiting:
    """Steps of the visiting distribution g_qv(Δx; T), one coordinate each (Tsallis & Stariolo 1996)."""

    def __init__(self, visiting_q: float, rng: np.random.Generator, legacy_student_t: bool = False):
        qv = self.visiting_q = visiting_q
        self.rng = rng
        self.legacy_student_t = legacy_student_t
        factor2 = math.exp((4.0 - qv) * math.log(qv - 1.0))
        factor3 = math.exp((2.0 - qv) * math.log(2.0) / (qv - 1.0))
        self._factor4 = math.sqrt(math.pi) * factor2 / (factor3 * (3.0 - qv))
        factor5 = 1.0 / (qv - 1.0) - 0.5
        self._factor6 = (math.pi * (1.0 - factor5) / math.sin(math.pi * (1.0 - factor5))
                         / math.exp(math.lgamma(2.0 - factor5)))

    def steps(self, temperature: float, size: int) -> np.ndarray:
        qv = self.visiting_q
        if self.legacy_student_t:
            return temperature ** (1.0 / (3.0 - qv)) / math.sqrt(3.0 - qv) * \
                self.rng.standard_t((3.0 - qv) / (qv - 1.0), size=size)
        numerator, denominator = self.rng.normal(size=(size, 2)).T
        width = self._factor4 * math.exp(math.log(temperature) / (qv - 1.0))
        numerator *= math.exp(-(qv - 1.0) * math.log(self._factor6 / width) / (3.0 - qv))
        return numerator / np.exp((qv - 1.0) * np.log(np.fabs(denominator)) / (3.0 - qv))


class GeneralizedSimulatedAnnealing(SequentialOptimizer):
    """GSA as an `Optimizer`: proposals carry their chain and visiting temperature."""

    _natural_end = "max_chains"

    def __init__(self, bounds: Sequence[tuple[float, float]], settings: OptimizerSettings,
                 start: Sequence[float] | None = None):
        self.annealing = settings.own(AnnealingSettings)
        self.rng = np.random.default_rng(settings.seed)
        self.visiting = TsallisVisiting(self.annealing.visiting_q, self.rng,
                                        self.annealing.visiting_distribution == "student_t_legacy")
        self.start = None if start is None else np.asarray(start, dtype=float)
        self._current_value = math.inf
        self._acceptance_temperature: float | None = None
        super().__init__(bounds, settings)

    def rejection_bound(self, proposal: Proposal) -> float | None:
        # Start and restart points are accepted whatever they score; qa = 1 accepts any finite Δf.
        if self._acceptance_temperature is None or self.annealing.acceptance_q >= 1.0:
            return None
        current, temperature, q = self._current_value, self._acceptance_temperature, self.annealing.acceptance_q
        bound = current + temperature / (1.0 - q)
        # Up to the first float whose acceptance probability is exactly 0: the bracket is monotone in the value
        # in floating point too, so every value at or above the bound is rejected, as its final value would be.
        # (A bracket of 1e-16 left by rounding would still accept with probability 1e-16^(1/6) ≈ 2e-3.)
        while acceptance_probability(bound - current, temperature, q) > 0.0:
            bound = math.nextafter(bound, math.inf)
        return max(bound, self.best_r2)

    def _visit(self, current: np.ndarray, step: int, temperature: float) -> np.ndarray:
        dim, span = len(current), self.upper - self.lower
        if self.visiting.legacy_student_t:
            return self._legacy_visit(current, step, temperature)
        if step < dim:
            steps = self.visiting.steps(temperature, dim)
            upper_sample, lower_sample = self.rng.uniform(size=2)
            steps[steps > _VISITING_TAIL_LIMIT] = _VISITING_TAIL_LIMIT * upper_sample
            steps[steps < -_VISITING_TAIL_LIMIT] = -_VISITING_TAIL_LIMIT * lower_sample
            moved = current + steps
        else:
            moved = current.copy()
            visit = float(self.visiting.steps(temperature, 1)[0])
            if abs(visit) > _VISITING_TAIL_LIMIT:
                visit = math.copysign(_VISITING_TAIL_LIMIT * self.rng.uniform(), visit)
            moved[step - dim] += visit
        moved = self.lower + np.mod(moved - self.lower, span)
        moved[np.fabs(moved - self.lower) < _MIN_VISIT_BOUND] += _MIN_VISIT_BOUND
        return moved

    def _legacy_visit(self, current: np.ndarray, step: int, temperature: float) -> np.ndarray:
        """Exactly as demcal visited before migration 0005 (clipped tails, no nudge): its calibrations replay."""
        dim = len(current)
        if step < dim:
            moved = current + np.clip(self.visiting.steps(temperature, dim), -_VISITING_TAIL_LIMIT,
                                      _VISITING_TAIL_LIMIT)
        else:
            moved = current.copy()
            moved[step - dim] += np.clip(self.visiting.steps(temperature, 1)[0], -_VISITING_TAIL_LIMIT,
                                         _VISITING_TAIL_LIMIT)
        return self.lower + np.mod(moved - self.lower, self.upper - self.lower)

    def _search(self) -> Generator[tuple[np.ndarray, dict], float, None]:
        settings, dim = self.annealing, len(self.lower)
        t0 = settings.initial_temperature

        def random_point() -> np.ndarray:
            return self.lower + self.rng.uniform(size=dim) * (self.upper - self.lower)

        current = self.start if self.start is not None else random_point()
        self._current_value = yield current, {"chain": 0, "temperature": t0}
        self._accepted = True
        step = 0
        for chain in range(1, settings.max_chains + 1):
            step += 1
            temperature = schedule_temperature(t0, settings.visiting_q, step)
            if temperature < settings.restart_temperature_ratio * t0:
                step, temperature = 1, t0
                self._acceptance_temperature = None
                current = random_point()
                self._current_value = yield current, {"chain": chain, "temperature": temperature}
                self._accepted = True
            self._acceptance_temperature = temperature / step
            for move in range(2 * dim):
                candidate = self._visit(current, move, temperature)
                value = yield candidate, {"chain": chain, "temperature": temperature}
                if value < self._current_value:
                    accepted = True
                else:
                    probability = acceptance_probability(value - self._current_value,
                                                         self._acceptance_temperature, settings.acceptance_q)
                    accepted = self.rng.uniform() <= probability
                if accepted:
                    current, self._current_value = candidate, value
                    self._accepted = True


def anneal(objective, bounds, settings: OptimizerSettings, start=None, on_accept=lambda point: None,
           should_stop=lambda: None) -> OptimizerResult:
    """Minimise `objective` (of a Proposal) over the box `bounds` with GSA; for callers without a loop of their own."""
    return minimize(GeneralizedSimulatedAnnealing(bounds, settings, start), objective, on_accept, should_stop)
