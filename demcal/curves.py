"""Lab tests and their curves: what the lab measures and what Yade returns.

Types of test: triaxial compression, unconfined compression (UCS: a
triaxial at σ3 = 0, scored like one), and the types in `demcal.labtests`:
the tests whose results are values read off a compression test (peak
strengths, elastic moduli) and those with a simulation of their own (the
Brazilian disc, whose result is a tensile strength).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np


class LabTestType(StrEnum):
    TRIAXIAL = "triaxial"
    UCS = "ucs"
    BRAZILIAN = "brazilian"
    STRENGTH = "strength"
    """A peak strength (σ3, peak σ1): a point of the strength envelope (demcal.labtests.strength)."""
    MODULI = "moduli"
    """Elastic moduli E and ν at σ3 over a stated stress range (demcal.labtests.moduli)."""


def compression_test_type(confining_pressure_mpa: float) -> LabTestType:
    """A compression test at σ3 = 0 is unconfined (UCS); any other is triaxial."""
    return LabTestType.UCS if confining_pressure_mpa == 0 else LabTestType.TRIAXIAL


@dataclass(frozen=True)
class TriaxialCurves:
    """One triaxial compression test, compression positive.

    axial_strain and volumetric_strain are fractions (engineering strains,
    compaction positive); deviatoric_stress_mpa is σ1 − σ3. volumetric_strain
    is None for a lab test that measured σd–εa alone (published curves often
    give no εv); a simulation always gives it.
    """

    axial_strain: np.ndarray
    deviatoric_stress_mpa: np.ndarray
    volumetric_strain: np.ndarray | None

    @classmethod
    def from_lists(cls, axial_strain, deviatoric_stress_mpa, volumetric_strain=None) -> "TriaxialCurves":
        return cls(
            np.asarray(axial_strain, dtype=float),
            np.asarray(deviatoric_stress_mpa, dtype=float),
            None if volumetric_strain is None else np.asarray(volumetric_strain, dtype=float),
        )

    @property
    def has_volumetric_strain(self) -> bool:
        return self.volumetric_strain is not None

    @property
    def simulated_volumetric_strain(self) -> np.ndarray:
        """εv of curves that must have it (a simulation's); TypeError for a lab test of σd–εa alone."""
        if self.volumetric_strain is None:
            raise TypeError("these curves have no volumetric strain (a lab test of σd–εa alone)")
        return self.volumetric_strain

    def to_lists(self) -> dict[str, list[float] | None]:
        """The three curves as lists; volumetric_strain None where the test has none."""
        return {
            "axial_strain": self.axial_strain.tolist(),
            "deviatoric_stress_mpa": self.deviatoric_stress_mpa.tolist(),
            "volumetric_strain": None if self.volumetric_strain is None else self.volumetric_strain.tolist(),
        }


@dataclass(frozen=True)
class LabTest:
    """A triaxial compression test; at σ3 = 0, an unconfined one."""

    confining_pressure_mpa: float
    curves: TriaxialCurves

    @property
    def test_type(self) -> LabTestType:
        return compression_test_type(self.confining_pressure_mpa)

    @property
    def curve_pairs(self) -> int:
        """How many curve pairs R2 scores: σd–εa and εv–εa, or σd–εa alone for a test without εv."""
        return 2 if self.curves.has_volumetric_strain else 1


def mean_curves(replicates: "list[TriaxialCurves]") -> TriaxialCurves:
    """The pointwise mean of replicate simulations (other packings, same microparameters).

    Over the strain range every replicate reaches (each stops at its own
    post-peak drop), on as many evenly spaced points as the longest has.
    """
    if len(replicates) == 1:
        return replicates[0]
    start = max(float(c.axial_strain[0]) for c in replicates)
    end = min(float(c.axial_strain[-1]) for c in replicates)
    strain = np.linspace(start, end, max(len(c.axial_strain) for c in replicates))
    return TriaxialCurves(
        strain,
        np.mean([np.interp(strain, c.axial_strain, c.deviatoric_stress_mpa) for c in replicates], axis=0),
        np.mean([np.interp(strain, c.axial_strain, c.simulated_volumetric_strain) for c in replicates], axis=0),
    )
