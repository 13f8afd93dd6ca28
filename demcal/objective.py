"""The objective: the thesis's R2 reliability factor (section 2.4, appendix C) and its mean over mixed tests.

Contract:
- `r2_curve(...)` is R of one curve pair (lab Ie, simulated Ic against the axial strain): ∫(Ie − Ic)² / ∫Ie² over
  their common range (and at most `end_at`), resampled on 2·max(len) evenly spaced points by linear interpolation,
  by the trapezoid rule; `CurvesDoNotOverlap` where the ranges share no interval;
- `score_test(lab, simulated, σ3, settings)` is a compression test's term: 0.5·R(σd–εa) + 0.5·R(εv–εa), or
  R(σd–εa) alone where the lab test has no εv. With `ObjectiveSettings(pre_peak_fraction=f)`, demcal's variant for
  chaotic small samples: the curves count up to the lab's onset of dilatancy (its maximum of εv; f × its strain
  at peak σd at most, and alone without εv), plus ((peak σd simulated − lab)/lab)²;
- a test with a simulation of its own (`demcal.labtests.SimulatedTest`: the Brazilian disc) scores itself: the
  Brazilian test's term is ((σt,sim − σt,lab)/σt,lab)² against the discs' mean strength;
- `objective_value(scores, weights)` is the weighted mean of the tests' terms, each weighing its `weight`: a
  compression test its type's weight × its curve pairs / 2, a Brazilian strength its type's weight, a value test
  (demcal.labtests) its type's weight × its values. By default every curve pair and every strength or value
  weighs the same, and triaxial tests alone give the thesis's plain mean;
- `pairwise_r2` scores one replicate's curves against another's: the replicate noise (a value test's and a
  simulated test's `pairwise_term` theirs).

Why these weights: docs/lab_tests.md (the objective over mixed tests) and docs/reliability.md (tests of σd–εa
alone); why the pre-peak variant: docs/benchmarks.md (what one part in a million does to small samples).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Protocol, Sequence

import numpy as np

from demcal.curves import LabTest, LabTestType, TriaxialCurves, compression_test_type


class CurvesDoNotOverlap(ValueError):
    """The simulated and experimental strain ranges share no interval."""


@dataclass(frozen=True)
class LabTestWeights:
    """The weight of each test type in the objective's mean."""

    triaxial: float = 1.0
    ucs: float = 1.0
    brazilian: float = 0.5
    """One strength value weighs what one curve pair of a triaxial test does."""
    strength: float = 0.5
    """Per peak strength (demcal.labtests): one value, as a Brazilian strength."""
    moduli: float = 0.5
    """Per value of a moduli test (E, and ν where given)."""

    def of(self, test_type: LabTestType) -> float:
        return getattr(self, test_type.value)


def lab_test_weight(weights: LabTestWeights, test_type: LabTestType, curve_pairs: int = 2) -> float:
    """A compression test's weight in the objective's mean: its type's weight × its curve pairs / 2 (2 with εv, 1 for
    σd–εa alone), so that every curve pair weighs the same."""
    return weights.of(test_type) * curve_pairs / 2


@dataclass(frozen=True)
class ObjectiveSettings:
    pre_peak_fraction: float | None = None
    """None: the thesis's R2 over the whole common range. Otherwise the curves count only up to the lab's onset
    of dilatancy and at most this fraction of its strain at peak σd; the squared relative error of the peak σd
    is added."""
    test_weights: LabTestWeights = LabTestWeights()


def pre_peak_end(experimental: TriaxialCurves, pre_peak_fraction: float) -> float:
    """Where the variant stops comparing curves: the lab's onset of dilatancy, at most f × its peak strain."""
    end = pre_peak_fraction * experimental.axial_strain[int(np.argmax(experimental.deviatoric_stress_mpa))]
    if experimental.volumetric_strain is None:
        return end  # σd–εa alone: no onset of dilatancy to stop at
    onset_index = int(np.argmax(experimental.volumetric_strain))
    # A lab curve that dilates from its first point has no compaction stage to stop at.
    return min(end, experimental.axial_strain[onset_index]) if onset_index > 0 else end


def r2_curve(
    experimental_x: np.ndarray,
    experimental_y: np.ndarray,
    calculated_x: np.ndarray,
    calculated_y: np.ndarray,
    end_at: float = np.inf,
) -> float:
    start = max(experimental_x[0], calculated_x[0])
    end = min(experimental_x[-1], calculated_x[-1], end_at)
    if not end > start:
        raise CurvesDoNotOverlap(
            f"strain ranges [{experimental_x[0]:.3g}, {experimental_x[-1]:.3g}] and "
            f"[{calculated_x[0]:.3g}, {calculated_x[-1]:.3g}] do not overlap"
        )
    x = np.linspace(start, end, 2 * max(len(experimental_x), len(calculated_x)))
    experimental = np.interp(x, experimental_x, experimental_y)
    calculated = np.interp(x, calculated_x, calculated_y)
    experimental_area = np.trapezoid(experimental**2, x)
    if experimental_area == 0.0:
        raise ValueError("the experimental curve is zero over the common strain range")
    return float(np.trapezoid((experimental - calculated) ** 2, x) / experimental_area)


@dataclass(frozen=True)
class TestScore:
    confining_pressure_mpa: float
    r2: float
    r2_deviatoric_stress: float
    r2_volumetric_strain: float | None
    """None for a lab test without εv: its r2 is then R(σd–εa) alone."""
    peak_stress_term: float | None = None
    """((peak σd simulated − lab) / lab)², with `pre_peak_fraction` only."""
    replicate_r2: tuple[float, ...] = ()
    """With replicates: this test's R2 against each replicate alone (the score itself is against their mean)."""

    @property
    def test_type(self) -> LabTestType:
        return compression_test_type(self.confining_pressure_mpa)

    def weight(self, weights: LabTestWeights) -> float:
        return lab_test_weight(weights, self.test_type, self.curve_pairs)

    @property
    def curve_pairs(self) -> int:
        return 1 if self.r2_volumetric_strain is None else 2


def score_test(
    experimental: TriaxialCurves,
    simulated: TriaxialCurves,
    confining_pressure_mpa: float,
    settings: ObjectiveSettings = ObjectiveSettings(),
) -> TestScore:
    """R2 of one test: 0.5·R(σd–εa) + 0.5·R(εv–εa), or R(σd–εa) alone where either curve set has no εv (a lab
    test of σd alone); with `pre_peak_fraction`, plus the peak term."""
    end_at = np.inf if settings.pre_peak_fraction is None else pre_peak_end(experimental, settings.pre_peak_fraction)
    r_stress = r2_curve(
        experimental.axial_strain, experimental.deviatoric_stress_mpa,
        simulated.axial_strain, simulated.deviatoric_stress_mpa, end_at,
    )
    r_volume = None
    if experimental.volumetric_strain is not None and simulated.volumetric_strain is not None:
        r_volume = r2_curve(
            experimental.axial_strain, experimental.volumetric_strain,
            simulated.axial_strain, simulated.volumetric_strain, end_at,
        )
    r2 = r_stress if r_volume is None else 0.5 * r_stress + 0.5 * r_volume
    if settings.pre_peak_fraction is None:
        return TestScore(confining_pressure_mpa, r2, r_stress, r_volume)
    lab_peak = float(np.max(experimental.deviatoric_stress_mpa))
    peak_term = ((float(np.max(simulated.deviatoric_stress_mpa)) - lab_peak) / lab_peak) ** 2
    return TestScore(confining_pressure_mpa, r2 + peak_term, r_stress, r_volume, peak_term)


class WeighedScore(Protocol):
    """A test's score in the objective: its term and its weight (a curve test's `TestScore`, a value test's
    `demcal.labtests.ValueScore`, a simulated test's score: `demcal.labtests.BrazilianScore`)."""

    @property
    def r2(self) -> float: ...

    def weight(self, weights: LabTestWeights) -> float: ...


def objective_value(scores: Sequence[WeighedScore], weights: LabTestWeights = LabTestWeights()) -> float:
    """The weighted mean of the tests' scores, each weighing its `weight`."""
    return float(np.average([score.r2 for score in scores], weights=[score.weight(weights) for score in scores]))


def score_tests(
    lab_tests: Sequence[LabTest], simulated: Sequence[TriaxialCurves], settings: ObjectiveSettings = ObjectiveSettings()
) -> list[TestScore]:
    return [
        score_test(test.curves, curves, test.confining_pressure_mpa, settings)
        for test, curves in zip(lab_tests, simulated, strict=True)
    ]


def pairwise_r2(curves: Sequence[TriaxialCurves], confining_pressure_mpa: float,
                settings: ObjectiveSettings = ObjectiveSettings(), volumetric_strain: bool = True) -> float:
    """Mean R2 of each curve scored against each other one, as if one were the lab's and the other the model's.

    For replicate simulations it is what the truth would score against a specimen made on another packing;
    for several lab specimens at one σ3, how far the specimens themselves scatter. `volumetric_strain` False
    scores σd–εa alone, as a lab test without εv is scored (a pair in which one has no εv is scored so anyway)."""
    if not volumetric_strain:
        curves = [replace(c, volumetric_strain=None) for c in curves]
    return float(np.mean([score_test(a, b, confining_pressure_mpa, settings).r2
                          for i, a in enumerate(curves) for j, b in enumerate(curves) if i != j]))
