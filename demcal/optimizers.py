"""The search methods a calibration may choose (`optimizer.method`): name → optimizer class + its settings type.

A method is one module that defines its optimizer (a `demcal.optimizer.Optimizer` built from the bounds, the
`OptimizerSettings` and a start point) and its own settings (a `demcal.optimizer.MethodSettings`), plus one entry
here. The API's `optimizer` object (service/optimizer_schemas.py), the stored request (storage/stored_requests.py),
the worker's reading of it and the CLI's `--method` choices all derive from `OPTIMIZERS`; docs/extending.md shows
the recipe.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

from demcal.annealing import AnnealingSettings, GeneralizedSimulatedAnnealing
from demcal.bayes import BatchBayesianCalibration, BayesianSettings
from demcal.optimizer import MethodSettings, Optimizer, OptimizerSettings
from demcal.surrogate import FeatureSpace
from demcal.tpe import TpeSettings, TreeParzenEstimator

OptimizerFactory = Callable[[Sequence[tuple[float, float]], OptimizerSettings, Sequence[float] | None], Optimizer]
"""(bounds, settings, start) → an optimizer; it reads its own settings with `settings.own(ItsSettings)`."""


@dataclass(frozen=True)
class OptimizerMethod:
    """One registered method."""

    optimizer: OptimizerFactory
    settings: type[MethodSettings]
    """Its own settings: the fields of the request's `optimizer` object beyond the common ones."""
    summary: str
    """One line for the API's documentation and the CLI's help."""


DEFAULT_METHOD = "gsa"
"""The method of a request that names none: the thesis's."""

OPTIMIZERS: dict[str, OptimizerMethod] = {
    "gsa": OptimizerMethod(GeneralizedSimulatedAnnealing, AnnealingSettings,
                           "Generalized Simulated Annealing (the thesis's, scipy's dual_annealing without local "
                           "search)"),
    "tpe": OptimizerMethod(TreeParzenEstimator, TpeSettings,
                           "Optuna's tree-structured Parzen estimator, which ranks values instead of comparing them "
                           "and so is less led astray by a noisy one"),
    "bayesian": OptimizerMethod(BatchBayesianCalibration, BayesianSettings,
                                "rounds of batch_size points from a Gaussian-process surrogate's posterior, "
                                "simulated at once, until the posterior settles (docs/bayesian.md)"),
}


def optimizer_method(name: str) -> OptimizerMethod:
    """The registered method `name`; a ValueError that names it and the known ones otherwise."""
    if name not in OPTIMIZERS:
        raise ValueError(f"unknown optimizer method {name!r}; known: {', '.join(OPTIMIZERS)}")
    return OPTIMIZERS[name]


def methods_with_setting(field: str) -> list[str]:
    """The methods whose own settings a request may set `field` in."""
    return [name for name, method in OPTIMIZERS.items() if field in method.settings.requested_fields()]


def create_optimizer(settings: OptimizerSettings, bounds: Sequence[tuple[float, float]],
                     start: Sequence[float] | None = None, features: FeatureSpace | None = None) -> Optimizer:
    """The method `settings.method`; `features` (the lab tests' features) goes to the methods that model them
    (`models_features` on their class)."""
    factory = optimizer_method(settings.method).optimizer
    if getattr(factory, "models_features", False):
        return factory(bounds, settings, start, features=features)  # type: ignore[call-arg]
    return factory(bounds, settings, start)
