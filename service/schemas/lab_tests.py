"""The lab tests a request carries, in demcal's units and signs: a triaxial or unconfined curve (LabTestIn) and a
Brazilian test (BrazilianTestIn), each refused unless it can be scored; the limits they are held to; the check that
no specimen is given twice; and the simulation's strain limit that the lab's longest curve sets (`stored_loading`)."""

from __future__ import annotations

from pydantic import Field, model_validator

from demcal.calibration import MIN_CURVE_POINTS
from demcal.presets import LoadingProtocol
from demcal.service import plausibility
from demcal.service.schemas.base import StrictModel

MAX_POINTS_PER_TEST = 20_000
MAX_TESTS = 12
MAX_DEVIATORIC_STRESS_MPA = 10_000.0


def check_distinct_specimens(tests: list["LabTestIn"]) -> None:
    """Several specimens may share a σ3; the same specimen twice would count its accidents twice."""
    seen: dict[tuple, int] = {}
    for index, test in enumerate(tests):
        key = (test.confining_pressure_mpa, tuple(test.axial_strain), tuple(test.deviatoric_stress_mpa),
               tuple(test.volumetric_strain or ()))
        if key in seen:
            raise ValueError(f"tests {seen[key]} and {index} are the same specimen (identical curves at σ3 = "
                             f"{test.confining_pressure_mpa:g} MPa): give each specimen once")
        seen[key] = index


class LabTestIn(StrictModel):
    """One triaxial test; at σ3 = 0, an unconfined compression (UCS) test. Compression is positive for stress and
    strain. Without volumetric_strain (null or absent), R2 scores its σd–εa curve alone, at half a test's weight
    (one curve pair instead of two)."""

    confining_pressure_mpa: float = Field(ge=0, le=1000, description="σ3 = σ2, MPa; 0 for an unconfined "
                                          "compression (UCS) test, whose deviatoric stress is σ1")
    axial_strain: list[float] = Field(description="axial engineering strain, fraction (0.005 = 0.5 %), increasing")
    deviatoric_stress_mpa: list[float] = Field(description="σ1 − σ3, MPa")
    volumetric_strain: list[float] | None = Field(
        None, description="volumetric strain, fraction, compaction positive, one value per point; null or absent "
        "for a test of σd–εa alone, which is then scored on σd–εa only")

    @model_validator(mode="after")
    def _curves_are_scorable(self) -> "LabTestIn":
        volumetric = self.volumetric_strain
        lengths = {len(self.axial_strain), len(self.deviatoric_stress_mpa)}
        if volumetric is not None:
            lengths.add(len(volumetric))
        if len(lengths) != 1:
            given = "" if volumetric is None else f", {len(volumetric)}"
            raise ValueError(
                f"axial_strain, deviatoric_stress_mpa{'' if volumetric is None else ' and volumetric_strain'} must "
                f"have equal lengths, got {len(self.axial_strain)}, {len(self.deviatoric_stress_mpa)}{given}"
                + (" (a test without εv: omit volumetric_strain, or give it null)" if volumetric == [] else "")
            )
        points = len(self.axial_strain)
        if points < MIN_CURVE_POINTS:
            raise ValueError(f"a test needs at least {MIN_CURVE_POINTS} points, got {points}")
        if points > MAX_POINTS_PER_TEST:
            raise ValueError(f"a test may have at most {MAX_POINTS_PER_TEST} points, got {points}")
        plausibility.check_signs(self)
        check_increasing_strain(self.axial_strain, self.deviatoric_stress_mpa)
        if not any(self.deviatoric_stress_mpa):
            raise ValueError("deviatoric_stress_mpa is zero everywhere")
        if volumetric is not None and not any(volumetric):
            raise ValueError("volumetric_strain is zero everywhere: for a test without εv, omit volumetric_strain "
                             "(or give it null)")
        if max(abs(v) for v in self.axial_strain) > 1.0 or max(map(abs, volumetric or [0.0])) > 1.0:
            raise ValueError("strains are fractions: a magnitude above 1 (100 %) is not a triaxial test")
        if max(abs(v) for v in self.deviatoric_stress_mpa) > MAX_DEVIATORIC_STRESS_MPA:
            raise ValueError(
                f"deviatoric_stress_mpa must be at most {MAX_DEVIATORIC_STRESS_MPA:g} MPa in magnitude: "
                "is it in Pa or kPa?"
            )
        plausibility.check_compression_test(self)
        return self


def check_increasing_strain(axial_strain: list[float], deviatoric_stress_mpa: list[float]) -> None:
    """Strictly increasing axial strain, as a strain-controlled simulation's; a fall is named with where it is
    (after the peak: a class II snap-back, whose points a lab-file upload drops)."""
    peak = max(range(len(deviatoric_stress_mpa)), key=deviatoric_stress_mpa.__getitem__)
    for i in range(1, len(axial_strain)):
        if not axial_strain[i] > axial_strain[i - 1]:
            where = ("after the peak: a class II snap-back? Leave out the points where the strain falls back (an "
                     "uploaded lab file has them dropped, with a warning)" if i > peak else
                     f"before the peak (point {peak}): is the curve garbled, or are the columns mixed up?")
            raise ValueError(f"axial_strain must be strictly increasing: point {i} ({axial_strain[i]:g}) is not "
                             f"above point {i - 1} ({axial_strain[i - 1]:g}), {where}")


MAX_TENSILE_STRENGTH_MPA = 500.0


class BrazilianTestIn(StrictModel):
    """One Brazilian (indirect tensile) test: its tensile strength σt = 2P/(πDt) from the peak load P of a disc of
    diameter D and thickness t, and optionally its load curve. The strength is scored; the curve is kept and
    plotted beside the simulated one."""

    tensile_strength_mpa: float = Field(gt=0, le=MAX_TENSILE_STRENGTH_MPA, description="σt, MPa")
    platen_displacement_mm: list[float] | None = Field(
        None, description="platen closing displacement, mm, increasing; with force_kn")
    force_kn: list[float] | None = Field(None, description="platen load, kN; with platen_displacement_mm")

    @model_validator(mode="after")
    def _curve_is_whole(self) -> "BrazilianTestIn":
        displacement, force = self.platen_displacement_mm, self.force_kn
        if (displacement is None) != (force is None):
            raise ValueError("give platen_displacement_mm and force_kn together, or neither")
        if displacement is not None and force is not None:
            if len(displacement) != len(force):
                raise ValueError(f"platen_displacement_mm and force_kn must have equal lengths, got "
                                 f"{len(displacement)} and {len(force)}")
            if not 2 <= len(displacement) <= MAX_POINTS_PER_TEST:
                raise ValueError(f"a Brazilian load curve needs 2 to {MAX_POINTS_PER_TEST} points, got "
                                 f"{len(displacement)}")
            if any(b <= a for a, b in zip(displacement, displacement[1:], strict=False)):
                raise ValueError("platen_displacement_mm must be strictly increasing")
        return self


def stored_loading(tests: list[LabTestIn]) -> dict:
    """The simulation's loading as the worker reads it: the strain limit follows the lab's longest curve."""
    if not tests:  # strengths and moduli alone: the simulation's own stop rule ends it after the peak
        return {"max_axial_strain": LoadingProtocol().max_axial_strain}
    return {"max_axial_strain": LoadingProtocol.for_lab_strain(max(t.axial_strain[-1] for t in tests))
            .max_axial_strain}
