"""How far a calibration's answer can be trusted: an interval per free parameter.

How:

1. **The noise, model side.** An evaluation on M ≥ 2 replicate packings scores
   each replicate against each other one, as if one were the lab specimen:
   the mean is what the truth itself scores against a specimen made on another
   packing (`EvaluationRecord.replicate_noise`). The calibration's model noise is
   the median over its best evaluations.
2. **The noise, lab side.** Several lab specimens at one σ3 are scored against
   each other in the same way.
3. **The floor**, what the truth itself is expected to score against the lab
   curves, is the largest of the two and of the best fit's own objective
   (`residual_floor`). It is not divided by M, although the objective scores
   the replicates' mean curve: on the held-out benchmark the truth's own score
   fell only by a factor 0.66 (pre-peak variant) to 0.91 (the thesis's R2) from
   M = 1 to M = 8, because the specimen's own accidents, which no M averages
   away, dominate. And replicates alone under-estimate it: the truth scored
   1–20 × the replicate noise against held-out specimens, since a specimen
   differs from the model's packings more than they differ from each other.
   The best fit's residual is the regression estimate of that noise.
4. **The interval**, by one of two methods:
   - `noise likelihood` (the default): every evaluated point weighs
     exp(−(R2 − best)/(z·floor)), and the interval is the weighted mean ± 2
     weighted standard deviations, within the bounds, as Bayesian calibration
     tools weigh their samples;
   - `indistinguishable set`: the range of the evaluated points whose objective
     is at most best + z·floor, the points the noise cannot tell from the best.
   z (`floor_multiple`, default 3) and the default method were chosen from the
   held-out benchmark over 3 truths × 2 specimens (docs/benchmarks.md), not
   assumed; measured on the same problems, so their coverage is optimistic.

Its limits: the interval rests on the points the optimizer evaluated, so a
search that never went near the truth cannot cover it (the local exploration,
`local_design`, samples the best's neighbourhood for it); a parameter the lab
tests leave loose (φb against t on triaxials alone) gets an interval as wide as
the evidence, which is warned about; it is a range, not a probability statement.
"""

from __future__ import annotations

import statistics
from dataclasses import asdict, dataclass, field
from typing import Final, Sequence

import numpy as np

from demcal.curves import LabTest
from demcal.labtests import SimulatedTest
from demcal.objective import ObjectiveSettings, pairwise_r2

INDISTINGUISHABLE_SET: Final = "indistinguishable set"
NOISE_LIKELIHOOD: Final = "noise likelihood"
SURROGATE_POSTERIOR: Final = "surrogate posterior"
"""The default: credible intervals of a surrogate's posterior (`demcal.observations.posterior_uncertainty`)."""
R2_METHODS = (INDISTINGUISHABLE_SET, NOISE_LIKELIHOOD)
"""The methods that weigh the evaluated points by their R2 (`estimate_uncertainty`)."""
METHODS = (*R2_METHODS, SURROGATE_POSTERIOR)
# Chosen on the held-out benchmark (docs/benchmarks.md: 3 truths × 2 specimens, tiny, M = 2, 30 GSA + 12 local
# evaluations): the only setting that covered the truth on t and Em in 6 of 6 problems; φb in 4 of 6. On a
# specimen it was not chosen on (seed 103) it covered all three parameters of the three truths.
DEFAULT_R2_METHOD: Final = NOISE_LIKELIHOOD
"""The default of the two methods that weigh R2 values (`estimate_uncertainty`)."""
DEFAULT_METHOD: Final = SURROGATE_POSTERIOR
DEFAULT_FLOOR_MULTIPLE = 3.0
DEFAULT_RESIDUAL_FLOOR = True
# The model-side noise is the median over this many of the best evaluations:
# chaos varies over the parameter space, and the interval is about the best's neighbourhood.
NOISE_FROM_BEST_EVALUATIONS = 10
# The local exploration samples best ± this share of each bound's width.
LOCAL_BOX_FRACTION = 0.15
# An interval wider than this share of its bounds says the data do not pin the parameter.
WIDE_INTERVAL_SHARE = 0.5


@dataclass(frozen=True)
class EvaluatedPoint:
    index: int
    parameters: dict[str, float]
    r2: float | None
    """None for a failed evaluation."""
    replicate_noise: float | None = None


@dataclass(frozen=True)
class ParameterInterval:
    best: float
    lower: float
    upper: float
    share_of_bounds: float
    """(upper − lower) / (upper bound − lower bound)."""


@dataclass(frozen=True)
class Uncertainty:
    method: str
    floor_multiple: float
    replicates: int
    model_noise: float | None
    """R2 of one replicate packing against another, median over the best evaluations."""
    lab_noise: float | None
    """R2 of one lab specimen against another at one σ3."""
    expected_floor: float | None
    """What the truth itself is expected to score: the largest of the two noises and, with the residual floor,
    the best fit's own objective."""
    best_r2: float | None
    threshold: float | None
    """Objectives at or below it cannot be told from the best."""
    indistinguishable: list[int] = field(default_factory=list)
    """Evaluation indices of the points within the threshold (the best among them)."""
    effective_points: float | None = None
    """How many evaluated points the likelihood's weights amount to, (Σw)²/Σw²."""
    intervals: dict[str, ParameterInterval] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    reason: str | None = None
    """Why there is no interval, when there is none."""
    posterior: dict | None = None
    """With the surrogate posterior: `demcal.posterior.Posterior.to_dict()`."""

    def to_dict(self) -> dict:
        return asdict(self)


def local_design(best: Sequence[float], bounds: Sequence[tuple[float, float]], evaluations: int, seed: int,
                 box_fraction: float = LOCAL_BOX_FRACTION) -> list[tuple[float, ...]]:
    """A Latin hypercube of `evaluations` points in best ± box_fraction × each bound's width (clipped to the
    bounds), drawn from the seed: the best's neighbourhood, which a global search visits too sparsely for the
    indistinguishable set to mean much (measured: after 15 GSA evaluations the set was the best alone)."""
    rng = np.random.default_rng([seed, 7])
    points = np.empty((evaluations, len(bounds)))
    for j, (centre, (low, high)) in enumerate(zip(best, bounds, strict=True)):
        half = box_fraction * (high - low)
        lower, upper = max(low, centre - half), min(high, centre + half)
        strata = (rng.permutation(evaluations) + rng.uniform(size=evaluations)) / evaluations
        points[:, j] = lower + strata * (upper - lower)
    return [tuple(float(v) for v in row) for row in points]


def lab_specimen_noise(lab_tests: Sequence[LabTest], objective: ObjectiveSettings = ObjectiveSettings(),
                       simulated_tests: Sequence[SimulatedTest] = ()) -> float | None:
    """The lab side of the noise: R2 of one specimen against another at the same σ3 (or the term of one specimen of
    a simulated type against another, `SimulatedTest.pairwise_term`: the Brazilian strengths), mean over the σ3
    (and the simulated types) that have two or more; None when none has."""
    groups: dict[float, list[LabTest]] = {}
    for test in lab_tests:
        groups.setdefault(test.confining_pressure_mpa, []).append(test)
    values = [pairwise_r2([s.curves for s in specimens], pressure, objective)
              for pressure, specimens in groups.items() if len(specimens) > 1]
    of_type: dict[type[SimulatedTest], list[SimulatedTest]] = {}
    for simulated in simulated_tests:
        of_type.setdefault(type(simulated), []).append(simulated)
    values += [kind.pairwise_term(specimens) for kind, specimens in of_type.items() if len(specimens) > 1]
    return statistics.fmean(values) if values else None


def noise_floor(
    points: Sequence[EvaluatedPoint], lab_noise: float | None = None, residual_floor: bool = DEFAULT_RESIDUAL_FLOOR
) -> tuple[float | None, float | None]:
    """(model noise, expected floor) from the evaluations so far and the lab's own scatter; with
    `residual_floor`, the floor is at least the best fit's own objective."""
    scored = _scored(points)
    noises = [p.replicate_noise for p, _ in scored if p.replicate_noise is not None]
    model_noise = statistics.median(noises[:NOISE_FROM_BEST_EVALUATIONS]) if noises else None
    known = [n for n in (model_noise, lab_noise) if n is not None]
    if residual_floor and scored:
        known.append(scored[0][1])
    return model_noise, max(known) if known else None


def estimate_uncertainty(
    points: Sequence[EvaluatedPoint],
    bounds: dict[str, tuple[float, float]],
    replicates: int,
    lab_noise: float | None = None,
    floor_multiple: float = DEFAULT_FLOOR_MULTIPLE,
    method: str = DEFAULT_R2_METHOD,
    residual_floor: bool = DEFAULT_RESIDUAL_FLOOR,
) -> Uncertainty:
    if method not in R2_METHODS:
        raise ValueError(f"unknown interval method {method!r}; known: {', '.join(R2_METHODS)}")
    scored = _scored(points)
    model_noise, floor = noise_floor(points, lab_noise, residual_floor)
    empty = Uncertainty(method, floor_multiple, replicates, model_noise, lab_noise, floor,
                        scored[0][1] if scored else None, None)
    if not scored:
        return _without_interval(empty, "no evaluation succeeded")
    if floor is None:
        return _without_interval(empty, "the noise is unknown: run on sample.replicates ≥ 2 packings, or give "
                                        "two or more specimens at one σ3")
    best, best_r2 = scored[0]
    threshold = best_r2 + floor_multiple * floor
    within = [p for p, r2 in scored if r2 <= threshold]
    # exp(−Δf / (z·floor)): a point one (z·)floor worse than the best weighs 1/e of it.
    weights = np.exp(-np.array([r2 - best_r2 for _, r2 in scored]) / (floor_multiple * floor))
    effective_points = float(weights.sum() ** 2 / (weights**2).sum())
    intervals, warnings = {}, []
    for name, (low, high) in bounds.items():
        if method == INDISTINGUISHABLE_SET:
            lower, upper = min(p.parameters[name] for p in within), max(p.parameters[name] for p in within)
        else:
            values = np.array([p.parameters[name] for p, _ in scored])
            mean = float(np.average(values, weights=weights))
            spread = float(np.sqrt(np.average((values - mean) ** 2, weights=weights)))
            lower, upper = max(low, mean - 2.0 * spread), min(high, mean + 2.0 * spread)
        interval = ParameterInterval(best.parameters[name], lower, upper, (upper - lower) / (high - low))
        intervals[name] = interval
        if interval.share_of_bounds > WIDE_INTERVAL_SHARE:
            warnings.append(f"{name}: the interval spans {100 * interval.share_of_bounds:.0f} % of its bounds; "
                            "these lab tests barely constrain it")
    if len(within) == 1:
        warnings.append("only the best point lies within the noise: the search has not explored its "
                        "neighbourhood, so the interval says little")
    if model_noise is None and lab_noise is None:
        warnings.append("the noise is only the best fit's own R2: run on sample.replicates ≥ 2 packings or give "
                        "two specimens at one σ3 to measure it")
    return Uncertainty(method, floor_multiple, replicates, model_noise, lab_noise, floor, best_r2,
                       threshold, [p.index for p in within], effective_points, intervals, warnings)


def _scored(points: Sequence[EvaluatedPoint]) -> list[tuple[EvaluatedPoint, float]]:
    """The points that have an R2, with it, best first."""
    return sorted(((p, p.r2) for p in points if p.r2 is not None), key=lambda pair: pair[1])


def _without_interval(uncertainty: Uncertainty, reason: str) -> Uncertainty:
    return Uncertainty(**{**asdict(uncertainty), "reason": reason})
