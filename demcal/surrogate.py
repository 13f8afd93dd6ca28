"""A surrogate of the simulator: Gaussian processes of what a rock mechanic reads off each simulated test.

Contract:
- `FeatureSpace.of(lab_tests, simulated_tests, value_tests)` names the features a calibration compares: per
  distinct σ3, the peak σd, the axial strain at the peak, the tangent modulus at 40–60 % of the peak, and the
  volumetric strain at the peak; per value test (a peak strength, moduli), its values' features, shared with the
  compression tests' where they are the same; per test with a simulation of its own, its values' features
  (`SimulatedTest.features`: the discs' tensile strength), shared by its type's specimens. It holds the lab's
  value of each feature for every lab specimen. A feature no lab specimen at its σ3 gives is not one of them (the
  volumetric strain at the peak of a σ3 whose tests are σd–εa alone): nothing could be compared with it, so no Gaussian
  process is fitted to it.
- `FeatureSpace.simulated(...)` turns one evaluation's simulated curves into its feature vector (NaN where a
  feature cannot be read), from the live record or from the stored curves alike, so that a resumed calibration
  sees exactly the values an uninterrupted one saw.
- `FeatureSurrogate.fit(observations, bounds)` fits one Gaussian process per feature (scikit-learn, Matérn 5/2
  with a length scale per parameter and a learned white-noise term) on parameters scaled to [0, 1], and learns each
  feature's noise: the largest of the fitted white noise (the residuals about the smooth trend), the packing
  scatter (1 + 1/M)·s² where some evaluations ran on several packings, and the lab specimens' scatter; and the
  correlation of the packing scatter between features. `predict` gives the mean and the variance of the trend.

Why features and not R2: R2 is a sum of squared residuals of two curves whose points are strongly correlated
along the strain, so no variance of it is known; the features are few, nearly independent across packings, and
each has a scatter that replicates measure directly (docs/bayesian.md).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Callable, Mapping, Protocol, Sequence

import numpy as np

from demcal.curves import LabTest, TriaxialCurves
from demcal.labtests import SimulatedTest, ValueTest
from demcal.macro import WINDOW
from demcal.scatter_prior import ScatterPrior

COMPRESSION_FEATURES = ("peak_deviatoric_stress_mpa", "axial_strain_at_peak_percent", "tangent_modulus_gpa",
                        "volumetric_strain_at_peak_percent")
MIN_CORRELATION_EIGENVALUE = 0.1
"""The packing scatter's correlation matrix keeps every eigenvalue at or above this (then its diagonal at 1)."""
RELATIVE_RESOLUTION = 1e-3
"""No feature is known better than this share of its lab value: a floor for the noise of a deterministic model."""


def compression_features(curves: TriaxialCurves) -> np.ndarray:
    """The four compression features of one curve set (NaN where one cannot be read: no elastic window, no
    volumetric strain)."""
    stress, axial, volumetric = curves.deviatoric_stress_mpa, curves.axial_strain, curves.volumetric_strain
    if len(stress) < 2 or not np.all(np.isfinite(stress)):
        return np.full(len(COMPRESSION_FEATURES), np.nan)
    peak_index = int(np.argmax(stress))
    peak = float(stress[peak_index])
    window = (np.arange(len(stress)) <= peak_index) & (stress >= WINDOW[0] * peak) & (stress <= WINDOW[1] * peak)
    modulus = math.nan
    if np.count_nonzero(window) >= 2 and np.ptp(axial[window]) > 0:
        modulus = float(np.polyfit(axial[window], stress[window], 1)[0]) / 1000.0
    volumetric_at_peak = math.nan if volumetric is None else 100.0 * float(volumetric[peak_index])
    return np.array([peak, 100.0 * float(axial[peak_index]), modulus, volumetric_at_peak])


def _positive_definite(correlation: np.ndarray) -> np.ndarray:
    """No direction of the features gets less than a tenth of a specimen's scatter: a few packings cannot show
    that two features never move apart, and a near-singular noise would read the surrogate's own small errors in
    such a direction as decisive evidence. Then the diagonal back at 1."""
    values, vectors = np.linalg.eigh(correlation)
    kept = (vectors * np.maximum(values, MIN_CORRELATION_EIGENVALUE)) @ vectors.T
    d = np.sqrt(np.diag(kept))
    return kept / np.outer(d, d)


@dataclass(frozen=True)
class FeatureSpace:
    names: tuple[str, ...]
    """One per simulated feature: "σ3 = 1 MPa: peak_deviatoric_stress_mpa", "Brazilian: tensile_strength_mpa"."""
    pressures_mpa: tuple[float, ...]
    """The distinct σ3 of the compression tests, in the order of their features."""
    simulated_features: tuple[tuple[str, str], ...]
    """The features of the simulations of their own, after the value tests' (the disc's strength): each one's
    simulation and the name of the value of its specimens it is."""
    lab_values: np.ndarray
    """Every lab specimen's value of every feature it has."""
    lab_feature: np.ndarray
    """For each lab value, the index of the simulated feature it observes."""
    compression_columns: tuple[tuple[int, ...], ...] = ()
    """For each σ3, in `pressures_mpa` order: which of `COMPRESSION_FEATURES` (their indices) its lab specimens
    give, and so which its features are (none without compression tests)."""
    lab_specimen: np.ndarray | None = None
    """For each lab value, the specimen it was read off (a lab test, a simulated test's specimen, a value test): the
    values of one specimen share its scatter. None: every value its own specimen."""
    value_features: tuple[tuple[float, Callable[[TriaxialCurves], float]], ...] = ()
    """The features only value tests (demcal.labtests) give, after the compression ones: each one's σ3 and how it
    is read off curves."""
    scatter_prior: ScatterPrior | None = None
    """The packing scatter measured once for the calibration's sample (`demcal.scatter_prior`), pooled with what
    its own evaluations measure; None: theirs alone."""

    @classmethod
    def of(cls, lab_tests: Sequence[LabTest], simulated_tests: Sequence[SimulatedTest] = (),
           value_tests: Sequence[ValueTest] = (), scatter_prior: ScatterPrior | None = None) -> "FeatureSpace":
        pressures = tuple(dict.fromkeys(t.confining_pressure_mpa for t in lab_tests))
        lab = [(test.confining_pressure_mpa, compression_features(test.curves)) for test in lab_tests]
        columns = tuple(tuple(k for k in range(len(COMPRESSION_FEATURES))
                              if any(p == pressure and math.isfinite(f[k]) for p, f in lab))
                        for pressure in pressures)
        names: list[str] = []
        index: dict[tuple[float, int], int] = {}
        for pressure, kept in zip(pressures, columns, strict=True):
            for k in kept:
                index[pressure, k] = len(names)
                names.append(f"σ3 = {pressure:g} MPa: {COMPRESSION_FEATURES[k]}")
        values, feature, specimen = [], [], []
        for test_index, (pressure, features) in enumerate(lab):
            for k, value in enumerate(features):
                if math.isfinite(value):
                    values.append(value)
                    feature.append(index[pressure, k])
                    specimen.append(test_index)
        value_features: list[tuple[float, Callable[[TriaxialCurves], float]]] = []
        for value_index, value_test in enumerate(value_tests):
            lab_values = value_test.lab_values()
            for value_name, (feature_name, reader) in value_test.features().items():
                if feature_name not in names:  # else the feature a compression test or another value test gives
                    names.append(feature_name)
                    value_features.append((value_test.confining_pressure_mpa, reader))
                values.append(lab_values[value_name])
                feature.append(names.index(feature_name))
                specimen.append(len(lab) + len(simulated_tests) + value_index)
        simulated_features: list[tuple[str, str]] = []
        for simulated_index, simulated_test in enumerate(simulated_tests):
            lab_values = simulated_test.values()
            for value_name, feature_name in simulated_test.features().items():
                if feature_name not in names:  # else another specimen of its type gives it
                    names.append(feature_name)
                    simulated_features.append((simulated_test.simulation, value_name))
                values.append(lab_values[value_name])
                feature.append(names.index(feature_name))
                specimen.append(len(lab) + simulated_index)
        return cls(tuple(names), pressures, tuple(simulated_features), np.array(values, dtype=float),
                   np.array(feature, dtype=int), columns, np.array(specimen, dtype=int), tuple(value_features),
                   scatter_prior)

    def simulated(self, curves_by_pressure: Mapping[float, Sequence[TriaxialCurves]],
                  specimens: Mapping[str, Sequence[SimulatedTest]] | None = None) \
            -> tuple[np.ndarray, np.ndarray | None]:
        """(features of the replicates' mean, variance across replicates or None with one packing).

        `curves_by_pressure` holds, per σ3, each replicate's curves (missing or empty: a failed test), and
        `specimens`, per simulation of its own, each replicate's simulated specimen (the discs); the mean
        feature is the mean over replicates of each replicate's feature, so that it does not depend on how
        replicate curves are averaged."""
        mean, variance, _ = self.simulated_in_full(curves_by_pressure, specimens)
        return mean, variance

    def simulated_in_full(self, curves_by_pressure: Mapping[float, Sequence[TriaxialCurves]],
                          specimens: Mapping[str, Sequence[SimulatedTest]] | None = None) \
            -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """`simulated`'s mean and variance, and each packing's features (K × features, K ≥ 2), or None with one
        packing or where a packing's run of some test is missing (its rows would not be one packing's)."""
        rows = []
        for pressure, kept in zip(self.pressures_mpa, self.compression_columns, strict=True):
            runs = list(curves_by_pressure.get(pressure) or [])
            per_replicate = np.array([compression_features(c)[list(kept)] for c in runs]) \
                if runs else np.full((1, len(kept)), np.nan)
            rows.append(per_replicate)
        for pressure, reader in self.value_features:
            runs = list(curves_by_pressure.get(pressure) or [])
            rows.append(np.array([[reader(c)] for c in runs], dtype=float) if runs else np.full((1, 1), np.nan))
        for simulation, value_name in self.simulated_features:
            read = [specimen.values()[value_name] for specimen in (specimens or {}).get(simulation, ())]
            rows.append(np.array(read or [np.nan], dtype=float)[:, None])
        replicates = max(len(r) for r in rows) if rows else 1
        mean = np.concatenate([r.mean(axis=0) for r in rows]) if rows else np.empty(0)
        if replicates < 2:
            return mean, None, None
        variance = np.concatenate([r.var(axis=0, ddof=1) if len(r) > 1 else np.full(r.shape[1], np.nan)
                                   for r in rows])
        per_packing = np.concatenate(rows, axis=1) if len({len(r) for r in rows}) == 1 else None
        return mean, variance, per_packing

    def packing_scatter(self, observations: Sequence["Observation"]) -> tuple[np.ndarray, np.ndarray]:
        """(per feature: one specimen's variance between packings, NaN where no observation simulated several;
        features × features: the correlation of one specimen's deviations), pooled over the observations that
        simulated several packings.

        A feature that keeps one sign (a strength, a modulus, a strain at the peak) pools its relative deviations
        and scales them to the lab's value: a packing moves a strength by a share of it, so points far from the
        lab's strength still measure the scatter near it. A feature that changes sign across the observations
        (the volumetric strain at the peak, near the turn from compaction to dilation) pools the deviations
        themselves. The correlation is the pooled one, shrunk halfway to its mean off-diagonal value (a few
        packings are few degrees of freedom for many features) and kept positive definite.

        With a `scatter_prior`, each feature's variance is the two measures pooled by their degrees of freedom,
        (ν0·s0² + ν·s²) / (ν0 + ν), the prior's alone where the evaluations measured none; and between the features
        the prior measured, its correlation replaces theirs (its 42 degrees of freedom against their few)."""
        count = len(self.names)
        rows = [o for o in observations if o.features is not None and o.replicate_variance is not None]
        levels = self.lab_levels()
        relative = np.zeros(count, dtype=bool)
        variance = np.full(count, np.nan)
        for j in range(count):
            pairs = [(float(o.features[j]), float(o.replicate_variance[j])) for o in rows  # type: ignore[index]
                     if math.isfinite(o.features[j]) and math.isfinite(o.replicate_variance[j])]  # type: ignore
            if not pairs:
                continue
            means, variances = np.array(pairs).T
            relative[j] = bool(math.isfinite(levels[j]) and levels[j] != 0
                               and np.all(np.sign(means) == np.sign(levels[j])))
            variance[j] = float(np.mean(variances / means**2)) * levels[j] ** 2 if relative[j] else \
                float(np.mean(variances))
        if self.scatter_prior is None:
            return variance, self._packing_correlation(rows, relative)
        for j, name in enumerate(self.names):
            prior = self.scatter_prior.variance(name, levels[j])
            if prior is None:
                continue
            # The evaluations' degrees of freedom: M − 1 for each that measured this feature on M packings.
            own_dof = 0
            for o in rows if math.isfinite(variance[j]) else ():
                own_dof += o.packings - 1 if math.isfinite(o.replicate_variance[j]) else 0  # type: ignore[index]
            own = float(variance[j]) if own_dof else 0.0
            variance[j] = (prior[1] * prior[0] + own_dof * own) / (prior[1] + own_dof)
        return variance, self._with_prior_correlation(self._packing_correlation(rows, relative))

    def _with_prior_correlation(self, correlation: np.ndarray) -> np.ndarray:
        known, measured = self.scatter_prior.correlation(self.names)  # type: ignore[union-attr]
        if not len(known):
            return correlation
        correlation = correlation.copy()
        correlation[np.ix_(known, known)] = measured
        return _positive_definite(correlation)

    def _packing_correlation(self, rows: Sequence["Observation"], relative: np.ndarray) -> np.ndarray:
        count = len(self.names)
        deviations = []
        for o in rows:
            if o.replicate_features is None or len(o.replicate_features) < 2:
                continue
            mean = np.nanmean(o.replicate_features, axis=0) if np.isfinite(o.replicate_features).any() else None
            if mean is None:
                continue
            scale = np.where(relative, np.abs(mean), 1.0)
            deviations.append((o.replicate_features - mean) / np.where(scale > 0, scale, np.nan)
                              * math.sqrt(len(o.replicate_features) / (len(o.replicate_features) - 1)))
        if not deviations:
            return np.eye(count)
        z = np.concatenate(deviations)
        finite = np.isfinite(z)
        z0 = np.where(finite, z, 0.0)
        both = finite.T.astype(float) @ finite.astype(float)
        with np.errstate(invalid="ignore", divide="ignore"):
            covariance = (z0.T @ z0) / both
            sd = np.sqrt(np.diag(covariance))
            correlation = covariance / np.outer(sd, sd)
        known = np.isfinite(correlation) & (both >= 3)
        correlation = np.where(known, correlation, 0.0)
        np.fill_diagonal(correlation, 1.0)
        off = known & ~np.eye(count, dtype=bool)
        mean_off = float(np.mean(correlation[off])) if off.any() else 0.0
        target = np.where(off, mean_off, 0.0)
        np.fill_diagonal(target, 1.0)
        return _positive_definite(np.where(off, 0.5 * correlation + 0.5 * target, correlation))

    def lab_levels(self) -> np.ndarray:
        """Per feature: the mean of the lab values that observe it (NaN where none does)."""
        return np.array([float(np.mean(self.lab_values[self.lab_feature == j])) if np.any(self.lab_feature == j)
                         else math.nan for j in range(len(self.names))])

    def lab_scatter_variance(self) -> np.ndarray:
        """Per feature: the variance between lab specimens that observe it (NaN with fewer than two)."""
        variance = np.full(len(self.names), np.nan)
        for j in range(len(self.names)):
            values = self.lab_values[self.lab_feature == j]
            if len(values) > 1:
                variance[j] = float(np.var(values, ddof=1))
        return variance


@dataclass(frozen=True)
class Observation:
    """One evaluation as the surrogate sees it."""

    x: tuple[float, ...]
    """The free parameters, in the calibration's units and order."""
    features: np.ndarray | None
    """The features of the replicates' mean (NaN where unreadable); None for a failed evaluation."""
    replicate_variance: np.ndarray | None = None
    """With M ≥ 2 packings: each feature's variance across them."""
    packings: int = 1
    """How many packings its features are the mean of."""
    replicate_features: np.ndarray | None = None
    """With M ≥ 2 packings: each packing's features (M × features), whose deviations say how the features of one
    specimen move together."""

    @property
    def failed(self) -> bool:
        return self.features is None


def scale_to_unit(x: np.ndarray, bounds: Sequence[tuple[float, float]]) -> np.ndarray:
    lower = np.array([b[0] for b in bounds], dtype=float)
    upper = np.array([b[1] for b in bounds], dtype=float)
    return (np.asarray(x, dtype=float) - lower) / (upper - lower)


def unit_to_bounds(u: np.ndarray, bounds: Sequence[tuple[float, float]]) -> np.ndarray:
    lower = np.array([b[0] for b in bounds], dtype=float)
    upper = np.array([b[1] for b in bounds], dtype=float)
    return lower + np.asarray(u, dtype=float) * (upper - lower)


class FeatureEmulator(Protocol):
    """What `demcal.posterior` asks of a surrogate: `FeatureSurrogate` (one fidelity) and
    `demcal.multifidelity.TwoFidelitySurrogate`."""

    bounds: list[tuple[float, float]]
    space: "FeatureSpace"

    @property
    def models(self) -> dict[int, object]:
        """The modelled features' models, by feature index."""
        ...

    @property
    def noise_variance(self) -> np.ndarray:
        """Per feature: the variance of one specimen about the trend (original units)."""
        ...

    @property
    def replicate_variance(self) -> np.ndarray:
        """Per feature: one specimen's variance between packings (NaN: not measured)."""
        ...

    @property
    def packing_correlation(self) -> np.ndarray:
        """Features × features: how one specimen's deviations move together."""
        ...

    @property
    def model_packings(self) -> int:
        """The packings the trend averages."""
        ...

    def predict(self, x: np.ndarray, features: Sequence[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(mean, variance of the trend) at points x (n × D, the calibration's units), columns in `features`
        order."""
        ...

    def failure_probability(self, x: np.ndarray, bandwidth: float = 0.1) -> np.ndarray:
        """The chance that a simulation at each point fails."""
        ...


class FeatureSurrogate:
    """One Gaussian process per feature over the unit cube, with the noise each feature is known to have.

    `fit` needs at least `min_points` successful observations of a feature to model it; features with fewer are
    left out (`modelled` says which). Deterministic: the hyperparameter search starts from fixed values and its
    restarts draw from `seed`."""

    def __init__(self, bounds: Sequence[tuple[float, float]], space: FeatureSpace, seed: int = 0,
                 min_points: int | None = None, warm_start: "FeatureSurrogate | None" = None):
        self.warm_start = warm_start
        """A surrogate of fewer observations of the same problem: its fitted kernels start the hyperparameter
        search, which then needs no restarts (a round's fit costs a few times less)."""
        self.bounds = list(bounds)
        self.space = space
        self.seed = seed
        self.min_points = min_points if min_points is not None else len(self.bounds) + 2
        self.models: dict[int, object] = {}
        self.noise_variance = np.full(len(space.names), np.nan)
        """Per feature: the variance of one specimen about the model's trend (original units)."""
        self.fitted_noise_variance = np.full(len(space.names), np.nan)
        self.replicate_variance = np.full(len(space.names), np.nan)
        """Per feature: one specimen's variance between packings, scaled to the lab's value (NaN: not measured)."""
        self.packing_correlation = np.eye(len(space.names))
        """The correlation of one specimen's deviations between features (a stiffer packing is stiffer at every σ3)."""
        self.model_packings = 1
        """The packings most evaluations averaged (M): the trend carries their shared bias, of variance 1/M of a
        specimen's."""
        self.failure_u: np.ndarray = np.empty((0, len(self.bounds)))
        self.success_u: np.ndarray = np.empty((0, len(self.bounds)))

    @property
    def modelled(self) -> list[int]:
        return sorted(self.models)

    def fit(self, observations: Sequence[Observation],
            scatter_of: Sequence[Observation] | None = None) -> "FeatureSurrogate":
        """Fit the trends to `observations`; the packing scatter is measured on `scatter_of` (default: the same).
        A model of residuals (`demcal.multifidelity`'s discrepancy) passes the sample's own observations there:
        a packing moves a strength by a share of the strength, not of a residual near 0."""
        from threadpoolctl import threadpool_limits

        # The matrices are at most a few hundred rows: one BLAS thread is faster than several, and it leaves the
        # other cores to Yade (a fit of 3 features on 32 points: 6.9 CPU s with the default threads, 1.9 s with
        # one, on the loaded 2-core machine).
        with threadpool_limits(limits=1):
            return self._fit(observations, observations if scatter_of is None else scatter_of)

    def _fit(self, observations: Sequence[Observation], scatter_of: Sequence[Observation]) -> "FeatureSurrogate":
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.gaussian_process import GaussianProcessRegressor
        from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel

        dimensions = len(self.bounds)
        succeeded = [o for o in observations if not o.failed]
        self.failure_u = scale_to_unit(np.array([o.x for o in observations if o.failed]).reshape(-1, dimensions),
                                       self.bounds)
        self.success_u = scale_to_unit(np.array([o.x for o in succeeded]).reshape(-1, dimensions), self.bounds)
        lab_scatter = self.space.lab_scatter_variance()
        self.replicate_variance, self.packing_correlation = self.space.packing_scatter(
            [o for o in scatter_of if not o.failed])
        typical = [o.packings for o in succeeded] or [1]
        self.model_packings = max(set(typical), key=lambda m: (typical.count(m), -m))
        # The trend is fitted to means of M packings, each of them biased alike at every θ by its own geometry: a lab
        # specimen (another packing) differs from the trend by one specimen's scatter plus that bias, whose variance
        # is the scatter over M (docs/bayesian.md, "The noise of a feature").
        packing_noise = (1.0 + 1.0 / self.model_packings) * self.replicate_variance
        self.models = {}
        for j in range(len(self.space.names)):
            rows = [(o.x, o.features[j]) for o in succeeded
                    if o.features is not None and math.isfinite(o.features[j])]
            if len(rows) < self.min_points:
                continue
            u = scale_to_unit(np.array([r[0] for r in rows]), self.bounds)
            y = np.array([r[1] for r in rows], dtype=float)
            previous = self.warm_start.models.get(j) if self.warm_start is not None else None
            if previous is not None:
                kernel, restarts = previous.kernel_, 0  # type: ignore[attr-defined]
            else:
                kernel = ConstantKernel(1.0, (1e-3, 1e3)) * Matern(
                    length_scale=np.full(dimensions, 0.5), length_scale_bounds=(5e-2, 2e1), nu=2.5) + \
                    WhiteKernel(1e-2, (1e-6, 1.0))
                restarts = 2
            model = GaussianProcessRegressor(kernel, normalize_y=True, n_restarts_optimizer=restarts,
                                             random_state=self.seed + j)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                model.fit(u, y)
            self.models[j] = model
            scale = float(np.std(y)) if len(y) > 1 and np.std(y) > 0 else 1.0
            white = float(model.kernel_.k2.noise_level) * float(model._y_train_std) ** 2
            self.fitted_noise_variance[j] = white
            lab_values = self.space.lab_values[self.space.lab_feature == j]
            resolution = (RELATIVE_RESOLUTION * (float(np.mean(np.abs(lab_values))) if len(lab_values) else scale))
            candidates = [white, resolution**2, packing_noise[j], lab_scatter[j]]
            self.noise_variance[j] = float(np.nanmax(np.array(candidates, dtype=float)))
        return self

    def predict(self, x: np.ndarray, features: Sequence[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(mean, variance of the trend) of each modelled feature at points x (n × D, the calibration's units):
        two n × F arrays, columns in `features` order (default: `modelled`). The variance excludes the noise."""
        which = self.modelled if features is None else list(features)
        u = scale_to_unit(np.atleast_2d(x), self.bounds)
        means, variances = np.empty((len(u), len(which))), np.empty((len(u), len(which)))
        for column, j in enumerate(which):
            model = self.models[j]
            mean, std = model.predict(u, return_std=True)  # type: ignore[attr-defined]
            # sklearn's std includes the fitted white noise: the trend's own variance is what is left.
            white = self.fitted_noise_variance[j]
            means[:, column] = mean
            variances[:, column] = np.maximum(std**2 - white, 0.0)
        return means, variances

    def failure_probability(self, x: np.ndarray, bandwidth: float = 0.1) -> np.ndarray:
        """A kernel estimate of the chance that a simulation at x fails, from the failed and the successful
        evaluations (Gaussian kernel of `bandwidth` in the unit cube; 0 where nothing failed)."""
        u = scale_to_unit(np.atleast_2d(x), self.bounds)
        if not len(self.failure_u):
            return np.zeros(len(u))

        def density(points: np.ndarray) -> np.ndarray:
            if not len(points):
                return np.zeros(len(u))
            distance2 = ((u[:, None, :] - points[None, :, :]) ** 2).sum(axis=2)
            return np.exp(-0.5 * distance2 / bandwidth**2).sum(axis=1)

        failed, succeeded = density(self.failure_u), density(self.success_u)
        # One pseudo-success everywhere: far from every evaluation nothing is known, and failure stays unlikely.
        return failed / (failed + succeeded + 1.0)
