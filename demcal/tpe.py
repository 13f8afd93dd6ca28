"""Optuna's tree-structured Parzen estimator (TPE) behind demcal's `Optimizer` protocol.

Why TPE as the second method: its proposals depend on the *ranks* of the
objective values (which points are in the best quantile), not on the values
themselves, so one chaotic evaluation that scores 1e-2 too low or too high
moves its model by one rank at most; GSA instead accepts or rejects moves on
the differences of single noisy values. It needs no gradient, honours box
bounds, starts where it is told (the start point is the first trial), is
deterministic for a seed with Optuna's in-memory storage (so a calibration
resumes by replay), and Optuna is a maintained, light dependency (SQLAlchemy
and Alembic, which demcal has already).

Settings it reads: the common `seed`, `target_r2`, `max_evaluations`; it has
none of its own yet (`TpeSettings`). The first `TPE_STARTUP_TRIALS` after the
start are drawn uniformly, as Optuna advises.
"""

from __future__ import annotations

import warnings
from typing import Generator, Sequence

import numpy as np
import optuna

from demcal.optimizer import MethodSettings, OptimizerSettings, SequentialOptimizer

TPE_STARTUP_TRIALS = 10


class TpeSettings(MethodSettings):
    """TPE's own settings: none yet. Its default evaluation limit is the thesis's GSA budget, 2·D·120 + 1, so
    that the two methods compare at equal cost. A setting added here is requested and stored; the jobs stored before
    it need a migration that writes the value they ran with (storage/stored_requests.py)."""


optuna.logging.set_verbosity(optuna.logging.WARNING)


class TreeParzenEstimator(SequentialOptimizer):
    """Proposals carry their Optuna trial number; a new best is what it reports as an accepted point."""

    _natural_end = "max_evaluations"

    def __init__(self, bounds: Sequence[tuple[float, float]], settings: OptimizerSettings,
                 start: Sequence[float] | None = None):
        settings.own(TpeSettings)  # none of its own yet; refuses another method's
        self.names = [f"x{i}" for i in range(len(bounds))]
        self.distributions: dict[str, optuna.distributions.BaseDistribution] = {
            name: optuna.distributions.FloatDistribution(low, high)
            for name, (low, high) in zip(self.names, bounds, strict=True)}
        with warnings.catch_warnings():
            # multivariate TPE is marked experimental; it models the parameters' interplay (φb against t, say).
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            sampler = optuna.samplers.TPESampler(seed=settings.seed, multivariate=True,
                                                 n_startup_trials=TPE_STARTUP_TRIALS)
        self.study = optuna.create_study(direction="minimize", sampler=sampler)
        if start is not None:
            self.study.enqueue_trial(dict(zip(self.names, (float(v) for v in start), strict=True)))
        super().__init__(bounds, settings)

    def _search(self) -> Generator[tuple[np.ndarray, dict], float, None]:
        best = np.inf
        while True:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                trial = self.study.ask(self.distributions)
            value = yield np.array([trial.params[name] for name in self.names]), {"trial": trial.number}
            self.study.tell(trial, value)
            if value < best:
                best, self._accepted = value, True
