"""Triaxial test curves: what the lab measures and what Yade returns."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TriaxialCurves:
    """One triaxial compression test, compression positive.

    axial_strain and volumetric_strain are fractions (engineering strains,
    compaction positive); deviatoric_stress_mpa is σ1 − σ3.
    """

    axial_strain: np.ndarray
    deviatoric_stress_mpa: np.ndarray
    volumetric_strain: np.ndarray

    @classmethod
    def from_lists(cls, axial_strain, deviatoric_stress_mpa, volumetric_strain) -> "TriaxialCurves":
        return cls(
            np.asarray(axial_strain, dtype=float),
            np.asarray(deviatoric_stress_mpa, dtype=float),
            np.asarray(volumetric_strain, dtype=float),
        )

    def to_lists(self) -> dict[str, list[float]]:
        return {
            "axial_strain": self.axial_strain.tolist(),
            "deviatoric_stress_mpa": self.deviatoric_stress_mpa.tolist(),
            "volumetric_strain": self.volumetric_strain.tolist(),
        }


@dataclass(frozen=True)
class LabTest:
    confining_pressure_mpa: float
    curves: TriaxialCurves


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
        np.mean([np.interp(strain, c.axial_strain, c.volumetric_strain) for c in replicates], axis=0),
    )
