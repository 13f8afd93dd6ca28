"""A calibration's best evaluation as the API shows it (BestOut): the lab's and the simulated curves of every test,
each replicate's among them, and the macroscopic properties they give against the lab's."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel

from demcal.service.schemas.evaluations import ValueTestResultOut
from demcal.service.schemas.uncertainty import UncertaintyOut


class CurvesOut(BaseModel):
    axial_strain: list[float]
    deviatoric_stress_mpa: list[float]
    volumetric_strain: list[float] | None
    """Null for a lab test of σd–εa alone."""


class BrazilianCurveOut(BaseModel):
    platen_displacement_mm: list[float]
    force_kn: list[float]


class BestBrazilianOut(BaseModel):
    lab_tensile_strength_mpa: float
    simulated_tensile_strength_mpa: float
    r2: float
    experimental: BrazilianCurveOut | None
    """The lab's load curve, when it was given."""
    replicates: list[BrazilianCurveOut]
    """Each simulated disc's load curve."""
    diagnostics: dict


class BestTestOut(BaseModel):
    test_type: Literal["triaxial", "ucs"]
    confining_pressure_mpa: float
    r2: float | None
    experimental: CurvesOut
    simulated: CurvesOut
    """What the test was scored against: with replicates, their mean."""
    replicates: list[CurvesOut] = []
    """With replicates: each packing's curves, for the spread around the mean."""
    diagnostics: dict


class MacroComparisonOut(BaseModel):
    """The thesis's Tables 4.2/4.5: what the lab measured against what the best fit gives."""

    experimental: dict
    simulated: dict
    relative_difference: dict[str, float | None]
    """(simulated − experimental)/|experimental| for E, ν, φ, C0, each test's peak σd and, with the tests that give
    them, the UCS, the tensile strength and their ratio."""


class ResolutionOut(BaseModel):
    """The sample the answer holds for: bonded-particle microparameters are calibrated at a resolution."""

    preset: str | None
    width_mm: float
    height_mm: float
    mean_radius_mm: float
    estimated_spheres: int
    replicates: int
    statement: str


class BestOut(BaseModel):
    calibration_id: int
    evaluation_index: int
    r2: float
    parameters: dict[str, float]
    microparameters: dict[str, float]
    tests: list[BestTestOut]
    brazilian_tests: list[BestBrazilianOut] = []
    value_tests: list[ValueTestResultOut] = []
    macro_properties: MacroComparisonOut
    resolution: ResolutionOut
    uncertainty: UncertaintyOut | None = None
