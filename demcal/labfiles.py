"""Lab files as rigs and spreadsheets export them, read into triaxial curves in demcal's units.

A lab file is text or an Excel workbook (`demcal.labsources`: encodings, one sheet per test): optional metadata
lines (`Key: value`, `Key;value`), then a row of column names, then numbers. What is read, and every conversion
made on the way, is stated (`LabFile.conversions`), so that a user sees "read 'Axial Strain (%)' as percent,
divided by 100" before anything runs:

- delimiters `,` `;` tab, or runs of spaces (a `.txt` of two aligned columns), and the decimal comma where the
  delimiter is not a comma; numbers such as `1.5e+000`;
- column names in their common variants (axial strain, deviator(ic) stress or axial stress σ1, from which
  σd = σ1 − σ3, volumetric strain, or lateral/radial strain from which εv = εa + 2·εr), with the unit in brackets
  or parentheses or as a suffix: strain as a fraction, `%`, `‰`, `µε`; stress in `MPa`, `kPa`, `Pa`, `psi`, `GPa`
  (the names, the units and the row of column names: `demcal.labcolumns`);
- a file without a row of column names, when the form field `columns` names each column's role and unit
  (`axial_strain[%],axial_stress[MPa]`); without it, the error asks for them;
- compression negative (most stresses below zero): every sign is flipped; rows in reverse order (the axial
  strain falling): read from the last up;
- a curve whose axial strain falls back for some points (`LabFile.warnings` names how many and which rows): after
  the peak, a class II snap-back (a brittle rock on a servo-controlled rig); at its start, within 1 % of the peak
  strain of zero, a digitising artefact. Their points are dropped, so that the strain increases, as a
  strain-controlled simulation's does. A fall anywhere else before the peak is a garbled curve: left as it is
  and warned about (a calibration refuses it);
- σ3, specimen name and size from the metadata lines, when they are there.

What stays ambiguous is refused with the column and the way out: a strain with no unit whose values reach 10 %
(percent written as a bare number), a stress with no unit (MPa or kPa?), a number that is not one (`1_0`,
`3.8.1`, in a data row or a metadata line).

Every pattern over the file's text is linear in its length (bounded quantifiers, no nested repetition), and a
file is read in one pass into floats: a 5 MiB file takes about two seconds and 9× its size in memory
(docs/lab_tests.md).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

from demcal.labcolumns import (
    LENGTH_UNITS_MM,
    QUANTITIES,
    STRAIN_UNITS,
    STRESS_UNITS,
    find_header,
    parse_column_roles,
    quantity_of,
    split_unit,
)
from demcal.labsources import (
    LabFileError,
    LabSheet,
    Line,
    cells_of,
    is_blank,
    lab_sheets,
    parse_number,
    quoted,
    read_columns,
)

__all__ = ["CURVE_COLUMNS", "NO_VOLUMETRIC_STRAIN", "PRESSURE_COLUMN", "LabFile", "LabFileError", "LabSheet",
           "lab_sheets", "parse_column_roles", "parse_number", "pressure_from_name", "read_lab_file", "read_sheet"]

CURVE_COLUMNS = ("axial_strain", "deviatoric_stress_mpa", "volumetric_strain")
PRESSURE_COLUMN = "confining_pressure_mpa"

# A bare strain this large is not a fraction for a rock in triaxial compression: it is percent without its unit.
MAX_BARE_STRAIN_FRACTION = 0.1

NO_VOLUMETRIC_STRAIN = "no volumetric strain column, and no lateral (radial) strain to compute it from: read σd–εa only"
# Bounded, and starting only where a run of digits starts: linear in the length of the name.
_PRESSURE_IN_NAME = re.compile(r"(?<![\d.,])(\d{1,9}(?:[.,]\d{1,9})?)[ _-]{0,3}(mpa|kpa)", re.IGNORECASE)
_UNCONFINED_IN_NAME = re.compile(r"(?<![a-z])(?:ucs|unconfined)(?![a-z])", re.IGNORECASE)
_METADATA_SEPARATOR = re.compile(r"[:;,=\t]")
_METADATA_KEYS = {
    "confining_pressure": QUANTITIES["confining_pressure"] + ("sigma 3", "σ3 (confining)"),
    "specimen": ("specimen", "sample", "specimen name", "sample name", "specimen id", "sample id", "name", "probe",
                 "probenbezeichnung", "échantillon", "echantillon"),
    "diameter_mm": ("diameter", "specimen diameter", "sample diameter"),
    "height_mm": ("height", "length", "specimen height", "sample height", "specimen length"),
}
_NUMBER_CHARACTERS = frozenset("0123456789.,eE+-_")


@dataclass
class LabFile:
    columns: dict[str, list[float]]
    """axial_strain, deviatoric_stress_mpa, volumetric_strain (absent when the file has neither it nor a lateral
    strain: NO_VOLUMETRIC_STRAIN is then among the conversions), and confining_pressure_mpa for a series file; in
    demcal's units and signs."""
    conversions: list[str] = field(default_factory=list)
    metadata: dict[str, str | float] = field(default_factory=dict)
    """What the metadata lines gave: confining_pressure_mpa, specimen, diameter_mm, height_mm."""
    confining_pressure_mpa: float | None = None
    """σ3 of a one-test file: from the form, else its metadata, else its name; None when none gives it (and for a
    series file, whose σ3 is a column)."""
    warnings: list[str] = field(default_factory=list)
    """What was dropped from the data, or looks garbled, with the rows it concerns (data rows, counted from the
    file's first row of numbers)."""


def _metadata_pair(line: Line) -> tuple[str, str] | None:
    if isinstance(line, list):
        filled = [cell.strip() for cell in line if cell.strip()]
        return (filled[0].rstrip(":="), filled[1]) if len(filled) >= 2 else None
    separator = _METADATA_SEPARATOR.search(line)
    if separator is None or not line[:separator.start()].strip():
        return None
    value = line[separator.end():].lstrip(" \t:;,=").rstrip(" \t;,").strip().strip('"')
    return line[:separator.start()].strip(), value


def _metadata_number(value: str, line: str) -> tuple[float, str] | None:
    """(number, unit text) of a metadata value such as '5000 kPa' or '38,1'; None if it does not start with a
    number; LabFileError if it starts with one that is malformed."""
    if not value or value[0] not in "+-.,0123456789":
        return None
    end = 0
    while end < len(value) and value[end] in _NUMBER_CHARACTERS:
        end += 1
    token = value[:end]
    if not any(character.isdigit() for character in token):
        return None  # '-', 'n/a': nothing given
    if "_" in token:
        raise LabFileError(f"metadata line {quoted(line)}: {quoted(token)} is not a number (an underscore is "
                           "neither a decimal point nor a thousands separator here)")
    number = parse_number(token, decimal_comma=True)
    if number is None:
        raise LabFileError(f"metadata line {quoted(line)}: {quoted(token)} is not a number")
    return number, value[end:].strip()


def _metadata(lines: list[Line], conversions: list[str]) -> dict[str, str | float]:
    found: dict[str, str | float] = {}
    for line in lines:
        pair = _metadata_pair(line)
        if pair is None:
            continue
        text = line if isinstance(line, str) else "\t".join(line).strip()
        key, unit = split_unit(pair[0])
        for name, variants in _METADATA_KEYS.items():
            if key.lower() not in variants:
                continue
            if name == "specimen":
                found[name] = pair[1]
                break
            read = _metadata_number(pair[1], text)
            if read is None:
                break
            number, unit_after = read
            unit = (unit or unit_after or "").strip().lower()
            if name == "confining_pressure":
                if unit not in STRESS_UNITS:
                    raise LabFileError(f"metadata line {quoted(text.strip())}: give the unit of the confining "
                                       "pressure (MPa, kPa, Pa or psi)")
                found[PRESSURE_COLUMN] = abs(number) * STRESS_UNITS[unit]
                conversions.append(f"σ3 = {found[PRESSURE_COLUMN]:g} MPa from the metadata line {quoted(text.strip())}")
            else:
                if unit not in LENGTH_UNITS_MM:
                    raise LabFileError(f"metadata line {quoted(text.strip())}: unknown length unit {quoted(unit)}; "
                                       "use mm, cm, m or in")
                found[name] = number * LENGTH_UNITS_MM[unit]
            break
    return found


def pressure_from_name(file_name: str) -> float | None:
    """σ3 written in a file name: `sandstone_5MPa.csv`, `t_0,5MPa.csv` (decimal comma), `s3-500kPa.csv`; 0 for an
    unconfined test, `sandstone_UCS.csv`."""
    match = _PRESSURE_IN_NAME.search(file_name)
    if not match:
        return 0.0 if _UNCONFINED_IN_NAME.search(file_name) else None
    return float(match.group(1).replace(",", ".")) * STRESS_UNITS[match.group(2).lower()]


def _resolved_pressure(given: float | None, metadata: dict, file_name: str, conversions: list[str]) -> float | None:
    """σ3 of a one-test file: the form's value, else the metadata's, else the file name's; the source stated."""
    stated = metadata.get(PRESSURE_COLUMN)
    if given is not None:
        disagrees = f" (its metadata line says {stated:g} MPa)" if stated is not None and stated != given else ""
        conversions.append(f"σ3 = {given:g} MPa from the form field confining_pressures_mpa{disagrees}")
        return given
    if stated is not None:
        return float(stated)
    from_name = pressure_from_name(file_name)
    if from_name is not None:
        conversions.append(f"σ3 = {from_name:g} MPa from the file name {quoted(file_name)}")
    return from_name


def deviatoric_from_axial_stress(axial_stress: list[float], label: str, pressure: float | list[float] | None,
                                 conversions: list[str]) -> list[float]:
    """σ1 − σ3 from a σ1 column, with σ3 as resolved for the file (a UCS file: 0), or row by row from a series
    file's σ3 column."""
    if pressure is None:
        raise LabFileError(f"column {quoted(label)} is the axial stress σ1; σ1 − σ3 needs σ3: give the form field "
                           "confining_pressures_mpa, add a metadata line such as 'Confining pressure: 5 MPa' above "
                           "the column names, put it in the file name (e.g. '_5MPa', or 'UCS' for an unconfined test), "
                           "or give a deviator stress column")
    # Compression-negative files keep their sign here; the sign check below flips the whole file.
    sign = -1.0 if sum(v < 0 for v in axial_stress) > len(axial_stress) / 2 else 1.0
    if isinstance(pressure, list):
        conversions.append(f"deviatoric stress computed as σ1 − σ3 from {quoted(label)} with each row's σ3")
        return [v - sign * p for v, p in zip(axial_stress, pressure, strict=True)]
    conversions.append(f"deviatoric stress computed as σ1 − σ3 from {quoted(label)} with σ3 = {pressure:g} MPa")
    return [v - sign * pressure for v in axial_stress]


def read_lab_file(content: bytes, file_name: str = "", columns: str | None = None,
                  confining_pressure_mpa: float | None = None) -> LabFile:
    """The test in a text lab file or a one-sheet workbook (see `read_sheet`); LabFileError for anything else."""
    sheets = lab_sheets(content, file_name)
    if len(sheets) != 1:
        raise LabFileError(f"the workbook has {len(sheets)} sheets with data: upload it as a lab file of the API, "
                           "which reads one test per sheet")
    return read_sheet(sheets[0], columns, confining_pressure_mpa)


def read_sheet(sheet: LabSheet, columns: str | None = None, confining_pressure_mpa: float | None = None) -> LabFile:
    """The curves of one sheet in demcal's units and signs, with every conversion stated.

    `columns`: the roles of the columns when the sheet has no row of column names (`parse_column_roles`);
    `confining_pressure_mpa`: σ3 as the form gives it, over the metadata's and the file name's.
    Raises LabFileError (field "columns" when the roles are missing or wrong); no other exception for any input."""
    conversions = list(sheet.conversions)
    lines = sheet.lines
    header_index, data_index, delimiter = find_header(lines)
    if header_index is not None:
        header = cells_of(lines[header_index], delimiter)
        metadata_lines = lines[:header_index]
        if columns:
            conversions.append("the form field columns was not used: the file names its columns")
    elif data_index is not None and columns:
        header = parse_column_roles(columns)
        metadata_lines = lines[:data_index]
        conversions.append(f"no row of column names: the columns read as {', '.join(map(quoted, header))} (the form "
                           "field columns)")
    elif data_index is not None:
        number, first = data_index + 1, lines[data_index]
        count = len([cell for cell in cells_of(first, delimiter) if cell.strip()])
        first_text = first if isinstance(first, str) else "\t".join(first)
        raise LabFileError(f"no row of column names: the numbers start at line {number} with {count} columns "
                           f"({quoted(first_text.strip())}); name each column's role and unit in the form field "
                           "columns, e.g. 'axial_strain[%],axial_stress[MPa]' (skip for a column to leave out), or "
                           "add a row of column names", "columns")
    else:
        raise LabFileError("no row of column names: expected columns such as axial_strain, deviatoric_stress_mpa "
                           "and volumetric_strain (or lateral strain), e.g. 'Axial Strain (%); Deviator Stress (MPa); "
                           "Volumetric Strain (%)'")
    assert data_index is not None  # each branch above that goes on has found where the data start
    metadata = _metadata(metadata_lines, conversions)
    first_rows = [line for line in lines[data_index:data_index + 1000] if not is_blank(line)][:50]
    if not first_rows:
        raise LabFileError("the file has a row of column names but no data rows")
    decimal_comma = delimiter != "," and any("," in cell for line in first_rows for cell in cells_of(line, delimiter))
    if decimal_comma:
        separated = {"\t": "tab", None: "space", "": "cell"}.get(delimiter, repr(delimiter))
        conversions.append(f"{separated} separated with decimal commas")

    positions: dict[str, tuple[int, str, str | None]] = {}
    for position, cell in enumerate(header):
        name, unit = split_unit(cell)
        quantity = quantity_of(name)
        if quantity and quantity not in positions:
            positions[quantity] = (position, cell.strip(), unit)
    for needed in ("axial_strain", "deviatoric_stress"):
        if needed not in positions and not (needed == "deviatoric_stress" and "axial_stress" in positions):
            found = [label for _, label, _ in positions.values()]
            raise LabFileError(f"no {needed.replace('_', ' ')} column; recognised {found or 'none'} in "
                               f"{quoted(', '.join(header))}")
    values = read_columns(lines, data_index, header, delimiter, decimal_comma, positions)

    def strain(quantity: str) -> list[float]:
        _, label, unit = positions[quantity]
        key = (unit or "").lower()
        if key not in STRAIN_UNITS:
            raise LabFileError(f"column {quoted(label)}: unknown strain unit {quoted(unit or '')}; use a fraction, "
                               "%, ‰ or µε")
        read = values.pop(quantity)  # each column is converted once; the unconverted copy goes
        largest = max(map(abs, read))
        if unit is None and largest >= MAX_BARE_STRAIN_FRACTION:
            raise LabFileError(f"column {quoted(label)} reaches {largest:g} with no unit: as a "
                               "fraction that is a strain of 10 % or more, more than a rock takes in compression. If "
                               f"it is in percent, name the unit in the header: '{label} [%]'")
        if STRAIN_UNITS[key] != 1.0:
            conversions.append(f"read {quoted(label)} as {quantity.replace('_', ' ')} in {unit}, multiplied by "
                               f"{STRAIN_UNITS[key]:g}")
        return read if STRAIN_UNITS[key] == 1.0 else [v * STRAIN_UNITS[key] for v in read]

    def stress(quantity: str) -> list[float]:
        _, label, unit = positions[quantity]
        if unit is None:
            raise LabFileError(f"column {quoted(label)} has no unit: name it in the header, '{label} (MPa)' or "
                               f"'{label} (kPa)'")
        key = unit.lower()
        if key not in STRESS_UNITS:
            raise LabFileError(f"column {quoted(label)}: unknown stress unit {quoted(unit)}; use MPa, kPa, Pa, psi "
                               "or GPa")
        if STRESS_UNITS[key] != 1.0:
            conversions.append(f"read {quoted(label)} in {unit}, multiplied by {STRESS_UNITS[key]:g} to MPa")
        read = values.pop(quantity)
        return read if STRESS_UNITS[key] == 1.0 else [v * STRESS_UNITS[key] for v in read]

    series = [abs(v) for v in stress("confining_pressure")] if "confining_pressure" in positions else None
    pressure = None if series is not None else \
        _resolved_pressure(confining_pressure_mpa, metadata, sheet.name, conversions)
    axial = strain("axial_strain")
    deviatoric = stress("deviatoric_stress") if "deviatoric_stress" in positions else \
        deviatoric_from_axial_stress(stress("axial_stress"), positions["axial_stress"][1],
                                     pressure if series is None else series, conversions)
    volumetric = strain("volumetric_strain") if "volumetric_strain" in positions else None
    lateral = strain("lateral_strain") if volumetric is None and "lateral_strain" in positions else None
    if sum(v < 0 for v in deviatoric) > len(deviatoric) / 2:
        conversions.append("compression was negative in this file: the signs of stresses and strains were flipped "
                           "(demcal: compression and compaction positive)")
        deviatoric = [-v for v in deviatoric]
        axial = [-v for v in axial]
        volumetric = None if volumetric is None else [-v for v in volumetric]
        lateral = None if lateral is None else [-v for v in lateral]
    if volumetric is None and lateral is None:
        conversions.append(NO_VOLUMETRIC_STRAIN)
    elif volumetric is None and lateral is not None:
        # Compression positive: a specimen that bulges has negative lateral strain, whatever sign the file used.
        lateral_sign = -1.0 if sum(v > 0 for v in lateral) > len(lateral) / 2 else 1.0
        volumetric = [a + 2.0 * lateral_sign * r for a, r in zip(axial, lateral, strict=True)]
        conversions.append(f"volumetric strain computed as εv = εa + 2·εr from {quoted(positions['lateral_strain'][1])}"
                           + (" (its positive values taken as extension)" if lateral_sign < 0 else ""))
    curves = {"axial_strain": axial, "deviatoric_stress_mpa": deviatoric}
    if volumetric is not None:
        curves["volumetric_strain"] = volumetric
    data_rows = list(range(1, len(axial) + 1))
    if series is not None:
        curves[PRESSURE_COLUMN] = series
    elif _falling(axial):
        # A rig that logs from the end, or a sheet sorted the wrong way; a post-peak snap-back (class II) is a
        # minority of falling steps, and is dropped below.
        conversions.append(f"rows in reverse order (the axial strain falls from {axial[0]:g} to {axial[-1]:g}): "
                           "read from the last row up")
        curves = {name: column[::-1] for name, column in curves.items()}
        data_rows = data_rows[::-1]
    warnings: list[str] = []
    curves = _increasing_strain(curves, data_rows, warnings)
    return LabFile(curves, conversions, metadata, pressure, warnings)


ORIGIN_ARTEFACT_SHARE = 0.01
"""A fall of the axial strain before the peak within this share of the peak's strain of zero is an artefact at the
curve's start (a digitiser's click below the origin, a gauge zeroed late), not a garbled curve."""


def _increasing_strain(curves: dict[str, list[float]], data_rows: list[int],
                       warnings: list[str]) -> dict[str, list[float]]:
    """The curves without the points where the axial strain falls back below what it had reached (each test of a
    series file on its own): after the peak (a class II snap-back) and near the origin; each drop, and each fall
    elsewhere before the peak (kept: a garbled curve the submission refuses), stated in `warnings`."""
    if PRESSURE_COLUMN in curves:
        tests: dict[float, list[int]] = {}
        for index, pressure in enumerate(curves[PRESSURE_COLUMN]):
            tests.setdefault(pressure, []).append(index)
    else:
        tests = {math.nan: list(range(len(curves["axial_strain"])))}
    dropped: set[int] = set()
    for pressure, indices in tests.items():
        where = "" if math.isnan(pressure) else f"σ3 = {pressure:g} MPa: "
        axial = [curves["axial_strain"][i] for i in indices]
        stress = [curves["deviatoric_stress_mpa"][i] for i in indices]
        peak = max(range(len(stress)), key=stress.__getitem__)
        near_origin = ORIGIN_ARTEFACT_SHARE * abs(axial[peak])
        snap_back, artefact, garbled = [], [], []
        reached = axial[0]
        for k in range(1, len(axial)):
            if axial[k] > reached:
                reached = axial[k]
            elif k > peak:
                snap_back.append(k)
            elif max(abs(axial[k]), abs(reached)) <= near_origin:
                artefact.append(k)
            else:
                garbled.append(k)
                reached = axial[k]  # kept: the next points are compared with it, as the submission compares them
        rows = [data_rows[indices[k]] for k in range(len(indices))]
        if artefact:
            warnings.append(
                f"{where}dropped {_points(artefact)} at the start ({_rows(artefact, rows)}, εa = "
                f"{', '.join(f'{100 * axial[k]:.3g} %' for k in artefact[:5])}): the axial strain falls back there, "
                f"within {100 * ORIGIN_ARTEFACT_SHARE:g} % of the peak's strain from zero, an artefact of the curve's "
                "start (a digitised point below the origin, a gauge zeroed late)")
        if snap_back:
            warnings.append(
                f"{where}dropped {_points(snap_back)} after the peak ({_rows(snap_back, rows)}), where the axial "
                f"strain falls back below the {100 * max(axial[:snap_back[0]]):.4g} % it had reached (to "
                f"{100 * min(axial[k] for k in snap_back):.4g} % at the least): a class II snap-back, which a "
                "strain-controlled simulation cannot follow; R2 compares the points left")
        if garbled:
            k = garbled[0]
            warnings.append(
                f"{where}the axial strain falls before the peak at {_points(garbled)} ({_rows(garbled, rows)}; "
                f"first at data row {rows[k]}: {100 * axial[k]:.4g} % after {100 * axial[k - 1]:.4g} %): a garbled "
                "curve, or columns mixed up? It is kept as it is, and a calibration refuses it")
        dropped.update(indices[k] for k in (*snap_back, *artefact))
    if not dropped:
        return curves
    return {name: [v for i, v in enumerate(column) if i not in dropped] for name, column in curves.items()}


def _points(indices: list[int]) -> str:
    return f"{len(indices)} point{'s' if len(indices) != 1 else ''}"


def _rows(indices: list[int], rows: list[int]) -> str:
    """'data rows 35–40, 43' from the indices' rows, runs of consecutive rows joined."""
    numbers = sorted(rows[k] for k in indices)
    runs: list[list[int]] = []
    for number in numbers:
        if runs and number == runs[-1][-1] + 1:
            runs[-1].append(number)
        else:
            runs.append([number])
    text = ", ".join(f"{run[0]}–{run[-1]}" if len(run) > 1 else f"{run[0]}" for run in runs)
    return f"data row{'s' if len(numbers) != 1 else ''} {text}"


def _falling(values: list[float]) -> bool:
    """More steps down than up."""
    down = sum(b < a for a, b in zip(values, values[1:], strict=False))
    up = sum(b > a for a, b in zip(values, values[1:], strict=False))
    return down > up
