"""Batch Bayesian calibration: q points per round from a surrogate's posterior (`optimizer.method = "bayesian"`).

Contract (`demcal.optimizer.Optimizer`, with rounds):
- `ask_round()` returns the next round's proposals, which may be evaluated concurrently; every one must be told
  before the next call. The first rounds are a scrambled Sobol design of the bounds (the start point first), of
  `initial_points` points in all, the first `scatter_points` of them on `scatter_packings` packings
  (`Proposal.packings`), whose spread the surrogate takes as the scatter between specimens; each later round
  fits `demcal.surrogate.FeatureSurrogate` to every observation so far, samples the posterior
  (`demcal.posterior`), and picks q points among the posterior samples: the one of highest posterior density,
  then, one at a time, the sample where the surrogate is least sure relative to the noise (the sum over lab
  values of the trend's variance over the noise), each pick's predicted features added to the surrogate as if
  observed (the kriging believer), so that a round spreads over the posterior instead of piling up.
- With `low_fidelity_scale`, the first rounds are a Sobol design of `low_fidelity_points` on the cheap sample
  (`Proposal.low_fidelity`), then the design and the rounds above on the calibration's sample, with the surrogate
  `demcal.multifidelity.TwoFidelitySurrogate` of both; a cheap evaluation is never the best point.
- `tell(proposal, r2, status, observation)` records the evaluation; a failed one is an observation without
  features (the surrogate's failure estimate avoids its region), not a value.
- The search ends when the posterior's 5th, 50th and 95th percentiles of every parameter have moved by less than
  `posterior_tolerance` of its bounds' width for `stable_rounds` rounds in a row ("posterior_converged"), at the
  target R2 or at the evaluation limit. Deterministic for a seed: a round depends only on the observations of the
  rounds before it, sorted by index, so a calibration resumes by replay whatever order a round's evaluations
  finished in.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from pydantic import Field

from demcal.multifidelity import TwoFidelitySurrogate, fit_surrogate
from demcal.optimizer import LOW_FIDELITY, Acceptance, MethodSettings, OptimizerResult, OptimizerSettings, Proposal
from demcal.posterior import Posterior, PosteriorDensity, PosteriorSettings, sample_posterior
from demcal.statuses import EvaluationStatus
from demcal.surrogate import FeatureSpace, FeatureSurrogate, Observation, scale_to_unit, unit_to_bounds

POSTERIOR_CONVERGED = "posterior_converged"
TRACKED_QUANTILES = (0.05, 0.5, 0.95)
DEFAULT_BATCH_SIZE = 4
"""q where nothing sizes it (the worker sizes it by its executor: `demcal.worker.requests`)."""


class BayesianSettings(MethodSettings):
    """The batch Bayesian method's own settings."""

    batch_size: int | None = Field(None, ge=1, le=256)
    """q, the points of one round, simulated at once; default: what the executor runs at once (the local process
    budget or the Dask cluster's threads) over the simulations per point, fixed at the job's first start"""
    initial_points: int | None = Field(None, ge=1, le=1000)
    """The space-filling design before the first surrogate; default 2·D + 2, rounded up to whole rounds"""
    posterior_tolerance: float = Field(0.02, ge=0.0, le=1.0)
    """The search ends once no parameter's 5th, 50th or 95th posterior percentile moves by more than this share of
    its bounds for stable_rounds rounds in a row; 0 never ends for it"""
    stable_rounds: int = Field(2, ge=1, le=100)
    """Rounds in a row the posterior must stay within posterior_tolerance"""
    scatter_points: int = Field(2, ge=0, le=64)
    """How many of the design's first points are simulated on scatter_packings packings: their spread is how much
    another specimen moves each feature, the noise a lab specimen has about the model and which one packing per
    point cannot measure (0: none; with sample.replicates ≥ scatter_packings every point measures it anyway)"""
    scatter_packings: int = Field(3, ge=2, le=16)
    """The packings of each scatter point: the sample's own and scatter_packings − 1 of its own"""
    low_fidelity_scale: float | None = Field(None, gt=0.0, lt=1.0)
    """Two fidelities: the cheap sample is the calibration's, every dimension times this (the same spheres, so
    about scale³ of their number, and the same height/width). Its `low_fidelity_points` come first, then the
    design and the rounds at the calibration's sample, whose surrogate is ρ times the cheap sample's trend plus a
    discrepancy (`demcal.multifidelity`). None: one fidelity"""
    low_fidelity_points: int = Field(24, ge=3, le=1000)
    """With low_fidelity_scale: the cheap sample's space-filling design, rounded up to whole rounds"""

    def default_max_evaluations(self, dimensions: int) -> int:
        """The designs and 20 points per parameter after them (the posterior usually settles well before)."""
        return self.low_fidelity_design_size() + self.initial_design(dimensions) + 20 * dimensions

    def sized_for(self, parallel_simulations: int, simulations_per_point: int) -> "BayesianSettings":
        if self.batch_size is not None:
            return self
        return self.model_copy(update={"batch_size": max(1, parallel_simulations // simulations_per_point)})

    def points_per_round(self) -> int:
        return self.round_size()

    def scatter_packings_of(self, design_index: int) -> tuple[int, ...]:
        """The packings of the design's point `design_index` (by index; () where it is not a scatter point): the
        sample's own (0) and scatter_packings − 1 that no other scatter point runs on. Packings, not points, are what
        measure how one packing differs from another: scatter points on the same few packings would measure those
        packings' own differences again at every point."""
        if design_index >= self.scatter_points:
            return ()
        others = self.scatter_packings - 1
        return (0, *range(1 + design_index * others, 1 + (design_index + 1) * others))

    def extra_point_packings(self, replicates: int) -> int:
        return self.scatter_points * max(0, self.scatter_packings - replicates)

    def round_size(self) -> int:
        return self.batch_size or DEFAULT_BATCH_SIZE

    def design_size(self, dimensions: int) -> int:
        return self._whole_rounds(self.initial_design(dimensions))

    def low_fidelity_design_size(self) -> int:
        return self._whole_rounds(self.low_fidelity_points) if self.low_fidelity_scale else 0

    def cheap_sample(self) -> tuple[float, int] | None:
        return (self.low_fidelity_scale, self.low_fidelity_design_size()) if self.low_fidelity_scale else None

    def _whole_rounds(self, points: int) -> int:
        q = self.round_size()
        return max(q, math.ceil(points / q) * q)

    def initial_design(self, dimensions: int) -> int:
        """The design's points as asked: `initial_points`, or 2·D + 2 (D + 1 after a cheap sample's design, whose
        trend the expensive points correct rather than learn)."""
        return self.initial_points or (dimensions + 1 if self.low_fidelity_scale else 2 * dimensions + 2)


class BatchBayesianCalibration:
    models_features = True
    """Told each evaluation's `Observation`, and built with the lab tests' `FeatureSpace`."""

    def __init__(self, bounds: Sequence[tuple[float, float]], settings: OptimizerSettings,
                 start: Sequence[float] | None = None, features: FeatureSpace | None = None):
        if features is None:
            raise ValueError("the bayesian method needs the lab tests' features")
        self.bounds = [(float(low), float(high)) for low, high in bounds]
        if any(low >= high for low, high in self.bounds):
            raise ValueError("every lower bound must be below its upper bound")
        self.settings = settings
        self.own = settings.own(BayesianSettings)
        self.batch_size = self.own.round_size()
        self.space = features
        design = sobol_points(len(self.bounds), self.own.design_size(len(self.bounds)), [settings.seed, 3])
        self.design = unit_to_bounds(design, self.bounds)
        if start is not None:
            self.design[0] = np.asarray(start, dtype=float)
        cheap = sobol_points(len(self.bounds), self.own.low_fidelity_design_size(), [settings.seed, 7])
        self.low_fidelity_design = unit_to_bounds(cheap, self.bounds)
        """The cheap sample's points, before everything else (none with one fidelity)."""
        self.observations: dict[int, Observation] = {}
        self.low_fidelity_observations: dict[int, Observation] = {}
        self.evaluations = 0
        self.rounds = 0
        self.best_x: tuple[float, ...] | None = None
        self.best_r2 = math.inf
        self.pending: dict[int, Proposal] = {}
        self._queue: list[Proposal] = []
        self._stop_reason: str | None = None
        self.posterior: Posterior | None = None
        self.surrogate: FeatureSurrogate | TwoFidelitySurrogate | None = None
        self._tracked: list[np.ndarray] = []
        self._stable = 0

    # -- the protocol --------------------------------------------------------------------------------------------
    def ask_round(self) -> list[Proposal]:
        if self.pending:
            raise RuntimeError(f"evaluations {sorted(self.pending)} were asked and not told")
        if self._stop_reason is None and self.evaluations >= self.settings.max_evaluations:
            self._stop_reason = "max_evaluations"
        if self._stop_reason is not None:
            return []
        points = self._next_points()
        if not points:
            return []
        room = self.settings.max_evaluations - self.evaluations
        low_fidelity = self.evaluations < len(self.low_fidelity_design)
        fields = {"round": float(self.rounds), **({LOW_FIDELITY: 1.0} if low_fidelity else {})}
        # The scatter points are the first of the calibration's own sample: the scatter of the sample it answers for.
        first_design_index = len(self.low_fidelity_design)
        proposals = [Proposal(index, tuple(float(v) for v in x), dict(fields),
                              self.own.scatter_packings_of(index - first_design_index) if not low_fidelity else (),
                              low_fidelity)
                     for index, x in enumerate(points[:room], start=self.evaluations)]
        self.rounds += 1
        self.pending = {p.evaluation_index: p for p in proposals}
        return proposals

    def ask(self) -> Proposal | None:
        """One proposal at a time, for callers that evaluate sequentially: the current round's, in order."""
        if not self._queue:
            if self.pending:
                raise RuntimeError(f"evaluations {sorted(self.pending)} were asked and not told")
            self._queue = self.ask_round()
        if not self._queue:
            return None
        return self._queue.pop(0)

    def tell(self, proposal: Proposal, r2: float, status: EvaluationStatus = EvaluationStatus.SUCCEEDED,
             observation: Observation | None = None) -> Acceptance | None:
        if self.pending.pop(proposal.evaluation_index, None) is None:
            raise RuntimeError(f"evaluation {proposal.evaluation_index} was not asked")
        self.evaluations += 1
        if proposal.low_fidelity:  # the cheap sample's R2 is not the calibration's: it informs, never competes
            if observation is not None:
                self.low_fidelity_observations[proposal.evaluation_index] = observation
            return None
        if observation is not None:  # None: nothing known of its curves (stopped early)
            self.observations[proposal.evaluation_index] = observation
        improved = status == EvaluationStatus.SUCCEEDED and r2 < self.best_r2
        if improved:
            self.best_r2, self.best_x = float(r2), proposal.x
        if self.best_r2 <= self.settings.target_r2:
            self._stop_reason = "converged"
        return Acceptance(proposal.evaluation_index, proposal.x, float(r2), proposal.fields) if improved else None

    def rejection_bound(self, proposal: Proposal) -> float | None:
        return None

    def stop(self, reason: str) -> None:
        self._stop_reason = self._stop_reason or reason

    def result(self) -> OptimizerResult:
        best_x = self.best_x if self.best_x is not None else tuple(math.nan for _ in self.bounds)
        return OptimizerResult(best_x, float(self.best_r2), self.evaluations, self._stop_reason or "not finished")

    # -- the rounds ----------------------------------------------------------------------------------------------
    def _next_points(self) -> list[np.ndarray]:
        cheap = len(self.low_fidelity_design)
        if self.evaluations < cheap:
            return list(self.low_fidelity_design[self.evaluations:self.evaluations + self.batch_size])
        if self.evaluations - cheap < len(self.design):
            return list(self.design[self.evaluations - cheap:self.evaluations - cheap + self.batch_size])
        ordered = [self.observations[i] for i in sorted(self.observations)]
        low = [self.low_fidelity_observations[i] for i in sorted(self.low_fidelity_observations)]
        surrogate = fit_surrogate(self.bounds, self.space, ordered, low, self.settings.seed,
                                  self.surrogate if isinstance(self.surrogate, FeatureSurrogate) else None)
        self.surrogate = surrogate
        posterior = sample_posterior(surrogate, PosteriorSettings(seed=self.settings.seed + self.rounds))
        if posterior is None:  # nothing modelled yet (too many failures): more of a space-filling design
            extra = sobol_points(len(self.bounds), self.batch_size, [self.settings.seed, 5, self.rounds])
            return list(unit_to_bounds(extra, self.bounds))
        self.posterior = posterior
        if self._posterior_settled(posterior):
            self._stop_reason = POSTERIOR_CONVERGED
            return []
        return select_batch(surrogate, posterior, self.batch_size)

    def _posterior_settled(self, posterior: Posterior) -> bool:
        widths = np.array([high - low for low, high in self.bounds])
        tracked = np.quantile(posterior.samples, TRACKED_QUANTILES, axis=0) / widths
        if self._tracked:
            change = float(np.max(np.abs(tracked - self._tracked[-1])))
            self._stable = self._stable + 1 if change < self.own.posterior_tolerance else 0
        self._tracked.append(tracked)
        return self._stable >= self.own.stable_rounds


def select_batch(surrogate: FeatureSurrogate | TwoFidelitySurrogate, posterior: Posterior, q: int) -> list[np.ndarray]:
    """q points among the posterior samples: its mode, then the kriging believer on the surrogate's uncertainty."""
    from threadpoolctl import threadpool_limits

    # One BLAS thread, as the fits and the posterior: a round must be the same on replay, and a multi-threaded
    # reduction need not be bit-for-bit the same from one run to the next.
    with threadpool_limits(limits=1):
        return _select_batch(surrogate, posterior, q)


def _select_batch(surrogate: FeatureSurrogate | TwoFidelitySurrogate, posterior: Posterior,
                  q: int) -> list[np.ndarray]:
    density = PosteriorDensity(surrogate)
    density.birge_ratio = posterior.birge_ratio
    candidates = np.unique(posterior.samples, axis=0)
    chosen = [np.asarray(posterior.maximum, dtype=float)]
    believer = _Believer(surrogate, density.features)
    believer.add(chosen[0])
    noise = density.birge_ratio * density.noise
    for _ in range(1, q):
        variance = believer.variance(candidates)  # n × features
        information = (variance[:, density.columns] / noise[density.columns]).sum(axis=1)
        # Ties (a surrogate sure everywhere) go to the candidate farthest from what is chosen already.
        u = scale_to_unit(candidates, surrogate.bounds)
        far = np.min(np.linalg.norm(u[:, None, :] - scale_to_unit(np.array(chosen), surrogate.bounds)[None],
                                    axis=2), axis=1)
        pick = candidates[int(np.argmax(information + 1e-3 * far))]
        chosen.append(pick)
        believer.add(pick)
    return chosen


class _Believer:
    """The surrogate's Gaussian processes with their fitted kernels, conditioned on pretended observations at their
    own predicted mean: only the variance changes, which is all the batch's later picks need."""

    def __init__(self, surrogate: FeatureSurrogate | TwoFidelitySurrogate, features: list[int]):
        self.surrogate, self.features = surrogate, features
        self.models = {j: surrogate.models[j] for j in features}
        self.extra: list[np.ndarray] = []

    def add(self, x: np.ndarray) -> None:
        self.extra.append(np.asarray(x, dtype=float))
        from sklearn.gaussian_process import GaussianProcessRegressor

        u_extra = scale_to_unit(np.array(self.extra), self.surrogate.bounds)
        for j in self.features:
            base = self.surrogate.models[j]
            # In the base model's normalised units, so that its fitted kernel (white noise included) applies as is.
            y_extra = (base.predict(u_extra) - base._y_train_mean) / base._y_train_std  # type: ignore[attr-defined]
            model = GaussianProcessRegressor(base.kernel_, optimizer=None, normalize_y=False)  # type: ignore
            model.fit(np.vstack([base.X_train_, u_extra]),  # type: ignore[attr-defined]
                      np.concatenate([base.y_train_, y_extra]))  # type: ignore[attr-defined]
            self.models[j] = model

    def variance(self, x: np.ndarray) -> np.ndarray:
        u = scale_to_unit(x, self.surrogate.bounds)
        columns = []
        for j in self.features:
            _, std = self.models[j].predict(u, return_std=True)  # type: ignore[attr-defined]
            scale = float(self.surrogate.models[j]._y_train_std) ** 2  # type: ignore[attr-defined]
            columns.append(np.maximum(std**2 * scale - self.surrogate.fitted_noise_variance[j], 0.0))
        return np.array(columns).T


def sobol_points(dimensions: int, count: int, seed: list[int]) -> np.ndarray:
    """The first `count` points of a scrambled Sobol sequence in the unit cube (drawn as the next power of two,
    which is what SciPy's balance properties ask for, so that no warning is printed at every start)."""
    from scipy.stats import qmc  # here, not at import: scipy.stats costs the API a second at start

    sobol = qmc.Sobol(dimensions, scramble=True, seed=np.random.default_rng(seed))
    return sobol.random_base2(max(0, math.ceil(math.log2(max(count, 1)))))[:count]
