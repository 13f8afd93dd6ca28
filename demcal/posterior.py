"""The posterior over the free parameters, from the surrogate and a likelihood whose variance is the learned noise.

Contract: `sample_posterior(surrogate, settings)` returns a `Posterior` (weighted samples within the bounds, their
credible intervals, correlations and the predictive band of every lab feature), or None when no lab feature is
modelled yet. Deterministic for `settings.seed`.

The likelihood: the lab values y are the model's trend μ(θ) plus their noise, y ~ N(μ(θ), κ·Σ + diag v(θ)), with
Σ the learned noise (`FeatureSurrogate.noise_variance` on its diagonal; where the packing scatter is measured, its
share correlated between the values of one lab specimen and, through the model's own packings, between all) and v
the trend's own variance where the surrogate is unsure. κ ≥ 1 is the Birge ratio: where even the best θ misses the
lab values by more than their noise (a model that cannot match the rock), the noise is scaled up until it does not,
so the intervals widen with the misfit instead of shrinking around a wrong answer. The prior is uniform within the
bounds; the chance that a simulation fails there (`FeatureSurrogate.failure_probability`) multiplies it.

Sampling is adaptive importance sampling: a scrambled Sobol design of the unit cube, then proposals from a
defensive mixture of the uniform and a Student t fitted to the weighted samples so far. Notes in docs/bayesian.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from demcal.surrogate import COMPRESSION_FEATURES, FeatureEmulator, unit_to_bounds

CREDIBLE_LEVELS = (0.5, 0.9, 0.95)
TRADE_OFF_CORRELATION = 0.7
"""|correlation| above which two parameters are said to trade off."""


@dataclass(frozen=True)
class PosteriorSettings:
    samples: int = 1000
    """Posterior samples kept (resampled from the weighted draws)."""
    draws_per_stage: int = 4096
    stages: int = 3
    """Proposal refinements after the Sobol design."""
    seed: int = 0


@dataclass(frozen=True)
class CredibleInterval:
    lower: float
    upper: float
    share_of_bounds: float


@dataclass(frozen=True)
class FeatureBand:
    """The posterior-predictive band of one lab value: what a new specimen would show, given the posterior."""

    name: str
    lab_value: float
    median: float
    lower: float
    upper: float
    """The 95 % band."""

    @property
    def covers_lab(self) -> bool:
        return self.lower <= self.lab_value <= self.upper


@dataclass(frozen=True)
class Posterior:
    names: tuple[str, ...]
    samples: np.ndarray
    """S × D, the calibration's units, equally weighted."""
    mean: dict[str, float]
    median: dict[str, float]
    std: dict[str, float]
    intervals: dict[str, dict[str, CredibleInterval]]
    """Per parameter, per level ("50", "90", "95"): the central credible interval."""
    correlation: np.ndarray
    effective_sample_size: float
    birge_ratio: float
    """κ, the noise's scale factor (1: the best fit is within the learned noise)."""
    maximum: tuple[float, ...]
    """The sample of highest posterior density."""
    bands: list[FeatureBand] = field(default_factory=list)
    trade_offs: list[str] = field(default_factory=list)
    information: dict[str, dict[str, float]] = field(default_factory=dict)
    """Per parameter: the share of its information at the posterior median that each lab value carries (the
    largest INFORMATION_SHOWN, `information_shares`): which tests pin it, and so which would narrow it."""
    single_specimens: dict[str, tuple[str, float]] = field(default_factory=dict)
    """Per parameter that one lab specimen pins (at least SINGLE_SPECIMEN_SHARE of its information) and that is the
    only specimen of its test ("σ3 = 10 MPa", "Brazilian"): that test and the share. Such a specimen's packing is
    read as the parameter: an outlier specimen moves the answer, and nothing in the fit can show it."""
    specimen_noise_share: dict[str, float] = field(default_factory=dict)
    """Per kind of compression feature ("peak_deviatoric_stress_mpa", …) where the packing scatter was measured: a
    lab specimen's noise about the model, √((1 + 1/M)·s²), as a share of the lab's value (the root mean square over
    the σ3 that have it). What a prediction of an unseen test adds to the spread of its draws."""

    def to_dict(self, max_samples: int = 400) -> dict:
        step = max(1, len(self.samples) // max_samples)
        return {
            "parameters": list(self.names),
            "mean": self.mean, "median": self.median, "std": self.std,
            "intervals": {name: {level: vars(interval) for level, interval in levels.items()}
                          for name, levels in self.intervals.items()},
            "correlation": self.correlation.round(4).tolist(),
            "effective_sample_size": round(self.effective_sample_size, 1),
            "birge_ratio": self.birge_ratio,
            "maximum": dict(zip(self.names, self.maximum, strict=True)),
            "samples": self.samples[::step].tolist(),
            "bands": [{**vars(band), "covers_lab": band.covers_lab} for band in self.bands],
            "trade_offs": self.trade_offs,
            "information": self.information,
            "single_specimens": {name: {"test": test, "share": share}
                                 for name, (test, share) in self.single_specimens.items()},
            "specimen_noise_share": self.specimen_noise_share,
        }


def evenly_spaced_draws(served: dict, count: int) -> list[dict[str, float]]:
    """`count` of a posterior's equally weighted samples as `Posterior.to_dict` serves them, evenly spaced through
    them, each as a point by parameter name (at most as many as it has)."""
    samples, names = served["samples"], served["parameters"]
    step = len(samples) / count
    return [dict(zip(names, samples[int(k * step)], strict=True)) for k in range(min(count, len(samples)))]


SENSITIVITY_STEP = 0.01
"""The finite difference of `PosteriorDensity.trend_slopes`, as a share of each parameter's bounds."""


class PosteriorDensity:
    """log p(θ | lab) up to a constant, for points in the calibration's units."""

    def __init__(self, surrogate: FeatureEmulator):
        self.surrogate = surrogate
        space = surrogate.space
        observed = [i for i, j in enumerate(space.lab_feature) if j in surrogate.models]
        self.lab_values = space.lab_values[observed]
        self.features = sorted({int(space.lab_feature[i]) for i in observed})
        column = {j: c for c, j in enumerate(self.features)}
        self.columns = np.array([column[int(space.lab_feature[i])] for i in observed], dtype=int)
        self.specimens = space.lab_specimen[observed] if space.lab_specimen is not None else np.arange(len(observed))
        """Per lab value: the lab specimen it was read off (values of one specimen share its scatter)."""
        self.noise = surrogate.noise_variance[self.features] if self.features else np.empty(0)
        """Per modelled feature: one lab value's noise variance (the diagonal of `noise_covariance`)."""
        self.noise_covariance = self._noise_covariance(np.array(observed, dtype=int))
        """Lab values × lab values, or None where the noise is independent between lab values."""
        self.birge_ratio = 1.0

    def _noise_covariance(self, observed: np.ndarray) -> np.ndarray | None:
        """The packing scatter's share of the noise, correlated: two values of one lab specimen share its packing,
        and every lab value shares the model's M packings, whose bias is 1/M of a specimen's variance."""
        surrogate, space = self.surrogate, self.surrogate.space
        scatter = np.nan_to_num(np.asarray(surrogate.replicate_variance, dtype=float), nan=0.0)
        if not len(observed) or not np.any(scatter > 0):
            return None
        feature, specimen = space.lab_feature[observed], self.specimens
        sd = np.sqrt(scatter[feature])
        shared = 1.0 / surrogate.model_packings + (specimen[:, None] == specimen[None, :])
        covariance = np.outer(sd, sd) * surrogate.packing_correlation[np.ix_(feature, feature)] * shared
        # The other noise (the residuals about the trend, the lab's own scatter, the resolution) where it is larger.
        diagonal = surrogate.noise_variance[feature]
        return covariance + np.diag(np.maximum(diagonal - np.diag(covariance), 0.0))

    @property
    def empty(self) -> bool:
        return not len(self.lab_values)

    def _residuals(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(residual, the trend's variance) of every lab value at points x: n × lab values each."""
        mean, variance = self.surrogate.predict(x, self.features)
        return self.lab_values - mean[:, self.columns], variance[:, self.columns]

    def _chi_square_and_log_determinant(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        residual, trend_variance = self._residuals(x)
        if self.noise_covariance is None:
            total = np.maximum(self.birge_ratio * self.noise[self.columns] + trend_variance, 1e-300)
            return (residual**2 / total).sum(axis=1), np.log(2 * math.pi * total).sum(axis=1)
        covariance = self.birge_ratio * self.noise_covariance[None] + \
            trend_variance[:, :, None] * np.eye(len(self.lab_values))[None]
        solved = np.linalg.solve(covariance, residual[:, :, None])[:, :, 0]
        _, log_determinant = np.linalg.slogdet(2 * math.pi * covariance)
        return (residual * solved).sum(axis=1), log_determinant

    def trend_slopes(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """At one point x: (lab values × parameters, the slope of each lab value's trend along each parameter, by
        central differences of SENSITIVITY_STEP of its bounds, kept within them; lab values × parameters, the
        trend's variance there, the mean of the two ends')."""
        bounds = np.array(self.surrogate.bounds, dtype=float)
        step = SENSITIVITY_STEP * (bounds[:, 1] - bounds[:, 0])
        slopes, variances = [], []
        for k in range(len(x)):
            up, down = x.copy(), x.copy()
            up[k], down[k] = min(x[k] + step[k], bounds[k, 1]), max(x[k] - step[k], bounds[k, 0])
            residual, variance = self._residuals(np.array([down, up]))
            # The residuals are lab − trend: their drop from down to up is the trend's rise.
            slopes.append((residual[0] - residual[1]) / (up[k] - down[k]))
            variances.append(0.5 * (variance[0] + variance[1]))
        return np.array(slopes).T, np.array(variances).T

    def chi_square(self, x: np.ndarray) -> np.ndarray:
        return self._chi_square_and_log_determinant(x)[0]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        chi_square, log_determinant = self._chi_square_and_log_determinant(x)
        success = 1.0 - self.surrogate.failure_probability(x)
        return -0.5 * (chi_square + log_determinant) + np.log(np.maximum(success, 1e-12))

    def calibrate_noise_scale(self, x: np.ndarray) -> float:
        """Set κ from the best of the points x: 1 unless the best fit's χ² exceeds its 95th percentile."""
        self.birge_ratio = 1.0
        dof = len(self.lab_values) - len(self.surrogate.bounds)
        if dof >= 1:
            # Scaled only past what chance explains: the best fit's χ² against the 95th percentile of χ²(dof).
            from scipy.stats import chi2

            self.birge_ratio = max(1.0, float(np.min(self.chi_square(x))) / float(chi2.ppf(0.95, dof)))
        return self.birge_ratio


def _weighted_quantile(values: np.ndarray, weights: np.ndarray, q: float) -> float:
    order = np.argsort(values)
    cumulative = np.cumsum(weights[order])
    cumulative /= cumulative[-1]
    return float(np.interp(q, cumulative - 0.5 * weights[order] / weights.sum(), values[order]))


def sample_posterior(surrogate: FeatureEmulator, settings: PosteriorSettings = PosteriorSettings(),
                     names: Sequence[str] | None = None) -> Posterior | None:
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):  # as `FeatureSurrogate.fit`: small matrices, and the cores are Yade's
        return _sample_posterior(surrogate, settings, names)


def _sample_posterior(surrogate: FeatureEmulator, settings: PosteriorSettings,
                      names: Sequence[str] | None) -> Posterior | None:
    density = PosteriorDensity(surrogate)
    if density.empty:
        return None
    bounds = surrogate.bounds
    dimensions = len(bounds)
    names = tuple(names) if names is not None else tuple(f"x{k}" for k in range(dimensions))
    rng = np.random.default_rng([settings.seed, 11])
    from scipy.stats import qmc  # here, not at import: scipy.stats costs the API a second at start

    sobol = qmc.Sobol(dimensions, scramble=True, seed=rng)
    u = sobol.random(settings.draws_per_stage)
    density.calibrate_noise_scale(unit_to_bounds(u, bounds))
    log_weight = density(unit_to_bounds(u, bounds))
    for _ in range(settings.stages):
        weight = _normalised(log_weight)
        centre, covariance = _proposal_moments(u, weight)
        u, log_proposal = _defensive_t_draws(rng, centre, 1.5**2 * covariance, settings.draws_per_stage)
        log_weight = density(unit_to_bounds(u, bounds)) - log_proposal
    weight = _normalised(log_weight)
    ess = float(1.0 / np.sum(weight**2))
    x = unit_to_bounds(u, bounds)
    # Systematic resampling: equally weighted samples, deterministic for the generator.
    positions = (rng.uniform() + np.arange(settings.samples)) / settings.samples
    chosen = np.minimum(np.searchsorted(np.cumsum(weight), positions), len(weight) - 1)
    samples = x[chosen]
    intervals: dict[str, dict[str, CredibleInterval]] = {}
    for k, name in enumerate(names):
        width = bounds[k][1] - bounds[k][0]
        intervals[name] = {}
        for level in CREDIBLE_LEVELS:
            low = _weighted_quantile(x[:, k], weight, 0.5 - level / 2)
            high = _weighted_quantile(x[:, k], weight, 0.5 + level / 2)
            intervals[name][f"{round(100 * level)}"] = CredibleInterval(low, high, (high - low) / width)
    mean = weight @ x
    median = np.array([_weighted_quantile(x[:, k], weight, 0.5) for k in range(dimensions)])
    deviation = x - mean
    covariance = (weight[:, None] * deviation).T @ deviation
    std = np.sqrt(np.maximum(np.diag(covariance), 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        correlation = np.nan_to_num(covariance / np.outer(std, std))
    log_density = density(samples)
    maximum = tuple(float(v) for v in samples[int(np.argmax(log_density))])
    trade_offs = [
        f"{names[a]} and {names[b]} trade off (posterior correlation {correlation[a, b]:+.2f}): the lab tests pin a "
        f"combination of the two more than either alone"
        for a in range(dimensions) for b in range(a + 1, dimensions)
        if abs(correlation[a, b]) >= TRADE_OFF_CORRELATION]
    return Posterior(
        names=names, samples=samples,
        mean={n: float(v) for n, v in zip(names, mean, strict=True)},
        median={n: float(v) for n, v in zip(names, median, strict=True)},
        std={n: float(v) for n, v in zip(names, std, strict=True)},
        intervals=intervals, correlation=correlation, effective_sample_size=ess,
        birge_ratio=density.birge_ratio, maximum=maximum,
        bands=predictive_bands(density, samples, rng), trade_offs=trade_offs,
        **information_shares(density, median, names),
        specimen_noise_share=specimen_noise_share(surrogate))


INFORMATION_SHOWN = 3


SINGLE_SPECIMEN_SHARE = 0.6
"""A parameter with at least this share of its information from one lab specimen rests on that specimen."""


def information_shares(density: PosteriorDensity, x: np.ndarray, names: Sequence[str]) -> dict[str, dict]:
    """`Posterior.information` and `Posterior.single_specimens` at x. A lab value's share of a parameter's Fisher
    information is J²/σ² over their sum (J the surrogate trend's slope, σ² the lab value's noise: the diagonal of
    the likelihood's variance). A parameter that one noisy value pins is loose for that reason, and a better
    measure of that value (more specimens, a larger sample) is what narrows it."""
    slopes, trend_variance = density.trend_slopes(x)
    if density.noise_covariance is not None:
        noise = density.birge_ratio * np.diag(density.noise_covariance)
    else:
        noise = density.birge_ratio * density.noise[density.columns]
    space = density.surrogate.space
    value_names = [space.names[density.features[c]] for c in density.columns]
    tests = [name.split(":")[0] for name in value_names]  # "σ3 = 10 MPa", "Brazilian"
    specimens = density.specimens
    specimens_of_test = {test: len({s for s, t in zip(specimens, tests, strict=True) if t == test}) for test in tests}
    shares: dict[str, dict[str, float]] = {}
    single: dict[str, tuple[str, float]] = {}
    for k, name in enumerate(names):
        information = slopes[:, k] ** 2 / np.maximum(noise + trend_variance[:, k], 1e-300)
        total = float(information.sum())
        if total <= 0 or not math.isfinite(total):
            continue
        by_name: dict[str, float] = {}
        for value_name, value in zip(value_names, information, strict=True):  # two specimens of one σ3: one name
            by_name[value_name] = by_name.get(value_name, 0.0) + float(value) / total
        largest = sorted(by_name.items(), key=lambda item: -item[1])[:INFORMATION_SHOWN]
        shares[name] = {value_name: round(share, 3) for value_name, share in largest}
        by_specimen: dict[int, float] = {}
        for specimen, value in zip(specimens, information, strict=True):
            by_specimen[int(specimen)] = by_specimen.get(int(specimen), 0.0) + float(value) / total
        specimen, share = max(by_specimen.items(), key=lambda item: item[1])
        test = tests[list(specimens).index(specimen)]
        if share >= SINGLE_SPECIMEN_SHARE and specimens_of_test[test] == 1:
            single[name] = (test, round(share, 3))
    return {"information": shares, "single_specimens": single}


def specimen_noise_share(surrogate: FeatureEmulator) -> dict[str, float]:
    """`Posterior.specimen_noise_share`, from the surrogate's measured packing scatter."""
    space, shares = surrogate.space, {}
    scatter, levels = np.asarray(surrogate.replicate_variance, dtype=float), space.lab_levels()
    for kind in COMPRESSION_FEATURES:
        squares = []
        for j, name in enumerate(space.names):
            if name.endswith(f": {kind}") and math.isfinite(scatter[j]) and math.isfinite(levels[j]) and levels[j]:
                squares.append((1 + 1 / surrogate.model_packings) * scatter[j] / levels[j] ** 2)
        if squares:
            shares[kind] = math.sqrt(float(np.mean(squares)))
    return shares


def predictive_bands(density: PosteriorDensity, samples: np.ndarray, rng: np.random.Generator) -> list[FeatureBand]:
    """For every lab value: the 95 % band of trend + a specimen's scatter over the posterior samples."""
    surrogate = density.surrogate
    mean, variance = surrogate.predict(samples, density.features)
    total = density.birge_ratio * density.noise + variance
    draws = mean + rng.standard_normal(mean.shape) * np.sqrt(total)
    space = surrogate.space
    bands = []
    for value, column in zip(density.lab_values, density.columns, strict=True):
        feature = density.features[column]
        low, median, high = np.quantile(draws[:, column], [0.025, 0.5, 0.975])
        bands.append(FeatureBand(space.names[feature], float(value), float(median), float(low), float(high)))
    return bands


MIN_PROPOSAL_SD = 0.01
"""The proposal's smallest spread per parameter, as a share of its bounds: a posterior sharper than the draws
(one draw carrying all the weight) is approached in stages instead of collapsing onto that draw."""


def _proposal_moments(u: np.ndarray, weight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    centre = weight @ u
    deviation = u - centre
    covariance = (weight[:, None] * deviation).T @ deviation
    raised = np.maximum(np.diag(covariance), MIN_PROPOSAL_SD**2) - np.diag(covariance)
    # Weight on fewer draws than dimensions leaves the covariance singular: a small ridge keeps it definite.
    return centre, covariance + np.diag(raised) + 1e-3 * MIN_PROPOSAL_SD**2 * np.eye(len(centre))


def _normalised(log_weight: np.ndarray) -> np.ndarray:
    """exp(log_weight), summing to 1; equal weights where no value is finite (nothing to tell the draws apart)."""
    finite = np.where(np.isfinite(log_weight), log_weight, -np.inf)
    if not np.isfinite(finite).any():
        return np.full(len(log_weight), 1.0 / len(log_weight))
    weight = np.exp(finite - np.max(finite))
    return weight / weight.sum()


UNIFORM_SHARE = 0.1
"""The defensive mixture's share of uniform draws: a mode the t misses still gets proposals."""
T_DEGREES_OF_FREEDOM = 5
MAX_T_BATCHES = 20


def _defensive_t_draws(rng: np.random.Generator, centre: np.ndarray, covariance: np.ndarray,
                       count: int) -> tuple[np.ndarray, np.ndarray]:
    """`count` draws in the unit cube from 0.1·uniform + 0.9·t(centre, covariance) truncated to the cube, and the
    mixture's log density at each (the truncation's normaliser estimated from the draws themselves)."""
    dimensions = len(centre)
    from scipy.stats import multivariate_t

    t = multivariate_t(loc=centre, shape=covariance, df=T_DEGREES_OF_FREEDOM, seed=rng)
    accepted: list[np.ndarray] = []
    drawn = inside = 0
    # A t lying mostly outside the cube (a posterior against a bound) gets a few batches; uniform draws fill the rest.
    for _ in range(MAX_T_BATCHES):
        batch = np.asarray(t.rvs(size=count)).reshape(-1, dimensions)  # one parameter: rvs gives a flat array
        keep = np.all((batch >= 0.0) & (batch <= 1.0), axis=1)
        drawn += len(batch)
        inside += int(keep.sum())
        accepted.append(batch[keep])
        if inside >= count:
            break
    t_draws = np.concatenate(accepted)[:count] if accepted else np.empty((0, dimensions))
    uniform_count = max(int(round(UNIFORM_SHARE * count)), count - len(t_draws))
    t_draws = t_draws[:count - uniform_count]
    u = np.concatenate([rng.uniform(size=(uniform_count, dimensions)), t_draws])
    inside_share = max(inside / max(drawn, 1), 1e-12)
    t_share = len(t_draws) / count
    log_t = t.logpdf(u) - math.log(inside_share)
    log_mixture = np.logaddexp(math.log(max(1 - t_share, 1e-12)), math.log(max(t_share, 1e-12)) + log_t)
    return u, log_mixture
