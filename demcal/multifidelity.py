"""Two fidelities: the features of an expensive sample from many cheap simulations and a few expensive ones.

Contract: `TwoFidelitySurrogate(bounds, space).fit(low, high)` answers what `demcal.posterior` asks of a surrogate
(`demcal.surrogate.FeatureEmulator`) for the expensive fidelity. Notes in docs/bayesian.md ("Two fidelities").
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from demcal.surrogate import FeatureSpace, FeatureSurrogate, Observation


class TwoFidelitySurrogate:
    """The features of an expensive sample from many cheap simulations and a few expensive ones.

    Each feature at the high fidelity is ρ_j times the low fidelity's trend plus a discrepancy δ_j(θ) (Kennedy and
    O'Hagan's autoregressive model): the low fidelity is a `FeatureSurrogate` of the cheap observations, ρ_j the
    least-squares factor between the high observations and the low trend at their points, and δ_j a
    `FeatureSurrogate` of the residuals (at least 3 high observations of a feature; fewer, and the feature is not
    modelled). A size effect that scales a strength is ρ; one that bends it across the bounds is δ.

    It answers what `demcal.posterior` asks of a surrogate (`space`, `bounds`, `models`, `noise_variance`,
    `fitted_noise_variance`, `predict`, `failure_probability`), for the high fidelity: the noise is the
    discrepancy's (the high fidelity's scatter about ρ·low + δ), and a point is as likely to fail as either
    fidelity says."""

    MIN_HIGH_POINTS = 3

    def __init__(self, bounds: Sequence[tuple[float, float]], space: FeatureSpace, seed: int = 0):
        self.bounds = list(bounds)
        self.space = space
        self.low = FeatureSurrogate(bounds, space, seed=seed)
        self.discrepancy = FeatureSurrogate(bounds, space, seed=seed + 1, min_points=self.MIN_HIGH_POINTS)
        self.scale = np.full(len(space.names), np.nan)
        """ρ_j per feature (NaN where not modelled)."""

    @property
    def models(self) -> dict[int, object]:
        return {j: model for j, model in self.discrepancy.models.items() if j in self.low.models}

    @property
    def modelled(self) -> list[int]:
        return sorted(self.models)

    @property
    def min_points(self) -> int:
        return self.discrepancy.min_points

    @property
    def noise_variance(self) -> np.ndarray:
        return self.discrepancy.noise_variance

    @property
    def fitted_noise_variance(self) -> np.ndarray:
        return self.discrepancy.fitted_noise_variance

    @property
    def replicate_variance(self) -> np.ndarray:
        return self.discrepancy.replicate_variance

    @property
    def packing_correlation(self) -> np.ndarray:
        return self.discrepancy.packing_correlation

    @property
    def model_packings(self) -> int:
        return self.discrepancy.model_packings

    def fit(self, low: Sequence[Observation], high: Sequence[Observation]) -> "TwoFidelitySurrogate":
        self.low.fit(low)
        residuals = []
        succeeded = [o for o in high if not o.failed]
        low_mean = {j: self.low.predict(np.array([o.x for o in succeeded]), [j])[0][:, 0] if succeeded else
                    np.empty(0) for j in self.low.modelled}
        self.scale[:] = np.nan
        for j, predicted in low_mean.items():
            observed = np.array([float(o.features[j]) for o in succeeded if o.features is not None])
            finite = np.isfinite(observed)
            if finite.sum() >= self.MIN_HIGH_POINTS and float(predicted[finite] @ predicted[finite]) > 0:
                self.scale[j] = float(observed[finite] @ predicted[finite] / (predicted[finite] @ predicted[finite]))
        for k, o in enumerate(succeeded):
            features = np.full(len(self.space.names), np.nan)
            for j, predicted in low_mean.items():
                if math.isfinite(self.scale[j]):
                    features[j] = o.features[j] - self.scale[j] * predicted[k]  # type: ignore[index]
            residuals.append(Observation(o.x, features, packings=o.packings))
        # The residuals' scatter is the sample's: measured on its own features (scatter_of), not on the residuals (a
        # share of a residual near 0 is no scatter at all; before 2026-12-24 this inflated the noise tenfold).
        self.discrepancy.fit([*residuals, *(o for o in high if o.failed)], scatter_of=succeeded)
        return self

    def predict(self, x: np.ndarray, features: Sequence[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(mean, variance of the trend) at the high fidelity: ρ·μ_low + μ_δ and ρ²·v_low + v_δ."""
        which = self.modelled if features is None else list(features)
        low_mean, low_variance = self.low.predict(x, which)
        delta_mean, delta_variance = self.discrepancy.predict(x, which)
        rho = self.scale[which]
        return rho * low_mean + delta_mean, rho**2 * low_variance + delta_variance

    def failure_probability(self, x: np.ndarray, bandwidth: float = 0.1) -> np.ndarray:
        low, high = self.low.failure_probability(x, bandwidth), self.discrepancy.failure_probability(x, bandwidth)
        return 1.0 - (1.0 - low) * (1.0 - high)


def fit_surrogate(bounds: Sequence[tuple[float, float]], space: FeatureSpace, observations: Sequence[Observation],
                  low_fidelity: Sequence[Observation] = (), seed: int = 0,
                  warm_start: FeatureSurrogate | None = None) -> FeatureSurrogate | TwoFidelitySurrogate:
    """The surrogate of a calibration's sample from its observations, corrected from a cheap sample's where it has
    any: what the bayesian rounds and the final posterior both fit."""
    if low_fidelity:
        return TwoFidelitySurrogate(bounds, space, seed=seed).fit(low_fidelity, observations)
    return FeatureSurrogate(bounds, space, seed=seed, warm_start=warm_start).fit(observations)
