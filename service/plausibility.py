"""Finite values that are physically absurd for rock testing, named.

What no rock test can give is refused: the `check_*` functions raise ValueError with the likely mistake (a unit, a
sign convention, percent given as a fraction), which the request models turn into a 422 naming the field. What a
real rock could give but most likely is a mistake is queued with a warning (`*_warnings`) that names it.

Compression is positive for stress and strain (docs/lab_tests.md); strains are fractions (0.005 = 0.5 %).
"""

from __future__ import annotations

from typing import Protocol, Sequence

from demcal.presets import LOW_CONFINEMENT_MPA, POST_PEAK_RATIO, POST_PEAK_RATIO_LOW_CONFINEMENT

MAX_AXIAL_STRAIN = 0.25
"""Rock triaxial tests end well below 25 % axial strain (ductile ones at high confinement reach 10–20 %); a curve
beyond it is percent numbers given as fractions (0.5 % written 0.5)."""
WARN_AXIAL_STRAIN = 0.10
"""Beyond 10 %, only soft rock at high confinement: more likely percent numbers below 10 given as fractions."""
MIN_AXIAL_STRAIN = 1e-5
"""A rock specimen strains 1e-4 to 1e-1 to its peak; a curve that never reaches 10 microstrain (the scale of a
strain gauge's noise) is in the wrong unit or scaled by mistake (1e-300)."""
MAX_VOLUMETRIC_STRAIN = 0.25
"""A rock's volume changes by a few percent; εv near 1 would be a specimen compacted to nothing."""
MAX_VOLUMETRIC_TO_AXIAL = 5.0
"""Up to the peak, |εv| stays below εa (elastic compaction is εa·(1 − 2ν); dilatancy starts near the peak): five
times is percent beside fractions. After the peak it is no test: an unconfined specimen that splits dilates to 7
times εa (a tiny Yade UCS curve, measured), so the post-peak part is only warned about."""
WARN_VOLUMETRIC_TO_AXIAL = 5.0
"""Confined rock dilates to |εv| two or three times εa after its peak; beyond five, look at the units."""
MIN_VOLUMETRIC_TO_AXIAL = 1e-4
"""A volumetric curve below 1e-4 of the axial strain is zero in effect (R2 divides by its magnitude)."""
MIN_STRESS_SIGN_RATIO = 1.0
"""A curve whose most negative stress outweighs its peak is tension-positive (compression negative)."""
MAX_CONFINING_TO_PEAK = 10.0
"""A rock's peak σd rises with σ3 (σd ≈ UCS + (k − 1)·σ3, k ≈ 3–6): σ3 ten times the peak σd is kPa beside MPa."""
MAX_SECANT_MODULUS_GPA = 1000.0
"""Stiffer than diamond (about 1,050 GPa): the strains or the stresses are in the wrong unit."""
WARN_SECANT_MODULUS_GPA = (0.05, 150.0)
"""The secant modulus at peak of rocks, from weak chalk to the stiffest basalts."""
MIN_PLAUSIBLE_PEAK_MPA = 1.0
"""The weakest rocks peak at about 1 MPa; below, the stresses are most likely in GPa (or in MPa·1e-3)."""
PLAUSIBLE_MAX_DEVIATORIC_STRESS_MPA = 1000.0
"""Above what rocks reach even at high confinement; a value there is most likely kPa in an MPa column."""
MIN_MODULUS_GPA = 0.01
"""E_m at or near zero gives the spheres no stiffness (Yade's time step and every force divide by it); the softest
rocks are about 0.1 GPa, their DEM contact moduli not much below."""
MIN_RELATIVE_BOUNDS_WIDTH = 1e-6
"""Bounds narrower than this share of their magnitude cannot be searched: the optimizer's steps and Yade's
output resolve less, so every point scores alike."""
MIN_UCS_TO_TENSILE = 4.0
"""Rocks have UCS/σt of about 10–20, bonded-particle models 3–5 (Potyondy & Cundall 2004): below 4, a lab σt is
likely in the wrong unit."""
SPECIMEN_HEIGHT_TO_WIDTH = (1.5, 3.0)
"""ISRM and ASTM D7012 specimens are 2–3 times as high as wide; a squat one's end friction raises its strength."""


class CompressionTest(Protocol):
    confining_pressure_mpa: float
    axial_strain: list[float]
    deviatoric_stress_mpa: list[float]
    volumetric_strain: list[float] | None
    """None for a test of σd–εa alone: every check of εv is skipped."""


class BrazilianTest(Protocol):
    tensile_strength_mpa: float


def check_signs(test: CompressionTest) -> None:
    """Compression-negative curves named before any other check reads them as merely decreasing."""
    axial, stress = test.axial_strain, test.deviatoric_stress_mpa
    if max(axial) <= 0 < -min(axial):
        raise ValueError("axial_strain is negative throughout: compression is positive here; the curve is in the "
                         "compression-negative (tension-positive) convention: negate the strains")
    if max(stress) <= 0 < -min(stress) or -min(stress) > MIN_STRESS_SIGN_RATIO * max(stress) > 0:
        raise ValueError(f"deviatoric_stress_mpa is mostly negative (from {min(stress):.4g} to {max(stress):.4g} "
                         "MPa): compression is positive here; the curve is in the compression-negative convention: "
                         "negate the stresses")


def check_compression_test(test: CompressionTest) -> None:
    """What no rock's compression test gives; the curves are finite, of equal lengths, with increasing axial strain
    and magnitudes up to 1 (the request model's own checks)."""
    axial, stress, volumetric = test.axial_strain, test.deviatoric_stress_mpa, test.volumetric_strain
    largest_axial = max(abs(v) for v in axial)
    if largest_axial > MAX_AXIAL_STRAIN:
        raise ValueError(f"axial_strain reaches {largest_axial:.4g} ({100 * largest_axial:.4g} %): rock tests end "
                         f"below {100 * MAX_AXIAL_STRAIN:.0f} %; are these percent numbers given as fractions? "
                         "Strains are fractions: 0.5 % is 0.005")
    if largest_axial < MIN_AXIAL_STRAIN:
        raise ValueError(f"axial_strain never exceeds {largest_axial:.3g}: a rock specimen strains 1e-4 to 1e-1 to "
                         "its peak; are the strains scaled by mistake or in the wrong unit? Strains are fractions: "
                         "0.5 % is 0.005")
    peak_index = max(range(len(stress)), key=stress.__getitem__)
    if volumetric is not None:
        _check_volumetric_strain(axial, volumetric, peak_index)
    peak = stress[peak_index]
    if peak_index == 0:
        raise ValueError(f"the deviatoric stress peaks at the first point ({peak:.4g} MPa) and only falls after: the "
                         "curve has no loading part; is it reversed, or the post-peak part alone?")
    pressure = test.confining_pressure_mpa
    if pressure > MAX_CONFINING_TO_PEAK * peak:
        raise ValueError(f"confining_pressure_mpa = {pressure:g} is {pressure / peak:.0f} times the peak deviatoric "
                         f"stress ({peak:.4g} MPa), which rises with σ3 in every rock: is σ3 in kPa "
                         f"({pressure / 1000:g} MPa)?")
    modulus_gpa = peak / axial[peak_index] / 1000.0 if axial[peak_index] > 0 else None
    if modulus_gpa is not None and modulus_gpa > MAX_SECANT_MODULUS_GPA:
        raise ValueError(f"the secant modulus at peak is {modulus_gpa:.3g} GPa ({peak:.4g} MPa at εa = "
                         f"{axial[peak_index]:.3g}), stiffer than diamond: are the strains or the stresses in the "
                         "wrong unit?")


def _check_volumetric_strain(axial: list[float], volumetric: list[float], peak_index: int) -> None:
    largest_axial = max(abs(v) for v in axial)
    largest_volumetric = max(abs(v) for v in volumetric)
    if largest_volumetric > MAX_VOLUMETRIC_STRAIN:
        raise ValueError(f"volumetric_strain reaches {largest_volumetric:.4g} ({100 * largest_volumetric:.4g} %): "
                         "a rock's volume changes by a few percent at most; are these percent numbers given as "
                         "fractions? Strains are fractions: 0.5 % is 0.005")
    pre_peak_volumetric = max(abs(v) for v in volumetric[:peak_index + 1])
    if pre_peak_volumetric > MAX_VOLUMETRIC_TO_AXIAL * axial[peak_index] > 0:
        raise ValueError(f"volumetric_strain reaches {pre_peak_volumetric:.3g} before the peak, "
                         f"{pre_peak_volumetric / axial[peak_index]:.0f} times the axial strain there "
                         f"({axial[peak_index]:.3g}): are the two columns in different units (percent beside "
                         "fractions)?")
    if largest_volumetric < MIN_VOLUMETRIC_TO_AXIAL * largest_axial:
        raise ValueError(f"volumetric_strain is at most {largest_volumetric:.3g}, below {MIN_VOLUMETRIC_TO_AXIAL:g} "
                         "of the axial strain: zero in effect, it cannot be scored; is it in the wrong unit? For a "
                         "test without εv, omit volumetric_strain (or give it null)")


def compression_warnings(where: str, test: CompressionTest) -> list[str]:
    """What one compression test may well be but is likely a mistake; `where` names it."""
    axial, stress, volumetric = test.axial_strain, test.deviatoric_stress_mpa, test.volumetric_strain
    warnings = []
    peak_index = max(range(len(stress)), key=stress.__getitem__)
    peak = stress[peak_index]
    ratio = POST_PEAK_RATIO_LOW_CONFINEMENT if test.confining_pressure_mpa <= LOW_CONFINEMENT_MPA \
        else POST_PEAK_RATIO
    if stress[-1] < ratio * peak:
        warnings.append(f"{where}: the lab curve goes on past its peak down to {100 * stress[-1] / peak:.0f} % of it; "
                        f"the simulation stops below {100 * ratio:.0f} % of its own peak, so R2 compares the curves "
                        "up to there only")
    if peak > PLAUSIBLE_MAX_DEVIATORIC_STRESS_MPA:
        warnings.append(f"{where}: peak deviatoric stress {peak:.4g} MPa is above what rocks reach "
                        f"({PLAUSIBLE_MAX_DEVIATORIC_STRESS_MPA:g} MPa): is it in kPa?")
    if peak < MIN_PLAUSIBLE_PEAK_MPA:
        warnings.append(f"{where}: peak deviatoric stress {peak:.3g} MPa is below the weakest rocks' (about "
                        f"{MIN_PLAUSIBLE_PEAK_MPA:g} MPa): is it in GPa?")
    if test.confining_pressure_mpa > peak:
        warnings.append(f"{where}: σ3 = {test.confining_pressure_mpa:g} MPa is above the peak deviatoric stress "
                        f"({peak:.4g} MPa), which rocks exceed at any confinement: is σ3 in kPa?")
    largest_axial = max(axial)
    if largest_axial > WARN_AXIAL_STRAIN:
        warnings.append(f"{where}: axial strain reaches {100 * largest_axial:.3g} %, which only soft rock at high "
                        "confinement does: are these percent numbers given as fractions? (0.5 % is 0.005)")
    if volumetric is not None:
        warnings += _volumetric_warnings(where, stress, volumetric, peak_index, largest_axial)
    if stress[0] > 0.5 * peak:
        warnings.append(f"{where}: the curve starts at {100 * stress[0] / peak:.0f} % of its peak: the simulation "
                        "loads from σd = 0, so the lab's loading part is missing from R2")
    pressure = test.confining_pressure_mpa
    if pressure > 0 and stress[0] <= -0.5 * pressure:
        # Digitised figures of σ1 from zero: the strain then counts from before the confinement, or the column
        # is σ1 − σ3 already. The simulation loads from σd = 0 at εa = 0.
        warnings.append(f"{where}: the curve starts at σd = {stress[0]:.3g} MPa, near −σ3: its σ1 starts at 0, "
                        "where a triaxial test's starts at σ3 once confined. Is the stress column σ1 − σ3 already, "
                        "or does the axial strain count from before the confinement? The simulation loads from "
                        "σd = 0 at εa = 0")
    modulus_gpa = peak / axial[peak_index] / 1000.0 if axial[peak_index] > 0 else None
    low, high = WARN_SECANT_MODULUS_GPA
    if modulus_gpa is not None and not low <= modulus_gpa <= high:
        warnings.append(f"{where}: the secant modulus at peak is {modulus_gpa:.3g} GPa, outside rocks' "
                        f"{low:g}–{high:g} GPa: are the strains (fractions) or the stresses (MPa) in another unit?")
    return warnings


def _volumetric_warnings(where: str, stress: list[float], volumetric: list[float], peak_index: int,
                         largest_axial: float) -> list[str]:
    warnings = []
    peak = stress[peak_index]
    largest_volumetric = max(abs(v) for v in volumetric)
    if largest_volumetric > WARN_VOLUMETRIC_TO_AXIAL * largest_axial:
        warnings.append(f"{where}: |εv| reaches {largest_volumetric:.3g}, {largest_volumetric / largest_axial:.0f} "
                        f"times the axial strain ({largest_axial:.3g}); a specimen that splits can do that, but are "
                        "the two columns in the same unit (fractions)?")
    if max(volumetric) > 1.05 * largest_axial:
        warnings.append(f"{where}: the compaction εv = {max(volumetric):.3g} exceeds the axial strain "
                        f"({largest_axial:.3g}), which needs a negative Poisson's ratio: are the columns in different "
                        "units, or swapped?")
    elastic = [v for s, v in zip(stress[:peak_index], volumetric[:peak_index], strict=True) if s <= 0.5 * peak]
    if elastic[1:] and sum(elastic[1:]) < 0 < max(abs(v) for v in elastic[1:]):
        warnings.append(f"{where}: the volumetric strain is negative (dilatant) from the start of loading, where a "
                        "rock compacts: compaction is positive here; is εv given dilation-positive? (negate it)")
    return warnings


def _compressive_strength(tests: Sequence[CompressionTest]) -> tuple[float, str]:
    """The least peak σ1 of the compression tests (the UCS where there is an unconfined test), and its name."""
    unconfined = [max(t.deviatoric_stress_mpa) for t in tests if t.confining_pressure_mpa == 0]
    if unconfined:
        return min(unconfined), "the UCS"
    return min(t.confining_pressure_mpa + max(t.deviatoric_stress_mpa) for t in tests), \
        "the lowest triaxial peak σ1"


def check_tensile_strengths(tests: Sequence[CompressionTest], brazilian_tests: Sequence[BrazilianTest]) -> None:
    """A rock is several times weaker in tension than in compression: σt at or above the compressive strength is
    a unit or a column mistaken."""
    if not tests or not brazilian_tests:
        return
    strength, name = _compressive_strength(tests)
    for index, brazilian in enumerate(brazilian_tests):
        if brazilian.tensile_strength_mpa >= strength:
            raise ValueError(f"brazilian_tests[{index}]: tensile strength {brazilian.tensile_strength_mpa:g} MPa is at "
                             f"or above {name} ({strength:.4g} MPa), and rocks are 10–20 times weaker in tension: is "
                             "σt in kPa or psi, or is it the peak load (kN) instead of 2P/(πDt)?")


def tensile_warnings(tests: Sequence[CompressionTest], brazilian_tests: Sequence[BrazilianTest]) -> list[str]:
    unconfined = [max(t.deviatoric_stress_mpa) for t in tests if t.confining_pressure_mpa == 0]
    if not unconfined:
        return []
    ucs = min(unconfined)
    return [f"brazilian_tests[{index}]: UCS/σt = {ucs / b.tensile_strength_mpa:.2g} (σt = {b.tensile_strength_mpa:g} "
            f"MPa against the UCS of {ucs:.4g} MPa), below {MIN_UCS_TO_TENSILE:g}; rocks have UCS/σt of about "
            "10–20: check the units"
            for index, b in enumerate(brazilian_tests) if ucs < MIN_UCS_TO_TENSILE * b.tensile_strength_mpa]


def lab_value_warnings(tests: Sequence[CompressionTest], brazilian_tests: Sequence[BrazilianTest]) -> list[str]:
    """Every warning of the lab tests, in the order of the tests."""
    warnings = []
    for index, test in enumerate(tests):
        warnings += compression_warnings(f"tests[{index}] (σ3 = {test.confining_pressure_mpa:g} MPa)", test)
    return warnings + tensile_warnings(tests, brazilian_tests)


STRENGTH_FALL_TOLERANCE = 0.05
"""A peak σ1 may fall by this share between two σ3 (specimen scatter) before the envelope is called falling."""


def value_test_warnings(strength_tests: Sequence, modulus_tests: Sequence) -> list[str]:
    """Peak strengths that fall as σ3 rises (rock strength grows with confinement: σd given for σ1, or swapped
    columns?), a σ3 ten times its peak σd (kPa beside MPa?), and moduli outside rocks' range."""
    warnings = []
    ordered = sorted(enumerate(strength_tests), key=lambda item: item[1].confining_pressure_mpa)
    for (i, low), (j, high) in zip(ordered, ordered[1:], strict=False):
        if high.confining_pressure_mpa > low.confining_pressure_mpa and \
                high.peak_axial_stress_mpa < (1 - STRENGTH_FALL_TOLERANCE) * low.peak_axial_stress_mpa:
            warnings.append(f"strength_tests[{j}]: peak σ1 {high.peak_axial_stress_mpa:g} MPa at σ3 = "
                            f"{high.confining_pressure_mpa:g} MPa is below strength_tests[{i}]'s "
                            f"{low.peak_axial_stress_mpa:g} MPa at σ3 = {low.confining_pressure_mpa:g} MPa; rock "
                            "strength grows with confinement: are the columns swapped, or is it σd, not σ1?")
    for index, test in enumerate(strength_tests):
        peak_deviatoric_mpa = test.peak_axial_stress_mpa - test.confining_pressure_mpa
        if test.confining_pressure_mpa > MAX_CONFINING_TO_PEAK * peak_deviatoric_mpa:
            warnings.append(f"strength_tests[{index}]: σ3 = {test.confining_pressure_mpa:g} MPa is over "
                            f"{MAX_CONFINING_TO_PEAK:g} times its peak σd: is σ3 in kPa?")
    low, high = WARN_SECANT_MODULUS_GPA
    for index, test in enumerate(modulus_tests):
        if not low <= test.youngs_modulus_gpa <= high:
            warnings.append(f"modulus_tests[{index}]: E = {test.youngs_modulus_gpa:g} GPa is outside rocks' "
                            f"{low:g}–{high:g} GPa: check the unit (GPa)")
    return warnings


def check_modulus(name: str, value: float) -> None:
    """E_m at or near zero: spheres that carry no load."""
    if name == "em_gpa" and value < MIN_MODULUS_GPA:
        raise ValueError(f"em_gpa = {value:g} GPa is at or near zero: spheres without stiffness carry no load (and "
                         f"Yade's time step divides by it); give at least {MIN_MODULUS_GPA:g} GPa (the softest rocks "
                         "are about 0.1 GPa)")


def check_bounds_width(name: str, lower: float, upper: float) -> None:
    """Bounds the search cannot tell apart from one point."""
    width, magnitude = upper - lower, max(abs(lower), abs(upper))
    if width < MIN_RELATIVE_BOUNDS_WIDTH * magnitude:
        raise ValueError(f"{name}: bounds [{lower:.17g}, {upper:.17g}] are {width:.3g} wide, {width / magnitude:.2g} "
                         "of their value: too narrow to search (every point scores alike); hold it in `fixed`, or "
                         f"widen them to at least {MIN_RELATIVE_BOUNDS_WIDTH:g} of their value")


def specimen_warnings(height_mm: float, width_mm: float) -> list[str]:
    ratio = height_mm / width_mm
    low, high = SPECIMEN_HEIGHT_TO_WIDTH
    if low <= ratio <= high:
        return []
    return [f"sample: height/width = {ratio:.2g}, outside the {low:g}–{high:g} of standard rock specimens (ISRM, ASTM "
            "D7012): the end platens' friction changes the strength of a squat specimen, and a slender one buckles"]


RESOLUTION_SIZE_RATIO = 0.9
"""A sample narrower than this share of the lab specimen's diameter is calibrated at another resolution."""
RESOLUTION_SHAPE_TOLERANCE = 0.1
"""Height/width ratios of sample and specimen further apart than this share differ in shape."""


def resolution_warnings(height_mm: float, width_mm: float, lab_files: Sequence[dict]) -> list[str]:
    """The sample against each lab specimen whose file states its size (metadata `diameter_mm`, `height_mm`): a
    bonded-particle model's microparameters hold at the resolution they were calibrated at, so a sample smaller
    than the specimen, or of another shape, gives an answer about itself (docs/scale.md)."""
    warnings = []
    for report in lab_files:
        metadata = report.get("metadata") or {}
        diameter, height = metadata.get("diameter_mm"), metadata.get("height_mm")
        if not isinstance(diameter, (int, float)) or diameter <= 0:
            continue
        name = report.get("file", "a lab file")
        size = width_mm / diameter
        if size < RESOLUTION_SIZE_RATIO:
            warnings.append(
                f"{name}: the sample is {width_mm:g} × {height_mm:g} mm, the specimen {diameter:g} mm across "
                f"({size:.2g} of its size): microparameters calibrated on a smaller sample give another strength at "
                "the specimen's size (measured: the UCS grows from 24 to 40 MPa between 164 and 934 spheres at the "
                "same microparameters, docs/scale.md); choose a sample nearer the specimen, or read the answer as "
                "the small sample's")
        if isinstance(height, (int, float)) and height > 0:
            shape, lab_shape = height_mm / width_mm, height / diameter
            if abs(shape - lab_shape) > RESOLUTION_SHAPE_TOLERANCE * lab_shape:
                warnings.append(f"{name}: the sample's height/width is {shape:.2g}, the specimen's {lab_shape:.2g}: "
                                "the end platens' friction weighs differently on the two shapes")
    return warnings
