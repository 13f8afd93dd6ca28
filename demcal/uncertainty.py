"""How far a calibration's answer can be trusted: an interval per free parameter.

The method, `indistinguishable set`:

1. **The noise, model side.** An evaluation on M ≥ 2 replicate packings has a
   replicate dispersion d: the R2 that packing differences alone cost one
   replicate against the expected response (`EvaluationRecord.replicate_dispersion`).
   The calibration's d is the median over its best evaluations.
2. **The noise, lab side.** Several lab specimens at one σ3 give the R2 of one
   specimen against the specimens' mean, scaled by k/(k − 1) in the same way.
   Without them, the specimen is taken to scatter as the model's packings do:
   it is one more packing of the same rock, if the model is right.
3. **The floor**: what the truth itself is expected to score against the lab
   curves, lab noise + d/M. R2 is a squared distance, so independent parts add;
   the model's part shrinks with M because it is scored as the replicates' mean.
4. **Indistinguishable** are the evaluated points whose objective is at most
   best + z·floor. The best point fits the specimen's accidents as well as the
   rock and can score below the truth, by up to about the floor: a point is
   told apart from the best only when its misfit exceeds the best's by more
   than the noise explains. z (`floor_multiple`) was chosen from the held-out
   benchmark over several truths (docs/benchmarks.md), not assumed.
5. **The interval** of each parameter is its range over that set.

Its limits: the interval only spans points the optimizer evaluated, so a search
that never went near the truth cannot cover it; and it is a range, not a
probability statement. The benchmark measures how often it covers the truth.
"""

from __future__ import annotations

import statistics
from dataclasses import asdict, dataclass, field
from typing import Sequence

from demcal.curves import LabTest, mean_curves
from demcal.objective import ObjectiveSettings, score_test

METHOD = "indistinguishable set"
DEFAULT_FLOOR_MULTIPLE = 1.0
# The model-side noise is the median over this many of the best evaluations:
# chaos varies over the parameter space, and the interval is about the best's neighbourhood.
NOISE_FROM_BEST_EVALUATIONS = 10
# An interval wider than this share of its bounds says the data do not pin the parameter.
WIDE_INTERVAL_SHARE = 0.5


@dataclass(frozen=True)
class EvaluatedPoint:
    index: int
    parameters: dict[str, float]
    objective: float | None
    """None for a failed evaluation."""
    replicate_dispersion: float | None = None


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
    """Median replicate dispersion over the best evaluations (R2 units)."""
    lab_noise: float | None
    lab_noise_source: str
    expected_floor: float | None
    """What the truth itself is expected to score: lab noise + model noise / M."""
    best_objective: float | None
    threshold: float | None
    """Objectives at or below it cannot be told from the best."""
    indistinguishable: list[int] = field(default_factory=list)
    """Evaluation indices of the points within the threshold (the best among them)."""
    intervals: dict[str, ParameterInterval] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    reason: str | None = None
    """Why there is no interval, when there is none."""

    def to_dict(self) -> dict:
        return asdict(self)


def lab_dispersion(lab_tests: Sequence[LabTest], objective: ObjectiveSettings = ObjectiveSettings()) -> float | None:
    """The lab side of the noise: mean over the σ3 with ≥ 2 specimens of k/(k − 1) × the mean R2 of one specimen
    against the specimens' mean; None when no σ3 has two specimens."""
    groups: dict[float, list[LabTest]] = {}
    for test in lab_tests:
        groups.setdefault(test.confining_pressure_mpa, []).append(test)
    values = []
    for pressure, specimens in groups.items():
        if len(specimens) < 2:
            continue
        mean = mean_curves([s.curves for s in specimens])
        spread = statistics.fmean(score_test(s.curves, mean, pressure, objective).r2 for s in specimens)
        values.append(spread * len(specimens) / (len(specimens) - 1))
    return statistics.fmean(values) if values else None


def noise_floor(
    points: Sequence[EvaluatedPoint], replicates: int, lab_noise: float | None = None
) -> tuple[float | None, float | None, str, float | None]:
    """(model noise, lab noise, where the lab noise came from, expected floor) from the evaluations so far."""
    scored = sorted((p for p in points if p.objective is not None), key=lambda p: p.objective)
    dispersions = [p.replicate_dispersion for p in scored if p.replicate_dispersion is not None]
    model_noise = statistics.median(dispersions[:NOISE_FROM_BEST_EVALUATIONS]) if dispersions else None
    source = "lab specimens at one σ3" if lab_noise is not None else "assumed equal to the model's packings"
    if lab_noise is None:
        lab_noise = model_noise
    elif model_noise is None:
        model_noise = lab_noise  # the mirror assumption: the model's packings scatter as the specimens do
    floor = None if model_noise is None else lab_noise + model_noise / replicates
    return model_noise, lab_noise, source, floor


def estimate_uncertainty(
    points: Sequence[EvaluatedPoint],
    bounds: dict[str, tuple[float, float]],
    replicates: int,
    lab_noise: float | None = None,
    floor_multiple: float = DEFAULT_FLOOR_MULTIPLE,
) -> Uncertainty:
    scored = sorted((p for p in points if p.objective is not None), key=lambda p: p.objective)
    model_noise, lab_noise, source, floor = noise_floor(scored, replicates, lab_noise)
    empty = Uncertainty(METHOD, floor_multiple, replicates, model_noise, lab_noise, source, None,
                        scored[0].objective if scored else None, None)
    if not scored:
        return _without_interval(empty, "no evaluation succeeded")
    if model_noise is None:
        return _without_interval(empty, "the noise is unknown: run on sample.replicates ≥ 2 packings, or give "
                                        "two or more specimens at one σ3")
    best = scored[0]
    threshold = best.objective + floor_multiple * floor
    within = [p for p in scored if p.objective <= threshold]
    intervals, warnings = {}, []
    for name, (low, high) in bounds.items():
        values = [p.parameters[name] for p in within]
        interval = ParameterInterval(best.parameters[name], min(values), max(values),
                                     (max(values) - min(values)) / (high - low))
        intervals[name] = interval
        if interval.share_of_bounds > WIDE_INTERVAL_SHARE:
            warnings.append(f"{name}: the interval spans {100 * interval.share_of_bounds:.0f} % of its bounds; "
                            "these lab tests barely constrain it")
    if len(within) == 1:
        warnings.append("only the best point lies within the noise: the search has not explored its "
                        "neighbourhood, so the interval is a point and says nothing")
    return Uncertainty(METHOD, floor_multiple, replicates, model_noise, lab_noise, source, floor, best.objective,
                       threshold, [p.index for p in within], intervals, warnings)


def _without_interval(uncertainty: Uncertainty, reason: str) -> Uncertainty:
    return Uncertainty(**{**asdict(uncertainty), "reason": reason})
