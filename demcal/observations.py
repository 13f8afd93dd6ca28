"""What the surrogate learns from evaluations, live or stored, and the calibration's posterior from all of them.

Contract:
- `outcome_curves(outcomes)` gives each replicate's curves per σ3 and each replicate's specimen per simulation of
  its own (the discs), from a live evaluation;
  the worker rebuilds the same from the stored rows (`demcal.calibration.StoredEvaluation`), so that
  `observation(...)` is identical for an evaluation met live or on replay.
- `posterior_uncertainty(...)` is the default interval method ("surrogate posterior"): the surrogate of every
  successful evaluation, its posterior, and an `Uncertainty` whose intervals are the 95 % credible intervals (the
  50 % and 90 % ones, the samples, the correlations and the predictive bands in `Uncertainty.posterior`).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Mapping, Sequence

from demcal.curves import LabTest, TriaxialCurves
from demcal.labtests import SimulatedTest, ValueTest
from demcal.multifidelity import fit_surrogate
from demcal.posterior import PosteriorSettings, sample_posterior
from demcal.scatter_prior import ScatterPrior
from demcal.surrogate import FeatureSpace, Observation
from demcal.uncertainty import (
    NOISE_LIKELIHOOD,
    SURROGATE_POSTERIOR,
    WIDE_INTERVAL_SHARE,
    EvaluatedPoint,
    ParameterInterval,
    Uncertainty,
    estimate_uncertainty,
)

MIN_EFFECTIVE_SAMPLES = 50
"""Below this, the posterior's importance weights rest on too few draws to trust its tails."""


def outcome_curves(outcomes: Sequence) -> tuple[dict[float, list[TriaxialCurves]], dict[str, list[SimulatedTest]]]:
    """(each replicate's curves per σ3, each replicate's specimen per simulation of its own) of one evaluation's
    `SimulationOutcome`s."""
    curves: dict[float, list[TriaxialCurves]] = {}
    specimens: dict[str, list[SimulatedTest]] = {}
    for outcome in outcomes:
        if outcome.simulation is None and isinstance(outcome.curves, TriaxialCurves):
            curves.setdefault(outcome.confining_pressure_mpa, []).append(outcome.curves)
        elif outcome.simulation is not None and isinstance(outcome.curves, SimulatedTest):
            specimens.setdefault(outcome.simulation, []).append(outcome.curves)
    return curves, specimens


def observation(space: FeatureSpace, x: tuple[float, ...], failed: bool,
                curves_by_pressure: dict[float, list[TriaxialCurves]] | None,
                specimens: Mapping[str, Sequence[SimulatedTest]]) -> Observation | None:
    """What the surrogate learns from one evaluation: a failure, its features, or nothing when a successful
    evaluation's curves are not known."""
    if failed:
        return Observation(x, None)
    if curves_by_pressure is None:
        return None
    features, variance, per_packing = space.simulated_in_full(curves_by_pressure, specimens)
    packings = max([len(runs) for runs in (*curves_by_pressure.values(), *specimens.values())] + [1])
    return Observation(x, features, variance, packings, per_packing)


def posterior_uncertainty(
    lab_tests: Sequence[LabTest],
    simulated_tests: Sequence[SimulatedTest],
    bounds: dict[str, tuple[float, float]],
    observations: Sequence[Observation],
    points: Sequence[EvaluatedPoint],
    replicates: int,
    lab_noise: float | None = None,
    seed: int = 0,
    value_tests: Sequence[ValueTest] = (),
    low_fidelity_observations: Sequence[Observation] = (),
    scatter_prior: ScatterPrior | None = None,
) -> Uncertainty:
    """The surrogate posterior's credible intervals, beside the R2 figures of `estimate_uncertainty`; with
    `low_fidelity_observations` (a cheap sample's), of the two-fidelity surrogate (`demcal.multifidelity`); with a
    `scatter_prior`, its noise pooled with the sample's measured packing scatter (`demcal.scatter_prior`)."""
    base = replace(estimate_uncertainty(points, bounds, replicates, lab_noise, method=NOISE_LIKELIHOOD),
                   method=SURROGATE_POSTERIOR, intervals={}, warnings=[], threshold=None, indistinguishable=[],
                   effective_points=None)
    space = FeatureSpace.of(lab_tests, simulated_tests, value_tests, scatter_prior)
    surrogate = fit_surrogate(list(bounds.values()), space, observations, low_fidelity_observations, seed)
    posterior = sample_posterior(surrogate, PosteriorSettings(seed=seed), list(bounds))
    if posterior is None:
        return replace(base, reason=f"too few successful evaluations for a surrogate "
                                    f"(at least {surrogate.min_points} per lab feature)")
    scored = sorted((p for p in points if p.r2 is not None), key=lambda p: p.r2)  # type: ignore[arg-type,return-value]
    best = scored[0].parameters if scored else dict(zip(bounds, posterior.maximum, strict=True))
    intervals, warnings = {}, list(posterior.trade_offs)
    for name in bounds:
        credible = posterior.intervals[name]["95"]
        intervals[name] = ParameterInterval(best[name], credible.lower, credible.upper, credible.share_of_bounds)
        if credible.share_of_bounds > WIDE_INTERVAL_SHARE:
            pinned_by = ", ".join(f"{value} ({100 * share:.0f} %)"
                                  for value, share in posterior.information.get(name, {}).items())
            warnings.append(f"{name}: the 95 % credible interval spans {100 * credible.share_of_bounds:.0f} % of "
                            "its bounds; these lab tests barely constrain it"
                            + (f" (what they tell of it comes from {pinned_by}: more specimens of those, or a "
                               "larger sample, would narrow it)" if pinned_by else ""))
    for name, (test, share) in posterior.single_specimens.items():
        warnings.append(f"{name}: {100 * share:.0f} % of what the lab tests tell of it comes from one specimen, the "
                        f"{test} test's: how that specimen's packing differs from the model's is read as {name}, and "
                        "nothing in the fit can show it; a second specimen of that test would")
    if posterior.birge_ratio > 1.0:
        warnings.append(f"the best fit misses the lab values by more than their noise: the noise was scaled by "
                        f"{posterior.birge_ratio:.2g} (a model that cannot match this rock everywhere)")
    missed = [band.name for band in posterior.bands if not band.covers_lab]
    if missed:
        warnings.append(f"lab values outside the posterior's 95 % predictive band: {', '.join(missed)}")
    if scatter_prior is not None and scatter_prior.extrapolated_from is not None:
        measured = scatter_prior.extrapolated_from
        warnings.append(f"the packing scatter in the noise was measured on the {measured['width_mm']:g} × "
                        f"{measured['height_mm']:g} mm prism and scaled to this sample's spheres (as 1/√N), not "
                        "measured at this size: scatter points or sample.replicates ≥ 2 measure it here")
    if replicates == 1 and not lab_noise and scatter_prior is None and \
            not any(o.replicate_variance is not None for o in observations):
        warnings.append("the noise is learned from the scatter of the evaluations about the surrogate's trend alone: "
                        "run on sample.replicates ≥ 2 packings, or give two specimens at one σ3, to measure the "
                        "scatter between specimens")
    if posterior.effective_sample_size < MIN_EFFECTIVE_SAMPLES:
        warnings.append(f"the posterior rests on {posterior.effective_sample_size:.0f} effective draws: its "
                        "intervals are rough")
    return replace(base, intervals=intervals, warnings=warnings, posterior=posterior.to_dict())
