"""The Brazilian (indirect tensile) test: a disc loaded across a diameter, scored on its tensile strength.

Its simulation is the disc's own ("brazilian": `yade_scripts/brazilian.py`), run once per packing and shared by
every Brazilian specimen of the calibration. Its term is ((σt,sim − σt,lab)/σt,lab)² against the mean strength of
the discs, and a strength weighs its type's weight (`LabTestWeights.brazilian`, one curve pair's by default).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

import numpy as np

from demcal.curves import LabTestType
from demcal.labtests.base import relative_squared_error
from demcal.labtests.simulated import SimulatedTest

if TYPE_CHECKING:
    from demcal.objective import LabTestWeights

TENSILE_STRENGTH = "tensile_strength_mpa"


@dataclass(frozen=True)
class BrazilianScore:
    lab_tensile_strength_mpa: float
    simulated_tensile_strength_mpa: float
    """With replicates: their mean."""
    r2: float
    """((simulated − lab) / lab)², the test's term in the objective."""
    replicate_r2: tuple[float, ...] = ()
    test_type = LabTestType.BRAZILIAN

    def weight(self, weights: "LabTestWeights") -> float:
        return weights.brazilian


@dataclass(frozen=True)
class BrazilianTest(SimulatedTest):
    """A Brazilian test, lab or simulated: σt = 2P/(πDt) from the peak load P of a disc of diameter D and thickness
    t, and optionally its load curve."""

    tensile_strength_mpa: float
    platen_displacement_mm: np.ndarray | None = None
    force_kn: np.ndarray | None = None
    test_type = LabTestType.BRAZILIAN
    simulation = "brazilian"
    label = "Brazilian test"
    samples = "Brazilian discs"

    @classmethod
    def read_output(cls, document: dict) -> "BrazilianTest":
        disc = cls.from_dict(document)
        if not math.isfinite(disc.tensile_strength_mpa):
            raise ValueError(f"tensile strength is {disc.tensile_strength_mpa}")
        return disc

    def values(self) -> dict[str, float]:
        return {TENSILE_STRENGTH: self.tensile_strength_mpa}

    def score(self, simulated: Sequence["BrazilianTest"]) -> BrazilianScore:
        return score_brazilian(self, simulated)

    def features(self) -> dict[str, str]:
        return {TENSILE_STRENGTH: f"Brazilian: {TENSILE_STRENGTH}"}

    def curve_lists(self) -> dict[str, list[float]] | None:
        if self.platen_displacement_mm is None or self.force_kn is None:
            return None
        return {"platen_displacement_mm": self.platen_displacement_mm.tolist(), "force_kn": self.force_kn.tolist()}

    def to_dict(self) -> dict:
        return {"tensile_strength_mpa": self.tensile_strength_mpa, **(self.curve_lists() or {})}

    @classmethod
    def from_dict(cls, document: dict) -> "BrazilianTest":
        curve = [document.get(name) for name in ("platen_displacement_mm", "force_kn")]
        return cls(float(document["tensile_strength_mpa"]),
                   *(None if values is None else np.asarray(values, dtype=float) for values in curve))


def score_brazilian(lab: BrazilianTest, simulated: Sequence[BrazilianTest]) -> BrazilianScore:
    """The lab strength against the mean of the replicates' strengths (one replicate without replicates)."""
    strengths = [s.tensile_strength_mpa for s in simulated]
    mean = float(np.mean(strengths))
    per_replicate = tuple(relative_squared_error(lab.tensile_strength_mpa, s) for s in strengths) \
        if len(strengths) > 1 else ()
    return BrazilianScore(lab.tensile_strength_mpa, mean, relative_squared_error(lab.tensile_strength_mpa, mean),
                          per_replicate)
