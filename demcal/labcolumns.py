"""What the cells of a lab file's row of column names mean: the quantities in their common names (English, German,
French), the units of strain, stress and length with their factors to demcal's (a fraction, MPa, mm), where the row
of column names is (`find_header`), and the `columns` form field that names the columns of a file without one
(`parse_column_roles`). Reading the numbers under them is `demcal.labfiles`'s business."""

from __future__ import annotations

from demcal.labsources import LabFileError, Line, cells_of, delimiter_of, is_blank, parse_number, quoted

STRAIN_UNITS = {"": 1.0, "-": 1.0, "1": 1.0, "fraction": 1.0, "%": 1e-2, "‰": 1e-3, "permil": 1e-3,
                "µε": 1e-6, "με": 1e-6, "ue": 1e-6, "microstrain": 1e-6}
STRESS_UNITS = {"mpa": 1.0, "kpa": 1e-3, "pa": 1e-6, "psi": 0.006894757, "gpa": 1e3, "n/mm2": 1.0, "n/mm²": 1.0}
LENGTH_UNITS_MM = {"": 1.0, "mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4}

QUANTITIES = {
    # English as rigs and papers write it, then German and French spreadsheets.
    "axial_strain": ("axial strain", "axial_strain", "strain axial", "ea", "εa", "eps_a", "epsilon_a", "eax",
                     "axial strain ea", "e_a", "axialdehnung", "axiale dehnung", "déformation axiale",
                     "deformation axiale"),
    "deviatoric_stress": ("deviatoric stress", "deviator stress", "deviatoric_stress", "deviator_stress", "q",
                          "σ1-σ3", "sigma1-sigma3", "s1-s3", "differential stress", "deviator", "deviatorspannung",
                          "differenzspannung", "contrainte déviatorique", "déviateur", "deviateur", "σd"),
    # σ1, as an unconfined test reports it; σd = σ1 − σ3 needs σ3 (form, metadata, file name or 0 for a UCS file).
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
SKIPPED_COLUMN_ROLES = ("skip", "-", "")
"""Roles in the `columns` field for a column to leave out (a time, a displacement)."""
_SUFFIX_UNITS = {"_mpa": "mpa", "_kpa": "kpa", "_pa": "pa", "_psi": "psi", "_percent": "%", "_pct": "%"}
MAX_NAME_CHARACTERS = 120
"""A longer cell is not a column name."""


def split_unit(cell: str) -> tuple[str, str | None]:
    """('Axial Strain', '%') from 'Axial Strain (%)', 'axial_strain [%]' or 'deviatoric_stress_mpa'."""
    text = cell.strip().strip('"').strip()
    if text.endswith((")", "]")):
        start = max(text.rfind("("), text.rfind("["))
        unit = text[start + 1:-1]
        if start >= 0 and ")" not in unit and "]" not in unit:
            return text[:start].strip(), unit.strip()
    lowered = text.lower()
    for suffix, unit in _SUFFIX_UNITS.items():
        if lowered.endswith(suffix):
            return text[: -len(suffix)], unit
    return text, None


def quantity_of(name: str) -> str | None:
    key = " ".join(name.lower().replace("−", "-").split())
    for quantity, variants in QUANTITIES.items():
        if key in variants or key.replace("_", " ") in variants:
            return quantity
    return None


def _is_data_row(cells: list[str]) -> bool:
    filled = [cell for cell in cells if cell.strip()]
    return len(filled) >= 2 and all(parse_number(cell, decimal_comma=True) is not None for cell in filled)


def find_header(lines: list[Line]) -> tuple[int | None, int | None, str | None]:
    """(index of the row of column names or None, index of the first data row or None, delimiter)."""
    for index, line in enumerate(lines):
        if is_blank(line):
            continue
        delimiter = delimiter_of(line)
        cells = cells_of(line, delimiter)
        if _is_data_row(cells):
            return None, index, delimiter
        names = [quantity_of(split_unit(cell)[0]) for cell in cells
                 if cell.strip() and len(cell) <= MAX_NAME_CHARACTERS]
        if sum(name is not None for name in names) >= 2 and "axial_strain" in names:
            return index, index + 1, delimiter
    return None, None, None


def parse_column_roles(columns: str) -> list[str]:
    """The `columns` form field, 'axial_strain[%],axial_stress[MPa]', as header cells; refused with the role that
    is not one."""
    roles = [role.strip() for role in columns.split(",")]
    for role in roles:
        name = split_unit(role)[0]
        if name.lower() not in SKIPPED_COLUMN_ROLES and quantity_of(name) is None:
            raise LabFileError(f"{quoted(role)} is not a column role: use axial_strain, deviatoric_stress, "
                               "axial_stress, volumetric_strain, lateral_strain or confining_pressure, each with its "
                               "unit in brackets (axial_strain[%]), or skip for a column to leave out", "columns")
    if sum(quantity_of(split_unit(role)[0]) is not None for role in roles) < 2:
        raise LabFileError(f"{quoted(columns)} names fewer than two columns: give at least axial_strain and a stress, "
                           "e.g. 'axial_strain[%],axial_stress[MPa]'", "columns")
    return roles
