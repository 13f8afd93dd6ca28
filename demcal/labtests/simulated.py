"""A lab test with a simulation of its own (the Brazilian disc): the seam for such test types.

Contract, in the order an evaluation meets it:
- its type asks for one simulation, `simulation`, a name the executor knows (its Yade script and input builder:
  `demcal.worker.simulations.SIMULATIONS`). An evaluation with one or more specimens of the type runs it once per
  packing, after the compression runs (`demcal.calibration.simulation_runs`); every specimen of the type shares
  those runs, as every lab specimen at one σ3 shares that σ3's;
- a run's output document is read by `read_output`, in the worker, into a specimen of the same class: the model's
  specimen, whose `values()` are what the simulation measured, as a lab specimen's are what the lab measured. An
  output it cannot read raises ValueError, KeyError or TypeError, and the run fails with that reason;
- `score(simulated)` is the lab specimen's term in the objective against the model's specimens (one per packing,
  every run of the simulation having succeeded): any score with `r2` (the term) and `weight(weights)`
  (`demcal.objective.WeighedScore`). By default a `SimulatedScore`: the mean over its values of
  ((simulated − lab)/lab)², each simulated value the mean over the packings, as a value test's;
- `weight(weights)` is the specimen's weight in the objective and in the replicate noise: by default its type's
  weight in `LabTestWeights` (the field named `test_type`) × its values, so that each value weighs as much as one
  curve pair or one Brazilian strength; a type the weights do not name yet says its own;
- `pairwise_term(specimens)` (with M ≥ 2 packings, and for two or more lab specimens of the type) scores each
  specimen against each other one as if one were the lab's: what packing differences (or the specimens'
  scatter) alone cost the term;
- `lower_bound(partial)` bounds its term while its run has not finished (early stopping, one packing): `partial`
  is what the run has streamed, None while executors stream nothing from such simulations; 0 unless the type knows
  better. A finished run counts its exact score;
- `features()` names the surrogate's feature of each value (docs/bayesian.md); specimens of one type with the same
  names share each feature's Gaussian process, each a lab specimen of it;
- `to_dict` / `from_dict` round-trip a specimen (its stored form).

A new type is a subclass in its own module, registered in `demcal.labtests.SIMULATED_TEST_TYPES`, with its
simulation registered on the worker's side (docs/extending.md: "A lab-test type with a simulation of its own").
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar, Self, Sequence

import numpy as np

from demcal.labtests.base import relative_squared_error

if TYPE_CHECKING:
    from demcal.objective import LabTestWeights, WeighedScore


@dataclass(frozen=True)
class SimulatedScore:
    """The default score of a simulated test: its lab specimen, the model's values (means over the packings) and
    its term."""

    test: SimulatedTest
    simulated: dict[str, float]
    r2: float
    """The mean over its values of ((simulated − lab)/lab)²."""
    replicate_r2: tuple[float, ...] = ()
    """With replicates: the term against each packing's specimen alone."""

    def weight(self, weights: LabTestWeights) -> float:
        return self.test.weight(weights)


class SimulatedTest(ABC):
    """One specimen of a test type with a simulation of its own, the lab's or the model's (see the module's
    contract)."""

    test_type: ClassVar[str]
    """The type's name, as requests, storage and `LabTestWeights` spell it; its key in `SIMULATED_TEST_TYPES`."""
    simulation: ClassVar[str]
    """The simulation its type asks the executor for, by name ("brazilian")."""
    label: ClassVar[str]
    """How a message names a run of it: "Brazilian test" (its failures: "Brazilian test, replicate 1: …")."""
    samples: ClassVar[str]
    """How a message names its simulated samples: "Brazilian discs"."""

    @classmethod
    @abstractmethod
    def read_output(cls, document: dict) -> Self:
        """The model's specimen from its simulation's output document (JSON), or ValueError, KeyError or
        TypeError where the document does not give one."""

    @abstractmethod
    def values(self) -> dict[str, float]:
        """What the specimen measured, by name, in the units the name says: the lab's for a lab specimen (no value is
        0), the simulation's for a simulated one."""

    def score(self, simulated: Sequence[Self]) -> WeighedScore:
        """This lab specimen's score against the model's specimens, one per packing."""
        lab = self.values()
        per_packing = [s.values() for s in simulated]
        mean = {name: float(np.mean([values[name] for values in per_packing])) for name in lab}

        def term(values: dict[str, float]) -> float:
            return float(np.mean([relative_squared_error(lab[name], values[name]) for name in lab]))

        return SimulatedScore(self, mean, term(mean),
                              tuple(term(values) for values in per_packing) if len(per_packing) > 1 else ())

    @classmethod
    def pairwise_term(cls, specimens: Sequence[Self]) -> float:
        """The mean term of each specimen's values against each other one's, as if one were the lab's."""
        values = [s.values() for s in specimens]
        return float(np.mean([np.mean([relative_squared_error(a[name], b[name]) for name in a])
                              for i, a in enumerate(values) for j, b in enumerate(values) if i != j]))

    def weight(self, weights: LabTestWeights) -> float:
        return float(getattr(weights, self.test_type)) * len(self.values())

    def lower_bound(self, partial: Self | None) -> float:
        """A lower bound of its term before its run has finished (`partial`: what the run streamed, if anything)."""
        return 0.0

    def features(self) -> dict[str, str]:
        """For each value's name: the surrogate's feature name."""
        return {name: f"{self.label}: {name}" for name in self.values()}

    @abstractmethod
    def to_dict(self) -> dict:
        """What `from_dict` reads back."""

    @classmethod
    @abstractmethod
    def from_dict(cls, document: dict) -> Self: ...
