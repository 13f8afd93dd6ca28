"""A lab test whose result is values read off one compression simulation, not curves: the seam for such test types.

Contract:
- a `ValueTest` is one lab specimen's values at one σ3 (`lab_values`, by name), and says how to read the same
  values off a simulated compression test at that σ3 (`read`, or why the curves cannot give them);
- `score(runs)` compares the lab's values with the mean over the model's packings of each simulated value: the
  mean of the squared relative errors of its values, ((simulated − lab)/lab)², a relative squared error as R2 of a
  curve pair is; or a reason, where some run cannot give a value;
- its weight in the objective is its type's weight (`LabTestWeights`) × its number of values, so that each value
  weighs as much as one curve pair or one Brazilian strength;
- `lower_bound(partial)` is a lower bound of its term from a run stopped before its end (early stopping): 0 unless
  the type knows better;
- `features()` names the surrogate's feature of each value (docs/bayesian.md): a value that is a feature the
  compression tests already have (the peak σd at σ3, the tangent modulus at 40–60 % of the peak) takes its name,
  so that the surrogate fits one Gaussian process to it and counts the value as one more lab specimen of it.

A new type is a subclass in its own module, registered in `demcal.labtests.VALUE_TEST_TYPES` (docs/extending.md).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Callable, ClassVar, Sequence

import numpy as np

from demcal.curves import LabTestType, TriaxialCurves

if TYPE_CHECKING:
    from demcal.objective import LabTestWeights


def relative_squared_error(lab: float, simulated: float) -> float:
    return ((simulated - lab) / lab) ** 2


@dataclass(frozen=True)
class ValueScore:
    test_type: LabTestType
    confining_pressure_mpa: float
    lab: dict[str, float]
    simulated: dict[str, float]
    """The mean over the model's packings of each value."""
    r2: float
    """The test's term in the objective: the mean over its values of ((simulated − lab)/lab)²."""
    replicate_r2: tuple[float, ...] = ()
    """With replicates: the term against each replicate's values alone."""

    def weight(self, weights: "LabTestWeights") -> float:
        return weights.of(self.test_type) * len(self.lab)

    def to_dict(self) -> dict:
        return {**asdict(self), "test_type": self.test_type.value, "replicate_r2": list(self.replicate_r2)}


class ValueTest(ABC):
    """One lab specimen's values at σ3, read off the model's compression test at σ3 (see the module's contract)."""

    test_type: ClassVar[LabTestType]
    confining_pressure_mpa: float

    @abstractmethod
    def lab_values(self) -> dict[str, float]:
        """The lab's values by name, in the units the name says (no value is 0)."""

    @abstractmethod
    def read(self, curves: TriaxialCurves) -> dict[str, float] | str:
        """The same values read off simulated curves at this σ3 (every name of `lab_values`), or why they cannot
        be read."""

    @abstractmethod
    def features(self) -> dict[str, tuple[str, Callable[[TriaxialCurves], float]]]:
        """For each value's name: the surrogate's feature name and how it reads the feature off curves (NaN where
        it cannot)."""

    @abstractmethod
    def to_dict(self) -> dict:
        """What `from_dict` reads back, with the type's name under "test_type"."""

    @classmethod
    @abstractmethod
    def from_dict(cls, document: dict) -> "ValueTest": ...

    def weight(self, weights: "LabTestWeights") -> float:
        return weights.of(self.test_type) * len(self.lab_values())

    def lower_bound(self, partial: TriaxialCurves) -> float:
        """A lower bound of the term from curves recorded until the run was stopped."""
        return 0.0

    def describe(self) -> str:
        return f"{self.test_type.value} test at σ3 = {self.confining_pressure_mpa:g} MPa"

    def pairwise_term(self, runs: Sequence[TriaxialCurves]) -> float:
        """The term of each run's values scored against each other run's, as if one were the lab specimen: what
        packing differences alone cost this test (`demcal.objective.pairwise_r2` for curves); NaN where a run
        cannot give its values."""
        read = [self.read(curves) for curves in runs]
        if any(isinstance(r, str) for r in read):
            return float("nan")
        values = [r for r in read if not isinstance(r, str)]
        return float(np.mean([np.mean([relative_squared_error(a[name], b[name]) for name in a])
                              for i, a in enumerate(values) for j, b in enumerate(values) if i != j]))

    def score(self, runs: Sequence[TriaxialCurves]) -> ValueScore | str:
        lab = self.lab_values()
        read = [self.read(curves) for curves in runs]
        reasons = [r for r in read if isinstance(r, str)]
        if reasons:
            return f"{self.describe()}: {reasons[0]}"
        per_run = [r for r in read if not isinstance(r, str)]
        simulated = {name: float(np.mean([values[name] for values in per_run])) for name in lab}

        def term(values: dict[str, float]) -> float:
            return float(np.mean([relative_squared_error(lab[name], values[name]) for name in lab]))

        return ValueScore(self.test_type, self.confining_pressure_mpa, dict(lab), simulated, term(simulated),
                          tuple(term(values) for values in per_run) if len(per_run) > 1 else ())
