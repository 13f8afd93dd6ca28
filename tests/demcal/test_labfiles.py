"""A corpus of lab files as rigs and spreadsheets export them: the curves each must yield, or the message it must give.

Every readable file holds the same test (σ3 = 5 MPa; strains as fractions, stress in MPa, compression positive) in
another dress, so each must come back as the same curves.
"""

import io
import math
import os
import re
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from demcal.labfiles import (
    NO_VOLUMETRIC_STRAIN,
    LabFileError,
    lab_sheets,
    parse_number,
    pressure_from_name,
    read_lab_file,
    read_sheet,
)

AXIAL = np.linspace(0.0, 0.006, 25)
STRESS = 30000.0 * AXIAL * np.exp(-AXIAL / 0.004)  # MPa, peaks near 0.4 %
LATERAL = -0.3 * AXIAL - 30.0 * AXIAL**2  # extension
VOLUMETRIC = AXIAL + 2.0 * LATERAL


def fortran(value):
    """1.50000000000000e+000, as Fortran and MATLAB write numbers (a three-digit exponent)."""
    mantissa, exponent = f"{value:.14e}".split("e")
    return f" {mantissa}e{int(exponent):+04d}"


def table(header, columns, delimiter=",", decimal=".", fmt="{:.10g}"):
    """A lab file's text: a row of column names (none if header is None), then the columns; fmt None: `fortran`."""
    lines = [] if header is None else [delimiter.join(header)]
    for row in zip(*columns, strict=True):
        cells = (fortran(v) if fmt is None else fmt.format(float(v)) for v in row)
        lines.append(delimiter.join(cell.replace(".", decimal) for cell in cells))
    return "\n".join(lines) + "\n"


def canonical(delimiter=","):
    return table(["axial_strain", "deviatoric_stress_mpa", "volumetric_strain"], [AXIAL, STRESS, VOLUMETRIC],
                 delimiter)


GDS = ("Test type:,Triaxial compression\nSpecimen:,Fontainebleau FB-3\nDiameter (mm):,38.1\nHeight (mm):,76.2\n"
       "Cell pressure (kPa):,5000\n\n"
       + table(["Time (s)", "Axial Strain (%)", "Deviator Stress (kPa)", "Volumetric Strain (%)"],
               [AXIAL * 1e4, AXIAL * 100, STRESS * 1000, VOLUMETRIC * 100]))
EUROPEAN = ("Probe;Sandstein Probe 7\nManteldruck [MPa];5\n"
            + table(["Axialdehnung [%]", "Deviatorspannung [MPa]", "Volumendehnung [%]"],
                    [AXIAL * 100, STRESS, VOLUMETRIC * 100], ";", ","))
RIG = table(["ea [µε]", "q (MPa)", "er [µε]"], [AXIAL * 1e6, STRESS, LATERAL * 1e6], "\t")
COMPRESSION_NEGATIVE = table(["Axial strain (-)", "Deviatoric stress (MPa)", "Volumetric strain (-)"],
                             [-AXIAL, -STRESS, -VOLUMETRIC])

READABLE = [
    # (case, content, file name, a conversion the report must state, metadata it must find)
    ("demcal's own CSV", canonical().encode(), "lab_5MPa.csv", "σ3 = 5 MPa from the file name", {}),
    ("semicolons", canonical(";").encode(), "lab_5MPa.csv", None, {}),
    ("tabs", canonical("\t").encode(), "lab_5MPa.csv", None, {}),
    ("UTF-8 with a BOM", b"\xef\xbb\xbf" + canonical().encode(), "lab_5MPa.csv", None, {}),
    ("UTF-16 'Unicode text'", canonical("\t").encode("utf-16"), "lab_5MPa.txt", "UTF-16", {}),
    ("GDS-style export", GDS.encode("latin-1"), "FB3.csv", "read 'Axial Strain (%)' as axial strain in %",
     {"specimen": "Fontainebleau FB-3", "diameter_mm": 38.1, "height_mm": 76.2, "confining_pressure_mpa": 5.0}),
    ("GDS stress in kPa", GDS.encode("latin-1"), "FB3.csv", "read 'Deviator Stress (kPa)' in kPa", {}),
    ("GDS σ3 from its metadata", GDS.encode("latin-1"), "FB3.csv", "σ3 = 5 MPa from the metadata line", {}),
    ("European spreadsheet, decimal commas", EUROPEAN.encode("cp1252"), "probe7.csv", "decimal commas",
     {"specimen": "Sandstein Probe 7", "confining_pressure_mpa": 5.0}),
    ("European spreadsheet in Windows-1252", ("Bemerkung;Prüfung bei 20 °C\n" + EUROPEAN).encode("cp1252"),
     "probe7.csv", "Windows-1252", {}),
    ("rig export in microstrain with lateral strain", RIG.encode(), "rig_5MPa.dat", "εv = εa + 2·εr", {}),
    ("rig export, microstrain", RIG.encode(), "rig_5MPa.dat", "in µε, multiplied by 1e-06", {}),
    ("compression negative", COMPRESSION_NEGATIVE.encode(), "neg_5MPa.csv", "signs of stresses and strains", {}),
    ("percent with a unit in brackets", table(["axial_strain [%]", "deviatoric_stress [MPa]", "volumetric_strain [%]"],
                                              [AXIAL * 100, STRESS, VOLUMETRIC * 100]).encode(), "a_5MPa.csv",
     "multiplied by 0.01", {}),
    ("per mille", table(["Axial strain (‰)", "Deviator stress (MPa)", "Volumetric strain (‰)"],
                        [AXIAL * 1000, STRESS, VOLUMETRIC * 1000]).encode(), "a_5MPa.csv", "multiplied by 0.001", {}),
    ("psi", table(["axial_strain", "q (psi)", "volumetric_strain"], [AXIAL, STRESS / 0.006894757, VOLUMETRIC]).encode(),
     "a_5MPa.csv", "in psi", {}),
    ("stress in Pa", table(["axial_strain", "deviator stress [Pa]", "volumetric_strain"],
                           [AXIAL, STRESS * 1e6, VOLUMETRIC]).encode(), "a_5MPa.csv", "in Pa", {}),
    ("columns in another order, extra columns", table(
        ["volumetric_strain", "time_s", "deviatoric_stress_mpa", "axial_strain"],
        [VOLUMETRIC, AXIAL * 1e4, STRESS, AXIAL]).encode(), "a_5MPa.csv", None, {}),
    ("σ3 with a decimal comma in the name", canonical().encode(), "t_5,0MPa.csv", "σ3 = 5 MPa from the file name", {}),
    ("σ3 in kPa in the name", canonical().encode(), "s3-5000kPa.csv", "σ3 = 5 MPa from the file name", {}),
    ("axial stress σ1, σ3 from the metadata", ("Confining pressure: 5 MPa\n" + table(
        ["Axial strain (%)", "Axial stress (MPa)", "Volumetric strain (%)"],
        [AXIAL * 100, STRESS + 5.0, VOLUMETRIC * 100])).encode(), "specimen.csv",
     "deviatoric stress computed as σ1 − σ3 from 'Axial stress (MPa)' with σ3 = 5 MPa", {}),
    ("axial stress σ1 in kPa, compression negative, σ3 from the name", table(
        ["axial strain", "sigma1 [kPa]", "volumetric strain"],
        [-AXIAL, -(STRESS + 5.0) * 1000, -VOLUMETRIC]).encode(), "s_5MPa.csv", "signs of stresses and strains", {}),
    ("whitespace-separated .txt, scientific notation with e+000", table(
        ["axial_strain[%]", "deviatoric_stress[MPa]", "volumetric_strain[%]"], [AXIAL * 100, STRESS, VOLUMETRIC * 100],
        "    ", fmt=None).encode(), "lab_5MPa.txt", "multiplied by 0.01", {}),
    ("rows in reverse order", table(["axial_strain", "deviatoric_stress_mpa", "volumetric_strain"],
                                    [AXIAL[::-1], STRESS[::-1], VOLUMETRIC[::-1]]).encode(), "lab_5MPa.csv",
     "rows in reverse order", {}),
    ("reversed and compression negative", table(["Axial strain (%)", "Axial stress (MPa)", "Volumetric strain (%)"],
                                                [-AXIAL[::-1] * 100, -(STRESS[::-1] + 5.0), -VOLUMETRIC[::-1] * 100]
                                                ).encode(), "lab_5MPa.csv", "rows in reverse order", {}),
]

BROKEN = [
    ("percent without its unit", table(["axial_strain", "deviatoric_stress_mpa", "volumetric_strain"],
                                       [AXIAL * 100, STRESS, VOLUMETRIC * 100]).encode(),
     "name the unit in the header: 'axial_strain [%]'"),
    ("a stress with no unit", table(["Axial strain (%)", "Deviator stress", "Volumetric strain (%)"],
                                    [AXIAL * 100, STRESS, VOLUMETRIC * 100]).encode(),
     "'Deviator stress' has no unit"),
    ("an unknown strain unit", table(["Axial strain (mm)", "q (MPa)", "Volumetric strain (%)"],
                                     [AXIAL * 76, STRESS, VOLUMETRIC * 100]).encode(), "unknown strain unit 'mm'"),
    ("no column names", table(["a", "b", "c"], [AXIAL, STRESS, VOLUMETRIC]).encode(), "no row of column names"),
    ("decimal commas with comma delimiters", table(["axial_strain", "deviatoric_stress_mpa", "volumetric_strain"],
                                                   [AXIAL, STRESS, VOLUMETRIC], ",", ",").encode(),
     "decimal commas in a comma-separated file"),
    ("text in a number", canonical().replace("\n0.00025,", "\n0.00025x,", 1).encode(), "line 3, column 'axial_strain'"),
    ("metadata σ3 without a unit", ("Cell pressure: 5\n" + canonical()).encode(), "give the unit of the confining"),
    ("empty", b"", "the file is empty"),
    ("column names only", b"axial_strain,deviatoric_stress_mpa,volumetric_strain\n", "no data rows"),
    ("UTF-16 cut in the middle of a character", canonical().encode("utf-16")[:-1],
     "UTF-16 text with its byte-order mark that does not decode: an odd number of bytes"),
    ("UTF-16 with a lone surrogate", b"\xff\xfe" + "axial".encode("utf-16-le") + b"\x00\xd8" + b"a\x00",
     "UTF-16 text with its byte-order mark that does not decode"),
    ("a binary file", bytes(range(256)) * 8, "not a text file"),
    ("a byte that is neither UTF-8 nor Windows-1252", b"axial_strain,q (MPa),ev\n0,1,\x81\n",
     "neither UTF-8 nor Windows-1252 text: byte 0x81 at offset 28"),
    ("a malformed number in a metadata line", ("Cell pressure: 5.0.0 MPa\n" + canonical()).encode(),
     "metadata line 'Cell pressure: 5.0.0 MPa': '5.0.0' is not a number"),
    ("an underscore in a metadata number", ("Diameter: 1_0 mm\n" + canonical()).encode(),
     "'1_0' is not a number (an underscore"),
    ("an unknown length unit", ("Diameter: 38 furlongs\n" + canonical()).encode(), "unknown length unit 'furlongs'"),
    ("an underscore in a number", canonical().replace("\n0.00025,", "\n0.000_25,", 1).encode(),
     "line 3, column 'axial_strain': '0.000_25' is not a number (an underscore is not a decimal point)"),
    ("a number beyond a float", canonical().replace("\n0.00025,", "\n1e999,", 1).encode(),
     "line 3, column 'axial_strain': '1e999' is not a number"),
    ("no row of column names and no columns field", table(None, [AXIAL * 100, STRESS + 5.0], " ").encode(),
     "no row of column names: the numbers start at line 1 with 2 columns ('0 5'); name each column's role and unit "
     "in the form field columns"),
    ("an Excel 97–2003 workbook", b"\xd0\xcf\x11\xe0\xa1\xb1\x1a\xe1" + bytes(500), "save it as .xlsx"),
    ("a damaged workbook", b"PK\x03\x04" + bytes(100), "not a readable .xlsx workbook"),
]


def test_the_corpus_is_big_enough():
    assert len(READABLE) + len(BROKEN) >= 20


@pytest.mark.parametrize("case, content, name, conversion, metadata", READABLE, ids=[c[0] for c in READABLE])
def test_a_readable_file_yields_the_test_and_states_its_conversions(case, content, name, conversion, metadata):
    from demcal.service.uploads import pressure_for

    lab_file = read_lab_file(content, name)
    np.testing.assert_allclose(lab_file.columns["axial_strain"], AXIAL, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(lab_file.columns["deviatoric_stress_mpa"], STRESS, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(lab_file.columns["volumetric_strain"], VOLUMETRIC, rtol=1e-6, atol=1e-12)
    assert pressure_for(name, lab_file) == pytest.approx(5.0)
    if conversion:
        assert any(conversion in line for line in lab_file.conversions), lab_file.conversions
    for key, value in metadata.items():
        assert lab_file.metadata[key] == pytest.approx(value) if isinstance(value, float) else \
            lab_file.metadata[key] == value


@pytest.mark.parametrize("case, content, message", BROKEN, ids=[c[0] for c in BROKEN])
def test_an_ambiguous_or_broken_file_is_refused_with_the_way_out(case, content, message):
    with pytest.raises(LabFileError) as error:
        read_lab_file(content, "lab_5MPa.csv")
    assert message in str(error.value)


def test_an_unconfined_test_as_its_rig_exports_it():
    from demcal.service.uploads import pressure_for

    ucs = table(["Axial Strain (%)", "Axial Stress (MPa)", "Radial Strain (%)"],
                [AXIAL * 100, STRESS, LATERAL * 100]).encode("latin-1")
    lab_file = read_lab_file(ucs, "sandstone_UCS.csv")
    np.testing.assert_allclose(lab_file.columns["deviatoric_stress_mpa"], STRESS, rtol=1e-6)
    np.testing.assert_allclose(lab_file.columns["volumetric_strain"], VOLUMETRIC, rtol=1e-6, atol=1e-12)
    assert pressure_for("sandstone_UCS.csv", lab_file) == 0.0
    with pytest.raises(LabFileError, match="σ1 − σ3 needs σ3: give the form field confining_pressures_mpa"):
        read_lab_file(ucs, "sandstone.csv")


def test_sigma3_in_file_names():
    assert pressure_from_name("sandstone_5MPa.csv") == 5.0
    assert pressure_from_name("t_0,5MPa.csv") == 0.5  # was read as 5 MPa
    assert pressure_from_name("s3-10.5mpa.csv") == 10.5
    assert pressure_from_name("s3_500kPa.csv") == 0.5
    assert pressure_from_name("sandstone_UCS.csv") == pressure_from_name("unconfined-2.csv") == 0.0
    assert pressure_from_name("focus_test.csv") is None  # "ucs" inside a word is not a test type
    assert pressure_from_name("no_pressure.csv") is None


@pytest.mark.parametrize("name, pressure", [("gds_style_FB3.csv", 5.0), ("european_spreadsheet_probe7.csv", 10.0)])
def test_the_readmes_example_files_are_read(name, pressure):
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "docs" / "examples" / name
    lab_file = read_lab_file(path.read_bytes(), name)
    assert lab_file.metadata["confining_pressure_mpa"] == pressure
    assert len(lab_file.columns["axial_strain"]) == 32 and max(lab_file.columns["deviatoric_stress_mpa"]) > 30
    assert max(lab_file.columns["axial_strain"]) == pytest.approx(0.0062)


def test_a_headerless_file_is_read_with_the_column_roles_of_the_form():
    # As the granite's files come: axial strain in %, σ1 in MPa, two whitespace-separated columns, e+000 numbers.
    content = table(None, [AXIAL * 100, STRESS + 5.0], "    ", fmt=None).encode()
    lab_file = read_lab_file(content, "p_5.txt", columns="axial_strain[%], axial_stress[MPa]",
                             confining_pressure_mpa=5.0)
    np.testing.assert_allclose(lab_file.columns["axial_strain"], AXIAL, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(lab_file.columns["deviatoric_stress_mpa"], STRESS, rtol=1e-9, atol=1e-9)
    assert "volumetric_strain" not in lab_file.columns and NO_VOLUMETRIC_STRAIN in lab_file.conversions
    assert lab_file.confining_pressure_mpa == 5.0
    stated = "\n".join(lab_file.conversions)
    assert "the columns read as 'axial_strain[%]', 'axial_stress[MPa]' (the form field columns)" in stated
    assert "σ1 − σ3 from 'axial_stress[MPa]' with σ3 = 5 MPa" in stated and "multiplied by 0.01" in stated
    assert "σ3 = 5 MPa from the form field confining_pressures_mpa" in stated
    # A skipped column, and a file that names its own columns keeps its names (the field is said to be unused).
    skipped = read_lab_file(table(None, [AXIAL * 1e4, AXIAL, STRESS, VOLUMETRIC], ";").encode(), "a_5MPa.csv",
                            columns="skip,axial_strain,q[MPa],volumetric_strain")
    np.testing.assert_allclose(skipped.columns["volumetric_strain"], VOLUMETRIC, rtol=1e-9)
    named = read_lab_file(canonical().encode(), "a_5MPa.csv", columns="axial_strain[%],axial_stress[MPa]")
    np.testing.assert_allclose(named.columns["deviatoric_stress_mpa"], STRESS, rtol=1e-9)
    assert "the form field columns was not used: the file names its columns" in named.conversions


@pytest.mark.parametrize("columns, message", [
    ("axial_strian[%],axial_stress[MPa]", "'axial_strian[%]' is not a column role"),
    ("axial_strain[%]", "names fewer than two columns"),
    ("axial_strain[%],axial_stress[furlongs]", "unknown stress unit 'furlongs'"),
])
def test_wrong_column_roles_are_named(columns, message):
    content = table(None, [AXIAL * 100, STRESS + 5.0], " ").encode()
    with pytest.raises(LabFileError, match=re.escape(message)) as error:
        read_lab_file(content, "p_5MPa.txt", columns=columns)
    assert error.value.field == ("tests" if "furlongs" in columns else "columns")


def test_a_file_with_no_volumetric_strain_is_read_as_sigma_d_against_axial_strain():
    lab_file = read_lab_file(table(["axial_strain", "deviatoric_stress_mpa", "time"], [AXIAL, STRESS, AXIAL]).encode(),
                             "lab_5MPa.csv")
    assert set(lab_file.columns) == {"axial_strain", "deviatoric_stress_mpa"}
    assert NO_VOLUMETRIC_STRAIN in lab_file.conversions


def test_a_post_peak_snap_back_is_dropped_with_a_warning_and_not_taken_for_reversed_rows():
    # Class II granite: the axial strain falls back for a few points after the peak, then rises again.
    axial = np.concatenate([AXIAL, AXIAL[-1] - 0.0001 * np.arange(1, 6), AXIAL[-1] + 0.0002 * np.arange(1, 3)])
    stress = np.concatenate([STRESS, STRESS[-1] * np.linspace(0.9, 0.5, 5), STRESS[-1] * np.array([0.45, 0.4])])
    lab_file = read_lab_file(table(["axial_strain", "q (MPa)", "ev"], [axial, stress, 0.3 * axial]).encode(),
                             "g_5MPa.csv")
    kept = np.r_[0:25, 30:32]  # the five points of the snap-back (data rows 26–30) go, the two after it stay
    for column, values in (("axial_strain", axial), ("deviatoric_stress_mpa", stress),
                           ("volumetric_strain", 0.3 * axial)):
        np.testing.assert_allclose(lab_file.columns[column], values[kept])
    assert not any("reverse order" in line for line in lab_file.conversions)
    (warning,) = lab_file.warnings
    assert warning.startswith("dropped 5 points after the peak (data rows 26–30), where the axial strain falls "
                              "back below the 0.6 % it had reached (to 0.55 % at the least): a class II snap-back")


def test_a_point_below_the_origin_at_the_start_is_dropped_as_an_artefact():
    # As the granite's p_20.txt starts: (0, 0), then a digitised point just below zero.
    axial = np.concatenate([[0.0, -8.5e-6], AXIAL[1:]])
    stress = np.concatenate([[0.0, -0.3], STRESS[1:]])
    lab_file = read_lab_file(table(["axial_strain", "q (MPa)"], [axial, stress]).encode(), "g_5MPa.csv")
    np.testing.assert_allclose(lab_file.columns["axial_strain"], AXIAL)
    np.testing.assert_allclose(lab_file.columns["deviatoric_stress_mpa"], STRESS)
    (warning,) = lab_file.warnings
    assert warning.startswith("dropped 1 point at the start (data row 2, εa = -0.00085 %)")


def test_a_strain_that_falls_well_before_the_peak_is_kept_and_named_as_garbled():
    axial = AXIAL.copy()
    axial[8] = axial[5]  # far from the origin, before the peak (near εa = 0.4 %)
    lab_file = read_lab_file(table(["axial_strain", "q (MPa)"], [axial, STRESS]).encode(), "g_5MPa.csv")
    np.testing.assert_allclose(lab_file.columns["axial_strain"], axial)  # nothing dropped: it is not ours to guess
    (warning,) = lab_file.warnings
    assert "the axial strain falls before the peak at 1 point (data row 9; first at data row 9: 0.125 % after " \
        "0.175 %)" in warning and "a calibration refuses it" in warning


def test_each_test_of_a_series_file_drops_its_own_snap_back():
    snap_axial = np.concatenate([AXIAL, AXIAL[-1] - 0.0001 * np.arange(1, 4)])
    snap_stress = np.concatenate([STRESS, STRESS[-1] * np.array([0.9, 0.8, 0.7])])
    content = table(["axial_strain", "q (MPa)", "confining_pressure (MPa)"],
                    [np.concatenate([AXIAL, snap_axial]), np.concatenate([STRESS, snap_stress]),
                     np.r_[np.full(25, 1.0), np.full(28, 5.0)]])
    lab_file = read_lab_file(content.encode(), "series.csv")
    assert lab_file.columns["confining_pressure_mpa"] == [1.0] * 25 + [5.0] * 25
    np.testing.assert_allclose(lab_file.columns["axial_strain"], np.concatenate([AXIAL, AXIAL]))
    (warning,) = lab_file.warnings
    assert warning.startswith("σ3 = 5 MPa: dropped 3 points after the peak (data rows 51–53)")


def workbook(sheets):
    """An .xlsx workbook: {sheet title: rows of cell values}."""
    openpyxl = pytest.importorskip("openpyxl")
    book = openpyxl.Workbook()
    book.remove(book.active)
    for title, rows in sheets.items():
        sheet = book.create_sheet(title)
        for row in rows:
            sheet.append(list(row))
    buffer = io.BytesIO()
    book.save(buffer)
    return buffer.getvalue()


def test_an_excel_workbook_gives_one_test_per_sheet():
    header = ["Axial strain (%)", "Deviator stress (kPa)", "Volumetric strain (%)"]
    rows = [[float(a) * 100, float(q) * 1000, float(v) * 100] for a, q, v in zip(AXIAL, STRESS, VOLUMETRIC,
                                                                                   strict=True)]
    content = workbook({"5MPa": [header, *rows], "notes": [], "FB-4": [["Specimen", "FB-4"],
                                                                       ["Cell pressure (MPa)", 10], [], header,
                                                                       *rows[::-1]]})
    sheets = lab_sheets(content, "sandstone.xlsx")
    assert [sheet.name for sheet in sheets] == ["sandstone.xlsx [5MPa]", "sandstone.xlsx [FB-4]"]  # empty: skipped
    first, second = (read_sheet(sheet) for sheet in sheets)
    for lab_file in (first, second):
        np.testing.assert_allclose(lab_file.columns["axial_strain"], AXIAL, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(lab_file.columns["deviatoric_stress_mpa"], STRESS, rtol=1e-12)
        np.testing.assert_allclose(lab_file.columns["volumetric_strain"], VOLUMETRIC, rtol=1e-12, atol=1e-15)
    assert first.confining_pressure_mpa == 5.0 and second.confining_pressure_mpa == 10.0
    assert second.metadata == {"specimen": "FB-4", "confining_pressure_mpa": 10.0}
    assert "sheet 'FB-4' of the workbook 'sandstone.xlsx'" in second.conversions
    assert any("rows in reverse order" in line for line in second.conversions)
    # A bad cell is named by its sheet and Excel's row number.
    broken = workbook({"5MPa": [header, *rows[:3], ["0.1_0", 1.0, 1.0]]})
    with pytest.raises(LabFileError, match="line 5, column 'Axial strain \\(%\\)': '0.1_0' is not a number"):
        read_sheet(lab_sheets(broken, "b.xlsx")[0])


def test_a_damaged_workbook_is_refused_by_name():
    content = bytearray(workbook({"5MPa": [["axial_strain", "q (MPa)", "ev"], [0.001, 1.0, 0.001]]}))
    directory = content.index(b"PK\x01\x02")
    content[directory + 6:directory + 8] = (99).to_bytes(2, "little")  # "version needed to extract": 9.9
    with pytest.raises(LabFileError, match=r"not a readable \.xlsx workbook \(NotImplementedError: zip file version"):
        lab_sheets(bytes(content), "damaged.xlsx")


def test_a_workbook_too_large_to_read_quickly_is_refused(monkeypatch):
    from demcal import labsources

    monkeypatch.setattr(labsources, "MAX_WORKBOOK_CELLS", 100)
    content = workbook({"5MPa": [["axial_strain", "q (MPa)", "ev"], *([0.001, 1.0, 0.001] for _ in range(40))]})
    with pytest.raises(LabFileError, match="the workbook has more than 100 cells"):
        lab_sheets(content, "big.xlsx")


CRAFTED = 100_000


@pytest.mark.parametrize("case, content, name", [
    # Each took seconds to minutes (quadratic or worse) in the reader's earlier patterns.
    ("a header cell of opening brackets", ("axial strain " + "(" * CRAFTED + ",q (MPa)\n1,2\n").encode(), "a.csv"),
    ("a unit that never closes", ("axial_strain [" + "%" * CRAFTED + "],q (MPa)\n1,2\n").encode(), "a.csv"),
    ("a metadata line of separators", ("Specimen:" + " ;" * CRAFTED + "x\n" + canonical()).encode(), "a_5MPa.csv"),
    ("a metadata key of spaces", ("a" + " " * CRAFTED + "\n" + canonical()).encode(), "a_5MPa.csv"),
    ("a metadata number of digits", ("Cell pressure: " + "1" * CRAFTED + "x MPa\n" + canonical()).encode(), "a.csv"),
    ("a file name of digits", canonical().encode(), "1" * CRAFTED + ".csv"),
    ("a file name of digits and spaces", canonical().encode(), "1 " * CRAFTED + "MPx.csv"),
    ("a data line of one long cell", (canonical() + "1" * CRAFTED + "x,1,1\n").encode(), "a_5MPa.csv"),
])
def test_a_crafted_100_kb_line_is_read_in_well_under_a_second(case, content, name):
    started = time.process_time()
    try:
        read_lab_file(content, name)
    except LabFileError:
        pass
    assert time.process_time() - started < 0.5, case  # the earlier patterns took minutes


PEAK_MEMORY_OF_A_PARSE = """
import resource, sys
from demcal.labfiles import read_lab_file
content = open(sys.argv[1], "rb").read()
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
points = len(read_lab_file(content, "big_5MPa.csv").columns["axial_strain"])
print(points, (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) * 1024)
"""


def test_a_5_mib_file_is_read_in_bounded_memory(tmp_path):
    lines = ["axial_strain,deviatoric_stress_mpa,volumetric_strain"]
    lines += [f"{i * 1e-7:.10g},{3e-3 * i:.10g},{4e-8 * i:.10g}" for i in range(1, 185_000)]
    path = tmp_path / "big_5MPa.csv"
    path.write_text("\n".join(lines) + "\n")
    assert path.stat().st_size > 5_000_000
    # In a process of its own, so that its peak resident memory is the parse's (tracemalloc would triple the time).
    run = subprocess.run([sys.executable, "-c", PEAK_MEMORY_OF_A_PARSE, str(path)], capture_output=True, text=True,
                         check=True, env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    points, growth = map(int, run.stdout.split())
    assert points == len(lines) - 1
    # The floats read are 3 columns × 32 bytes per point (18 MB here); the earlier reader grew by 18× the file.
    assert growth < 10 * path.stat().st_size, f"{growth / 1e6:.0f} MB for a {path.stat().st_size / 1e6:.1f} MB file"


def test_numbers_are_read_strictly():
    assert [parse_number(t) for t in ("1", " -2.5e+000 ", ".5", "5.", "1E-3")] == [1.0, -2.5, 0.5, 5.0, 0.001]
    assert [parse_number(t) for t in ("1_0", "nan", "inf", "1e999", "1,5", "0x10", "١٢", "", "1 2")] == [None] * 9
    assert parse_number("1,5", decimal_comma=True) == 1.5


# Property-based: no bytes and no text make the reader fail other than with a LabFileError, and every table that a
# rig could write comes back as the numbers written.
@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=400))
def test_any_bytes_are_read_or_refused_with_a_lab_file_error(content):
    read_or_refuse(content)


LAB_TOKENS = st.sampled_from(["axial_strain", "Axial Strain (%)", "q (MPa)", "σ1 [kPa]", "volumetric_strain",
                              "er [µε]", "confining_pressure_mpa", "Cell pressure:", "Specimen", "5 MPa", "1_0",
                              "1e999", "-0.5", "0,25", "1.5e+000", "(", "[", '"', "", " ", "nan", "skip", "ev (%)"])


@settings(max_examples=100, deadline=None)
@given(st.lists(st.lists(st.one_of(LAB_TOKENS, st.floats(allow_nan=True, allow_infinity=True).map(repr),
                                   st.text(max_size=8)), max_size=5), max_size=12),
       st.sampled_from([",", ";", "\t", "  "]), st.sampled_from(["utf-8", "utf-16", "cp1252"]),
       st.one_of(st.none(), st.just("axial_strain[%],axial_stress[MPa]"), LAB_TOKENS))
def test_any_lab_like_text_is_read_or_refused_with_a_lab_file_error(rows, delimiter, encoding, columns):
    text = "\n".join(delimiter.join(row) for row in rows)
    read_or_refuse(text.encode(encoding, errors="replace"), columns)


def read_or_refuse(content, columns=None):
    try:
        lab_file = read_lab_file(content, "h_5MPa.csv", columns=columns)
    except LabFileError as error:
        assert str(error)
        return
    for values in lab_file.columns.values():
        assert all(math.isfinite(v) for v in values)
        assert len(values) == len(lab_file.columns["axial_strain"])


@settings(max_examples=60, deadline=None)
# Strains on a 1e-8 grid: a rig's strains differ by far more than a unit's round-off, which could otherwise make two
# neighbours equal once read (and the reader drops a point whose strain does not advance after the peak).
@given(st.lists(st.tuples(st.floats(1e-6, 0.05).map(lambda v: round(v, 8)), st.floats(0.01, 500.0),
                          st.floats(-0.05, 0.05)), min_size=2, max_size=40, unique_by=lambda row: row[0]),
       st.sampled_from([",", ";", "\t", " "]), st.sampled_from([("", 1.0), (" [%]", 100.0), (" (µε)", 1e6)]),
       st.sampled_from([(" (MPa)", 1.0), (" [kPa]", 1000.0)]), st.booleans(), st.booleans())
def test_a_table_as_a_rig_writes_it_comes_back_as_written(rows, delimiter, strain_unit, stress_unit, negative,
                                                          reversed_rows):
    rows = sorted(rows)
    axial, stress, volumetric = (np.array(column) for column in zip(*rows, strict=True))
    sign = -1.0 if negative else 1.0
    order = slice(None, None, -1) if reversed_rows else slice(None)
    header = [f"axial_strain{strain_unit[0]}", f"q{stress_unit[0]}", f"ev{strain_unit[0]}"]
    if delimiter == " ":
        header = [name.replace(" ", "") for name in header]
    if not strain_unit[0]:
        axial, volumetric = axial / 10, volumetric / 10  # a bare fraction stays below 10 %
    content = table(header, [sign * axial[order] * strain_unit[1], sign * stress[order] * stress_unit[1],
                             sign * volumetric[order] * strain_unit[1]], delimiter, fmt="{!r}").encode()
    lab_file = read_lab_file(content, "r_5MPa.csv")
    np.testing.assert_allclose(lab_file.columns["axial_strain"], axial, rtol=1e-12)
    np.testing.assert_allclose(lab_file.columns["deviatoric_stress_mpa"], stress, rtol=1e-12)
    np.testing.assert_allclose(lab_file.columns["volumetric_strain"], volumetric, rtol=1e-12, atol=1e-18)


def test_a_series_file_with_sigma1_takes_each_rows_sigma3():
    pressures = np.repeat([1.0, 5.0], len(AXIAL))
    content = table(["axial_strain", "sigma1 [MPa]", "ev", "confining_pressure [kPa]"],
                    [np.tile(AXIAL, 2), np.tile(STRESS, 2) + pressures, np.tile(VOLUMETRIC, 2), pressures * 1000])
    lab_file = read_lab_file(content.encode(), "series.csv")
    np.testing.assert_allclose(lab_file.columns["deviatoric_stress_mpa"], np.tile(STRESS, 2), atol=1e-9)
    np.testing.assert_allclose(lab_file.columns["confining_pressure_mpa"], pressures)
    assert "deviatoric stress computed as σ1 − σ3 from 'sigma1 [MPa]' with each row's σ3" in lab_file.conversions
