"""Lab files as rigs and spreadsheets export them, read into triaxial curves in demcal's units.

A lab file is text: optional metadata lines (`Key: value`, `Key;value`), then a
row of column names, then numbers. What is read, and every conversion made on
the way, is stated (`LabFile.conversions`), so that a user sees "read 'Axial
Strain (%)' as percent, divided by 100" before anything runs:

- encodings: UTF-8 with or without BOM, UTF-16 with its BOM, else Windows-1252
  (a superset of the printable Latin-1 that European spreadsheets write);
- delimiters `,` `;` tab, and the decimal comma where the delimiter is not a comma;
- column names in their common variants (axial strain, deviator(ic) stress,
  volumetric strain, or lateral/radial strain from which εv = εa + 2·εr), with the
  unit in brackets or parentheses or as a suffix: strain as a fraction, `%`, `‰`,
  `µε`; stress in `MPa`, `kPa`, `Pa`, `psi`, `GPa`;
- compression negative (most stresses below zero): every sign is flipped;
- σ3, specimen name and size from the metadata lines, when they are there.

What stays ambiguous is refused with the column and the way out: a strain with
no unit whose values reach 10 % (percent written as a bare number), a stress
with no unit (MPa or kPa?).
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass, field

CURVE_COLUMNS = ("axial_strain", "deviatoric_stress_mpa", "volumetric_strain")
PRESSURE_COLUMN = "confining_pressure_mpa"

# A bare strain this large is not a fraction for a rock in triaxial compression: it is percent without its unit.
MAX_BARE_STRAIN_FRACTION = 0.1

STRAIN_UNITS = {"": 1.0, "-": 1.0, "1": 1.0, "fraction": 1.0, "%": 1e-2, "‰": 1e-3, "permil": 1e-3,
                "µε": 1e-6, "με": 1e-6, "ue": 1e-6, "microstrain": 1e-6}
STRESS_UNITS = {"mpa": 1.0, "kpa": 1e-3, "pa": 1e-6, "psi": 0.006894757, "gpa": 1e3, "n/mm2": 1.0, "n/mm²": 1.0}

_QUANTITIES = {
    # English as rigs and papers write it, then German and French spreadsheets.
    "axial_strain": ("axial strain", "axial_strain", "strain axial", "ea", "εa", "eps_a", "epsilon_a", "eax",
                     "axial strain ea", "e_a", "axialdehnung", "axiale dehnung", "déformation axiale",
                     "deformation axiale"),
    "deviatoric_stress": ("deviatoric stress", "deviator stress", "deviatoric_stress", "deviator_stress", "q",
                          "σ1-σ3", "sigma1-sigma3", "s1-s3", "differential stress", "deviator", "deviatorspannung",
                          "differenzspannung", "contrainte déviatorique", "déviateur", "deviateur"),
    # σ1, as an unconfined test reports it; σd = σ1 − σ3 needs σ3 (metadata, file name or 0 for a UCS file).
    "axial_stress": ("axial stress", "axial_stress", "σ1", "sigma1", "s1", "major principal stress",
                     "uniaxial stress", "compressive stress", "axialspannung", "contrainte axiale"),
    "volumetric_strain": ("volumetric strain", "volumetric_strain", "ev", "εv", "eps_v", "epsilon_v", "vol strain",
                          "volume strain", "e_v", "volumendehnung", "volumetrische dehnung",
                          "déformation volumique", "deformation volumique"),
    "lateral_strain": ("lateral strain", "radial strain", "lateral_strain", "radial_strain", "er", "εr", "el",
                       "eps_r", "e_r", "circumferential strain", "radialdehnung", "querdehnung",
                       "déformation radiale", "deformation radiale"),
    "confining_pressure": ("confining pressure", "confining_pressure", "cell pressure", "σ3", "sigma3", "s3",
                           "confinement", "radial stress", "manteldruck", "zelldruck", "seitendruck",
                           "pression de confinement"),
}
_SUFFIX_UNITS = {"_mpa": "mpa", "_kpa": "kpa", "_pa": "pa", "_psi": "psi", "_percent": "%", "_pct": "%"}
_NUMBER = re.compile(r"^[+-]?(\d+([.,]\d*)?|[.,]\d+)([eE][+-]?\d+)?$")
_PRESSURE_IN_NAME = re.compile(r"(\d+(?:[.,]\d+)?)\s*(mpa|kpa)", re.IGNORECASE)
_UNCONFINED_IN_NAME = re.compile(r"(?<![a-z])(ucs|unconfined)(?![a-z])", re.IGNORECASE)
_METADATA_KEYS = {
    "confining_pressure": _QUANTITIES["confining_pressure"] + ("sigma 3", "σ3 (confining)"),
    "specimen": ("specimen", "sample", "specimen name", "sample name", "specimen id", "sample id", "name", "probe",
                 "probenbezeichnung", "échantillon", "echantillon"),
    "diameter_mm": ("diameter", "specimen diameter", "sample diameter"),
    "height_mm": ("height", "length", "specimen height", "sample height", "specimen length"),
}


class LabFileError(ValueError):
    """The file cannot be read without guessing; the message names the place and the way out."""


@dataclass
class LabFile:
    columns: dict[str, list[float]]
    """axial_strain, deviatoric_stress_mpa, volumetric_strain (and confining_pressure_mpa for a series file),
    in demcal's units and signs."""
    conversions: list[str] = field(default_factory=list)
    metadata: dict[str, str | float] = field(default_factory=dict)
    """What the metadata lines gave: confining_pressure_mpa, specimen, diameter_mm, height_mm."""


def _decode(content: bytes, conversions: list[str]) -> str:
    if content.startswith((b"\xff\xfe", b"\xfe\xff")):
        conversions.append("read as UTF-16 text (a spreadsheet's 'Unicode text' export)")
        return content.decode("utf-16")
    try:
        return content.decode("utf-8-sig")
    except UnicodeDecodeError:
        conversions.append("read as Windows-1252 (Latin-1) text: the file is not UTF-8")
        return content.decode("cp1252", errors="replace")


def _split_unit(cell: str) -> tuple[str, str | None]:
    """('Axial Strain', '%') from 'Axial Strain (%)', 'axial_strain [%]' or 'deviatoric_stress_mpa'."""
    text = cell.strip().strip('"').strip()
    match = re.match(r"^(.*?)\s*[\[(]\s*([^\])]*)\s*[\])]\s*$", text)
    if match:
        return match.group(1).strip(), match.group(2).strip()
    lowered = text.lower()
    for suffix, unit in _SUFFIX_UNITS.items():
        if lowered.endswith(suffix):
            return text[: -len(suffix)], unit
    return text, None


def _quantity(name: str) -> str | None:
    key = re.sub(r"\s+", " ", name.lower().replace("−", "-").strip())
    for quantity, variants in _QUANTITIES.items():
        if key in variants or key.replace("_", " ") in variants:
            return quantity
    return None


def _cells(line: str, delimiter: str) -> list[str]:
    return next(csv.reader([line], delimiter=delimiter))


def _delimiter(line: str) -> str:
    counts = {d: line.count(d) for d in (";", "\t", ",")}
    return max(counts, key=lambda d: (counts[d], d != ","))


def _header_index(lines: list[str]) -> tuple[int, str]:
    for index, line in enumerate(lines):
        delimiter = _delimiter(line)
        names = [_quantity(_split_unit(cell)[0]) for cell in _cells(line, delimiter)]
        if sum(name is not None for name in names) >= 2 and "axial_strain" in names:
            return index, delimiter
    raise LabFileError("no row of column names: expected columns such as axial_strain, deviatoric_stress_mpa and "
                       "volumetric_strain (or lateral strain), e.g. 'Axial Strain (%); Deviator Stress (MPa); "
                       "Volumetric Strain (%)'")


def _metadata(lines: list[str], conversions: list[str]) -> dict:
    found: dict[str, str | float] = {}
    for line in lines:
        match = re.match(r"^\s*([^:;,=\t]+?)\s*[:;,=\t][\s:;,=\t]*(.+?)\s*[;,]*\s*$", line)
        if not match:
            continue
        key, unit = _split_unit(match.group(1))
        value = match.group(2).strip().strip('"')
        for name, variants in _METADATA_KEYS.items():
            if key.lower() not in variants:
                continue
            if name == "specimen":
                found[name] = value
                break
            number_match = re.match(r"^([+-]?[\d.,]+)\s*([^\d\s].*)?$", value)
            if not number_match:
                break
            number = float(number_match.group(1).replace(",", "."))
            unit = (unit or number_match.group(2) or "").strip().lower()
            if name == "confining_pressure":
                if unit not in STRESS_UNITS:
                    raise LabFileError(f"metadata line {line.strip()!r}: give the unit of the confining pressure "
                                       "(MPa, kPa, Pa or psi)")
                found[PRESSURE_COLUMN] = abs(number) * STRESS_UNITS[unit]
                conversions.append(f"σ3 = {found[PRESSURE_COLUMN]:g} MPa from the metadata line {line.strip()!r}")
            else:
                found[name] = number * {"": 1.0, "mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4}.get(unit, 1.0)
            break
    return found


def deviatoric_from_axial_stress(axial_stress: list[float], label: str, metadata: dict, file_name: str,
                                 conversions: list[str]) -> list[float]:
    """σ1 − σ3 from a σ1 column, with σ3 from the metadata or the file name (a UCS file: 0)."""
    pressure = metadata.get(PRESSURE_COLUMN, pressure_from_name(file_name))
    if pressure is None:
        raise LabFileError(f"column {label!r} is the axial stress σ1; σ1 − σ3 needs σ3: add a metadata line such as "
                           "'Confining pressure: 5 MPa' above the column names, put it in the file name (e.g. "
                           "'_5MPa', or 'UCS' for an unconfined test), or give a deviator stress column")
    # Compression-negative files keep their sign here; the sign check below flips the whole file.
    sign = -1.0 if sum(v < 0 for v in axial_stress) > len(axial_stress) / 2 else 1.0
    conversions.append(f"deviatoric stress computed as σ1 − σ3 from {label!r} with σ3 = {pressure:g} MPa")
    return [v - sign * pressure for v in axial_stress]


def read_lab_file(content: bytes, file_name: str = "") -> LabFile:
    conversions: list[str] = []
    text = _decode(content, conversions)
    lines = [line for line in text.splitlines() if line.strip()]
    if not lines:
        raise LabFileError("the file is empty")
    header_index, delimiter = _header_index(lines)
    metadata = _metadata(lines[:header_index], conversions)
    header = _cells(lines[header_index], delimiter)
    rows = [_cells(line, delimiter) for line in lines[header_index + 1:]]
    if not rows:
        raise LabFileError("the file has a row of column names but no data rows")
    for line_number, row in enumerate(rows, start=header_index + 2):
        if len([cell for cell in row if cell.strip()]) > len(header):
            hint = (": decimal commas in a comma-separated file? Export with ';' as the delimiter"
                    if delimiter == "," else "")
            raise LabFileError(f"line {line_number} has {len(row)} cells for {len(header)} columns{hint}")
    decimal_comma = delimiter != "," and any("," in cell for row in rows[:50] for cell in row)
    if decimal_comma:
        conversions.append(f"{'tab' if delimiter == chr(9) else repr(delimiter)} separated with decimal commas")

    positions: dict[str, tuple[int, str, str | None]] = {}
    for position, cell in enumerate(header):
        name, unit = _split_unit(cell)
        quantity = _quantity(name)
        if quantity and quantity not in positions:
            positions[quantity] = (position, cell.strip(), unit)

    def column(quantity: str) -> list[float]:
        position, label, _ = positions[quantity]
        values = []
        for line_number, row in enumerate(rows, start=header_index + 2):
            cell = row[position].strip() if position < len(row) else ""
            if decimal_comma:
                cell = cell.replace(",", ".")
            if not _NUMBER.match(cell):
                raise LabFileError(f"line {line_number}, column {label!r}: "
                                   f"{row[position] if position < len(row) else ''!r} is not a number")
            values.append(float(cell))
        return values

    def strain(quantity: str) -> list[float]:
        _, label, unit = positions[quantity]
        key = (unit or "").lower()
        if key not in STRAIN_UNITS:
            raise LabFileError(f"column {label!r}: unknown strain unit {unit!r}; use a fraction, %, ‰ or µε")
        values = column(quantity)
        if unit is None and max(abs(v) for v in values) >= MAX_BARE_STRAIN_FRACTION:
            raise LabFileError(f"column {label!r} reaches {max(abs(v) for v in values):g} with no unit: as a fraction "
                               "that is a strain of 10 % or more, more than a rock takes in compression. If it is in "
                               f"percent, name the unit in the header: '{label} [%]'")
        if STRAIN_UNITS[key] != 1.0:
            conversions.append(f"read {label!r} as {quantity.replace('_', ' ')} in {unit}, multiplied by "
                               f"{STRAIN_UNITS[key]:g}")
        return [v * STRAIN_UNITS[key] for v in values]

    def stress(quantity: str) -> list[float]:
        _, label, unit = positions[quantity]
        if unit is None:
            raise LabFileError(f"column {label!r} has no unit: name it in the header, '{label} (MPa)' or "
                               f"'{label} (kPa)'")
        key = unit.lower()
        if key not in STRESS_UNITS:
            raise LabFileError(f"column {label!r}: unknown stress unit {unit!r}; use MPa, kPa, Pa, psi or GPa")
        if STRESS_UNITS[key] != 1.0:
            conversions.append(f"read {label!r} in {unit}, multiplied by {STRESS_UNITS[key]:g} to MPa")
        return [v * STRESS_UNITS[key] for v in column(quantity)]

    for needed in ("axial_strain", "deviatoric_stress"):
        if needed not in positions and not (needed == "deviatoric_stress" and "axial_stress" in positions):
            found = [label for _, label, _ in positions.values()]
            raise LabFileError(f"no {needed.replace('_', ' ')} column; recognised {found or 'none'} in {header}")
    if "volumetric_strain" not in positions and "lateral_strain" not in positions:
        raise LabFileError("no volumetric strain column, and no lateral (radial) strain to compute it from")

    axial = strain("axial_strain")
    deviatoric = stress("deviatoric_stress") if "deviatoric_stress" in positions else \
        deviatoric_from_axial_stress(stress("axial_stress"), positions["axial_stress"][1], metadata, file_name,
                                     conversions)
    if "volumetric_strain" in positions:
        volumetric = strain("volumetric_strain")
        lateral = None
    else:
        lateral = strain("lateral_strain")
        volumetric = None
    if sum(v < 0 for v in deviatoric) > len(deviatoric) / 2:
        conversions.append("compression was negative in this file: the signs of stresses and strains were flipped "
                           "(demcal: compression and compaction positive)")
        deviatoric = [-v for v in deviatoric]
        axial = [-v for v in axial]
        volumetric = None if volumetric is None else [-v for v in volumetric]
        lateral = None if lateral is None else [-v for v in lateral]
    if volumetric is None:
        assert lateral is not None  # one of the two columns was found above
        # Compression positive: a specimen that bulges has negative lateral strain, whatever sign the file used.
        lateral_sign = -1.0 if sum(v > 0 for v in lateral) > len(lateral) / 2 else 1.0
        volumetric = [a + 2.0 * lateral_sign * r for a, r in zip(axial, lateral, strict=True)]
        conversions.append(f"volumetric strain computed as εv = εa + 2·εr from {positions['lateral_strain'][1]!r}"
                           + (" (its positive values taken as extension)" if lateral_sign < 0 else ""))
    columns = {"axial_strain": axial, "deviatoric_stress_mpa": deviatoric, "volumetric_strain": volumetric}
    if "confining_pressure" in positions:
        columns[PRESSURE_COLUMN] = [abs(v) for v in stress("confining_pressure")]
    return LabFile(columns, conversions, metadata)


def pressure_from_name(file_name: str) -> float | None:
    """σ3 written in a file name: `sandstone_5MPa.csv`, `t_0,5MPa.csv` (decimal comma), `s3-500kPa.csv`; 0 for an
    unconfined test, `sandstone_UCS.csv`."""
    match = _PRESSURE_IN_NAME.search(file_name)
    if not match:
        return 0.0 if _UNCONFINED_IN_NAME.search(file_name) else None
    return float(match.group(1).replace(",", ".")) * STRESS_UNITS[match.group(2).lower()]
