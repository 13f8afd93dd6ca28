"""A corpus of lab files as rigs and spreadsheets export them: the curves each must yield, or the message it must give.

Every readable file holds the same test (σ3 = 5 MPa; strains as fractions, stress in MPa, compression positive) in
another dress, so each must come back as the same curves.
"""

import numpy as np
import pytest

from demcal.labfiles import LabFileError, pressure_from_name, read_lab_file

AXIAL = np.linspace(0.0, 0.006, 25)
STRESS = 30000.0 * AXIAL * np.exp(-AXIAL / 0.004)  # MPa, peaks near 0.4 %
LATERAL = -0.3 * AXIAL - 30.0 * AXIAL**2  # extension
VOLUMETRIC = AXIAL + 2.0 * LATERAL


def table(header, columns, delimiter=",", decimal=".", fmt="{:.10g}"):
    lines = [delimiter.join(header)]
    for row in zip(*columns, strict=True):
        lines.append(delimiter.join(fmt.format(v).replace(".", decimal) for v in row))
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
    ("no volumetric or lateral strain", table(["axial_strain", "deviatoric_stress_mpa", "time"],
                                              [AXIAL, STRESS, AXIAL]).encode(), "no volumetric strain column"),
    ("decimal commas with comma delimiters", table(["axial_strain", "deviatoric_stress_mpa", "volumetric_strain"],
                                                   [AXIAL, STRESS, VOLUMETRIC], ",", ",").encode(),
     "decimal commas in a comma-separated file"),
    ("text in a number", canonical().replace("\n0.00025,", "\n0.00025x,", 1).encode(), "line 3, column 'axial_strain'"),
    ("metadata σ3 without a unit", ("Cell pressure: 5\n" + canonical()).encode(), "give the unit of the confining"),
    ("empty", b"", "the file is empty"),
    ("column names only", b"axial_strain,deviatoric_stress_mpa,volumetric_strain\n", "no data rows"),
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
