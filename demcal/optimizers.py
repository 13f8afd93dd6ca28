"""The search methods a calibration may choose (`optimizer.method`), all behind `demcal.optimizer.Optimizer`."""

from __future__ import annotations

from typing import Callable, Sequence

from demcal.annealing import GeneralizedSimulatedAnnealing
from demcal.optimizer import Optimizer, OptimizerSettings
from demcal.tpe import TreeParzenEstimator

OptimizerFactory = Callable[[Sequence[tuple[float, float]], OptimizerSettings, Sequence[float] | None], Optimizer]
"""(bounds, settings, start) → an optimizer."""

OPTIMIZERS: dict[str, OptimizerFactory] = {
    "gsa": GeneralizedSimulatedAnnealing,
    "tpe": TreeParzenEstimator,
}


def create_optimizer(settings: OptimizerSettings, bounds: Sequence[tuple[float, float]],
                     start: Sequence[float] | None = None) -> Optimizer:
    if settings.method not in OPTIMIZERS:
        raise ValueError(f"unknown optimizer method {settings.method!r}; known: {', '.join(OPTIMIZERS)}")
    return OPTIMIZERS[settings.method](bounds, settings, start)
