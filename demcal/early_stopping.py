"""A certain lower bound of an evaluation's objective from its simulations' partial curves.

Contract:
- `r2_curve_lower_bound(...)` bounds one curve pair's R from the simulated curve streamed so far: whatever the
  simulation does next, its final R is at least this;
- `score_lower_bound(lab, partial, settings)` bounds one compression test's score the same way (the pre-peak
  variant's peak term included);
- `r2_lower_bound(lab_tests, simulated_tests, outcomes, settings, value_tests)` bounds the objective of one
  packing's simulations, some still partial: finished runs count their exact score, partial ones their bound, a
  test not started 0, a simulation of its own not finished (the disc) its test's `lower_bound` (0 by default), a
  value test without a bound of its own 0.

It holds for one packing (M = 1): evaluations on M ≥ 2 packings always run to their end. The proof (the
trapezoid rule's Peano kernel on the merged grid, the range that can only grow) is in
docs/early_stopping.md.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from demcal.curves import LabTest, TriaxialCurves
from demcal.labtests import SimulatedTest, ValueTest
from demcal.objective import (
    ObjectiveSettings,
    lab_test_weight,
    pre_peak_end,
    score_test,
)


def _strictly_increasing(x: np.ndarray) -> bool:
    return bool(np.all(np.diff(x) > 0.0))


def _piecewise(knots: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Segment lengths and slopes of the linear interpolant through (knots, values)."""
    lengths = np.diff(knots)
    return lengths, np.diff(values) / lengths


def _square_integral(lengths: np.ndarray, left: np.ndarray, right: np.ndarray) -> float:
    """∫ of the square of a function linear on each segment, exactly."""
    return float(np.sum(lengths / 3.0 * (left**2 + left * right + right**2)))


def _square_kinks(knots: np.ndarray, values: np.ndarray) -> tuple[float, float]:
    """(Σ positive, Σ negative magnitudes) of the derivative jumps of f² at the interior knots of the linear
    interpolant f: 2·f(c)·(slope right − slope left)."""
    if len(knots) < 3:
        return 0.0, 0.0
    _, slopes = _piecewise(knots, values)
    jumps = 2.0 * values[1:-1] * np.diff(slopes)
    return float(np.sum(np.maximum(jumps, 0.0))), float(np.sum(np.maximum(-jumps, 0.0)))


def _knots(lo: float, hi: float, *breakpoints: np.ndarray) -> np.ndarray:
    inside = [b[(b > lo) & (b < hi)] for b in breakpoints]
    return np.unique(np.concatenate([[lo, hi], *inside]))


def r2_curve_lower_bound(
    experimental_x: np.ndarray,
    experimental_y: np.ndarray,
    partial_x: np.ndarray,
    partial_y: np.ndarray,
    end_at: float = np.inf,
) -> float:
    """A lower bound of `r2_curve(experimental, final simulated, end_at)` for any final curve that begins with
    the partial one (the module's docstring says why)."""
    if len(partial_x) < 2 or not (_strictly_increasing(experimental_x) and _strictly_increasing(partial_x)):
        return 0.0
    start = max(float(experimental_x[0]), float(partial_x[0]))
    range_end = min(float(experimental_x[-1]), end_at)
    if not range_end > start:
        return 0.0
    reached = float(partial_x[-1])
    final_points_at_least = max(len(experimental_x), len(partial_x))
    step = (range_end - start) / (2 * final_points_at_least - 1)

    knots = _knots(start, range_end, experimental_x)
    lab = np.interp(knots, experimental_x, experimental_y)
    lengths, lab_slopes = _piecewise(knots, lab)
    convex_kinks, _ = _square_kinks(knots, lab)
    denominator = (_square_integral(lengths, lab[:-1], lab[1:]) + step**2 / 4.0 * float(np.sum(lab_slopes**2 * lengths))
                   + step**2 / 8.0 * convex_kinks)

    known_end = range_end if reached >= range_end else reached - step
    if not known_end > start or denominator <= 0.0:
        return 0.0
    knots = _knots(start, known_end, experimental_x, partial_x)
    residual = np.interp(knots, experimental_x, experimental_y) - np.interp(knots, partial_x, partial_y)
    lengths, _ = _piecewise(knots, residual)
    # The kinks up to x_k: where the grid interval that straddles known_end lies, they may all be inside it.
    kink_knots = _knots(start, min(reached, range_end), experimental_x, partial_x)
    kink_residual = np.interp(kink_knots, experimental_x, experimental_y) - np.interp(kink_knots, partial_x, partial_y)
    _, concave_kinks = _square_kinks(kink_knots, kink_residual)
    numerator = _square_integral(lengths, residual[:-1], residual[1:]) - step**2 / 8.0 * concave_kinks
    return max(0.0, numerator / denominator)


def score_lower_bound(experimental: TriaxialCurves, partial: TriaxialCurves,
                           settings: ObjectiveSettings = ObjectiveSettings()) -> float:
    """A lower bound of `score_test(experimental, final, …).r2` for any final curve that begins with `partial`."""
    end_at = np.inf if settings.pre_peak_fraction is None else pre_peak_end(experimental, settings.pre_peak_fraction)
    stress_bound = r2_curve_lower_bound(experimental.axial_strain, experimental.deviatoric_stress_mpa,
                                        partial.axial_strain, partial.deviatoric_stress_mpa, end_at)
    if experimental.volumetric_strain is None or partial.volumetric_strain is None:
        bound = stress_bound  # scored on σd–εa alone, as `score_test` scores it
    else:
        bound = 0.5 * stress_bound + 0.5 * r2_curve_lower_bound(
            experimental.axial_strain, experimental.volumetric_strain, partial.axial_strain,
            partial.volumetric_strain, end_at)
    if settings.pre_peak_fraction is not None and len(partial.deviatoric_stress_mpa):
        lab_peak = float(np.max(experimental.deviatoric_stress_mpa))
        peak_so_far = float(np.max(partial.deviatoric_stress_mpa))
        if peak_so_far > lab_peak:
            bound += ((peak_so_far - lab_peak) / lab_peak) ** 2
    return bound


def r2_lower_bound(
    lab_tests: Sequence[LabTest],
    simulated_tests: Sequence[SimulatedTest],
    outcomes: Sequence,
    settings: ObjectiveSettings = ObjectiveSettings(),
    value_tests: Sequence[ValueTest] = (),
) -> float:
    """A lower bound of the objective of one packing's simulations, some of them still partial.

    `outcomes` are `SimulationOutcome`s of replicate 0: finished ones count their exact score, partial ones
    (`stopped_early`) the bound of their curves so far (a value test's `lower_bound`), missing or curveless ones
    0."""
    compression = {o.confining_pressure_mpa: o for o in outcomes if o.simulation is None and o.replicate == 0}
    own: dict = {}
    for outcome in outcomes:
        if outcome.simulation is not None and outcome.replicate == 0:
            own.setdefault(outcome.simulation, outcome)
    terms, weights = [], []
    for test in lab_tests:
        outcome = compression.get(test.confining_pressure_mpa)
        term = 0.0
        if outcome is not None and not outcome.failure and isinstance(outcome.curves, TriaxialCurves):
            if outcome.stopped_early:
                term = score_lower_bound(test.curves, outcome.curves, settings)
            elif len(outcome.curves.axial_strain) >= 2:
                term = score_test(test.curves, outcome.curves, test.confining_pressure_mpa, settings).r2
        terms.append(term)
        weights.append(lab_test_weight(settings.test_weights, test.test_type, test.curve_pairs))
    for simulated_test in simulated_tests:
        run = own.get(simulated_test.simulation)
        specimen = run.curves if run is not None and not run.failure and \
            isinstance(run.curves, type(simulated_test)) else None
        if run is not None and specimen is not None and not run.stopped_early:
            terms.append(simulated_test.score([specimen]).r2)
        else:
            terms.append(simulated_test.lower_bound(specimen))
        weights.append(simulated_test.weight(settings.test_weights))
    for value_test in value_tests:
        outcome = compression.get(value_test.confining_pressure_mpa)
        term = 0.0
        if outcome is not None and not outcome.failure and isinstance(outcome.curves, TriaxialCurves):
            if outcome.stopped_early:
                term = value_test.lower_bound(outcome.curves)
            else:
                score = value_test.score([outcome.curves])
                term = 0.0 if isinstance(score, str) else score.r2
        terms.append(term)
        weights.append(value_test.weight(settings.test_weights))
    return float(np.average(terms, weights=weights)) if sum(weights) > 0 else 0.0
