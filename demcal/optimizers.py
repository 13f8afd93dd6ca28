"""The search methods a calibration may choose (`optimizer.method`), all behind `demcal.optimizer.Optimizer`."""

from __future__ import annotations

from typing import Callable, Sequence

from demcal.annealing import GeneralizedSimulatedAnnealing
from demcal.bayes import BatchBayesianCalibration
from demcal.optimizer import Optimizer, OptimizerSettings
from demcal.surrogate import FeatureSpace
from demcal.tpe import TreeParzenEstimator

OptimizerFactory = Callable[[Sequence[tuple[float, float]], OptimizerSettings, Sequence[float] | None], Optimizer]
"""(bounds, settings, start) → an optimizer."""

OPTIMIZERS: dict[str, OptimizerFactory] = {
    "gsa": GeneralizedSimulatedAnnealing,
    "tpe": TreeParzenEstimator,
    "bayesian": BatchBayesianCalibration,
}


def create_optimizer(settings: OptimizerSettings, bounds: Sequence[tuple[float, float]],
                     start: Sequence[float] | None = None, features: FeatureSpace | None = None) -> Optimizer:
    """The method `settings.method`; `features` (the lab tests' features) goes to the methods that model them."""
    if settings.method not in OPTIMIZERS:
        raise ValueError(f"unknown optimizer method {settings.method!r}; known: {', '.join(OPTIMIZERS)}")
    factory = OPTIMIZERS[settings.method]
    if getattr(factory, "models_features", False):
        return factory(bounds, settings, start, features=features)  # type: ignore[call-arg]
    return factory(bounds, settings, start)
