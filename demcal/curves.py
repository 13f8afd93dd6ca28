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
