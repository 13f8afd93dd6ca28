"""Lab files through the API: the preview and the multipart submission read them as they come (headerless with the
`columns` field, workbooks, broken encodings), off the event loop; a real granite's five files among them."""

import asyncio
import io
import json
from pathlib import Path

import numpy as np
import pytest

from demcal.service import lab_parsing, uploads

GRANITE = Path(__file__).resolve().parents[2] / "docs" / "examples" / "lac_du_bonnet_granite"
GRANITE_PRESSURES_MPA = (4, 10, 15, 20, 30)
GRANITE_COLUMNS = "axial_strain[%],axial_stress[MPa]"


def granite_rows_kept(axial_strain):
    """The rows whose strain is above every earlier one's: the points the reader keeps, found here by hand."""
    return [k for k in range(len(axial_strain)) if k == 0 or axial_strain[k] > max(axial_strain[:k])]


def granite_files():
    return [("tests", (f"p_{p}.txt", (GRANITE / f"p_{p}.txt").read_bytes(), "text/plain"))
            for p in GRANITE_PRESSURES_MPA]


def test_the_granites_five_files_are_previewed_with_the_column_roles_and_pressures_of_the_form(client):
    fields = {"columns": GRANITE_COLUMNS, "confining_pressures_mpa": ",".join(map(str, GRANITE_PRESSURES_MPA))}
    response = client.post("/lab-files/preview", files=granite_files(), data=fields)
    assert response.status_code == 200, response.text
    previews = response.json()
    assert [p["file"] for p in previews] == [f"p_{p}.txt" for p in GRANITE_PRESSURES_MPA]
    for pressure, preview in zip(GRANITE_PRESSURES_MPA, previews, strict=True):
        raw = np.loadtxt(GRANITE / f"p_{pressure}.txt")  # axial strain in %, σ1 in MPa
        kept = granite_rows_kept(raw[:, 0])
        (test,) = preview["tests"]
        assert test["confining_pressure_mpa"] == pressure
        np.testing.assert_allclose(test["axial_strain"], raw[kept, 0] / 100, rtol=1e-12)
        np.testing.assert_allclose(test["deviatoric_stress_mpa"], raw[kept, 1] - pressure, rtol=1e-12, atol=1e-9)
        assert "volumetric_strain" not in test
        stated = "\n".join(preview["conversions"])
        assert "the columns read as 'axial_strain[%]', 'axial_stress[MPa]' (the form field columns)" in stated
        assert f"σ1 − σ3 from 'axial_stress[MPa]' with σ3 = {pressure} MPa" in stated
        assert "multiplied by 0.01" in stated and "read σd–εa only" in stated
        # Every file snaps back after its peak; p_20.txt also starts with a point below the origin.
        *start, snap_back = preview["warnings"]
        dropped = len(raw) - len(kept)
        assert snap_back.startswith(f"dropped {dropped - len(start)} points after the peak (data rows ")
        assert [w.split(" (")[0] for w in start] == (["dropped 1 point at the start"] if pressure == 20 else [])
    # Martin's (1997) peaks: σ1 = 250 MPa at σ3 = 4 MPa up to 489 MPa at 30 MPa.
    peaks = [max(p["tests"][0]["deviatoric_stress_mpa"]) for p in previews]
    assert peaks == sorted(peaks) and 240 < peaks[0] < 250 and 455 < peaks[-1] < 462


def test_a_headerless_file_without_the_columns_field_is_answered_with_the_question(client):
    response = client.post("/lab-files/preview", files=granite_files()[:1])
    assert response.status_code == 422
    (detail,) = response.json()["detail"]
    assert detail["loc"] == ["body", "columns"]
    assert detail["msg"].startswith("p_4.txt: no row of column names: the numbers start at line 1 with 2 columns")
    assert "name each column's role and unit in the form field columns, e.g. 'axial_strain[%],axial_stress[MPa]'" \
        in detail["msg"]
    wrong = client.post("/lab-files/preview", files=granite_files()[:1], data={"columns": "strain,stress[MPa]"})
    assert wrong.status_code == 422 and wrong.json()["detail"][0]["loc"] == ["body", "columns"]
    assert "'strain' is not a column role" in wrong.json()["detail"][0]["msg"]


def test_the_granite_is_calibrated_on_sigma_d_alone_with_its_dropped_points_said(client, valid_request, sessions):
    valid_request.pop("tests")
    fields = {"job": json.dumps(valid_request), "columns": GRANITE_COLUMNS,
              "confining_pressures_mpa": "4,10,15,20,30"}
    response = client.post("/calibrations", files=granite_files(), data=fields)
    assert response.status_code == 202, response.text
    reports = response.json()["lab_files"]
    assert [len(r["warnings"]) for r in reports] == [1, 1, 1, 2, 1]
    calibration = client.get(response.headers["location"]).json()
    assert calibration["status"] == "queued" and calibration["confining_pressures_mpa"] == [4, 10, 15, 20, 30]
    # Each dropped stretch is the job's warning too, named by its file; so is each curve's start at σd = −σ3.
    dropped = [w for w in calibration["warnings"] if ": dropped " in w]
    assert len(dropped) == 6 and dropped[3].startswith("p_20.txt: dropped 1 point at the start (data row 2")
    assert sum("near −σ3" in w for w in calibration["warnings"]) == 5
    stored = client.get(f"{response.headers['location']}/export").json()["request"]
    assert [t["volumetric_strain"] for t in stored["tests"]] == [None] * 5
    assert stored["lab_files"][3]["warnings"] == reports[3]["warnings"]
    for pressure, test in zip(GRANITE_PRESSURES_MPA, stored["tests"], strict=True):
        raw = np.loadtxt(GRANITE / f"p_{pressure}.txt")
        assert len(test["axial_strain"]) == len(granite_rows_kept(raw[:, 0]))


def test_a_headerless_file_with_volumetric_strain_is_submitted_with_the_columns_field(client, valid_request):
    lab = valid_request.pop("tests")[1]
    text = "\n".join(f"{a * 100:.14e}    {q + 5.0:.14e}    {v * 100:.14e}"
                     for a, q, v in zip(lab["axial_strain"], lab["deviatoric_stress_mpa"], lab["volumetric_strain"],
                                        strict=True))
    fields = {"job": json.dumps(valid_request), "columns": "axial_strain[%],axial_stress[MPa],volumetric_strain[%]",
              "confining_pressures_mpa": "5"}
    response = client.post("/calibrations", files=[("tests", ("t.txt", text.encode(), "text/plain"))], data=fields)
    assert response.status_code == 202, response.text
    stored = client.get(f"{response.headers['location']}/export").json()["request"]["tests"][0]
    assert stored["confining_pressure_mpa"] == 5.0
    np.testing.assert_allclose(stored["deviatoric_stress_mpa"], lab["deviatoric_stress_mpa"], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(stored["volumetric_strain"], lab["volumetric_strain"], rtol=1e-9, atol=1e-15)


def test_a_workbook_is_previewed_one_test_per_sheet(client):
    openpyxl = pytest.importorskip("openpyxl")
    book = openpyxl.Workbook()
    book.remove(book.active)
    for title, pressure in (("s3 1MPa", 1.0), ("s3 5MPa", 5.0)):
        sheet = book.create_sheet(title)
        sheet.append(["Axial strain (%)", "Axial stress (MPa)", "Volumetric strain (%)"])
        for i in range(1, 12):
            sheet.append([0.05 * i, 20.0 * i + pressure, 0.01 * i])
    buffer = io.BytesIO()
    book.save(buffer)
    files = [("tests", ("sandstone.xlsx", buffer.getvalue(), "application/vnd.ms-excel"))]
    previews = client.post("/lab-files/preview", files=files).json()
    assert [p["file"] for p in previews] == ["sandstone.xlsx [s3 1MPa]", "sandstone.xlsx [s3 5MPa]"]
    assert [p["tests"][0]["confining_pressure_mpa"] for p in previews] == [1.0, 5.0]
    assert previews[1]["tests"][0]["deviatoric_stress_mpa"][0] == pytest.approx(20.0)


@pytest.mark.parametrize("name, content, message", [
    ("u16.txt", "axial_strain,q (MPa),ev\n0.001,1,0.001\n".encode("utf-16")[:-1],
     "u16.txt: UTF-16 text with its byte-order mark that does not decode: an odd number of bytes"),
    ("bin.dat", bytes(range(256)), "bin.dat: not a text file: a NUL byte at offset 0"),
    ("m.csv", b"Cell pressure: 5.0.0 MPa\naxial_strain,q (MPa),ev\n0.001,1,0.001\n0.002,2,0.002\n",
     "m.csv: metadata line 'Cell pressure: 5.0.0 MPa': '5.0.0' is not a number"),
])
def test_an_unreadable_file_is_a_422_that_names_the_file_and_the_problem(client, name, content, message):
    response = client.post("/lab-files/preview", files=[("tests", (name, content, "text/plain"))])
    assert response.status_code == 422
    (detail,) = response.json()["detail"]
    assert detail["loc"] == ["body", "tests", name] and detail["msg"].startswith(message)


@pytest.mark.parametrize("pressures, files, message", [
    ("1_0", 1, "'1_0' is not a pressure in MPa"), ("5,abc", 1, "'abc' is not a pressure"),
    ("5", 2, "1 pressures for more files (or workbook sheets) than that"),
    ("5,10,15", 2, "3 pressures for 2 files (or workbook sheets)"),
])
def test_the_pressures_field_is_read_strictly(client, pressures, files, message):
    content = b"axial_strain,sigma1 [MPa],ev\n0.001,6,0.001\n0.002,7,0.002\n"
    response = client.post("/lab-files/preview", data={"confining_pressures_mpa": pressures},
                           files=[("tests", (f"{i}.csv", content, "text/csv")) for i in range(files)])
    assert response.status_code == 422
    (detail,) = response.json()["detail"]
    assert detail["loc"] == ["body", "confining_pressures_mpa"] and message in detail["msg"]


def test_lab_files_are_parsed_off_the_event_loop(client, monkeypatch, valid_request):
    """A thread of the pool reads small ones (large ones: another process, below): an upload never holds /health
    or any other request."""
    threads_with_a_loop = []
    read_sheet = lab_parsing.read_sheet

    def watched(*args, **kwargs):
        try:
            asyncio.get_running_loop()
            threads_with_a_loop.append(True)
        except RuntimeError:
            threads_with_a_loop.append(False)
        return read_sheet(*args, **kwargs)

    monkeypatch.setattr(lab_parsing, "read_sheet", watched)
    files = [("tests", ("a_5MPa.csv", b"axial_strain,q (MPa),ev\n0.001,1,0.001\n0.002,2,0.002\n", "text/csv"))]
    assert client.post("/lab-files/preview", files=files).status_code == 200
    valid_request.pop("tests")
    client.post("/calibrations", files=files, data={"job": json.dumps(valid_request)})
    assert threads_with_a_loop == [False, False]


def test_large_files_are_parsed_in_another_process_and_their_errors_come_back_by_name(client, monkeypatch):
    # The API's own process never reads them: its reader would fail if it did.
    monkeypatch.setattr(lab_parsing, "read_sheet", lambda *args, **kwargs: pytest.fail("read in the API's process"))
    rows = "\n".join(f"{i * 1e-6:.8g},{i * 1e-3:.8g},{i * 1e-7:.8g}" for i in range(1, 15_000))
    content = ("axial_strain,q (MPa),ev\n" + rows).encode()
    assert len(content) >= uploads.PROCESS_PARSE_BYTES
    response = client.post("/lab-files/preview", files=[("tests", ("large_5MPa.csv", content, "text/csv"))])
    assert response.status_code == 200, response.text[:300]
    ((test,),) = [preview["tests"] for preview in response.json()]
    assert len(test["axial_strain"]) == 14_999 and test["confining_pressure_mpa"] == 5.0
    broken = content + b"\n0.1,x,0.1\n"
    response = client.post("/lab-files/preview", files=[("tests", ("large_5MPa.csv", broken, "text/csv"))])
    assert response.status_code == 422
    (detail,) = response.json()["detail"]
    assert detail["loc"] == ["body", "tests", "large_5MPa.csv"] and "'x'" in detail["msg"], detail


def test_a_file_with_more_points_than_a_test_may_have_is_refused_before_its_curves_are_sent_back(client):
    from demcal.service.schemas import MAX_POINTS_PER_TEST

    rows = "\n".join(f"{i * 1e-6:.8g},{i * 1e-3:.8g},{i * 1e-7:.8g}" for i in range(1, MAX_POINTS_PER_TEST + 2))
    content = ("axial_strain,q (MPa),ev\n" + rows).encode()
    response = client.post("/lab-files/preview", files=[("tests", ("long_5MPa.csv", content, "text/csv"))])
    assert response.status_code == 422
    (detail,) = response.json()["detail"]
    assert detail["loc"] == ["body", "tests", "long_5MPa.csv"]
    assert f"{MAX_POINTS_PER_TEST + 1:,} points, more than a test may have ({MAX_POINTS_PER_TEST:,})" in detail["msg"]
    # A series file counts its points per σ3.
    series = ("axial_strain,q (MPa),ev,confining_pressure_mpa\n"
              + "\n".join(f"{(i % 15000 + 1) * 1e-6:.8g},1,0.001,{1 + i // 15000}" for i in range(30000))).encode()
    assert client.post("/lab-files/preview", files=[("tests", ("s.csv", series, "text/csv"))]).status_code == 200


def test_a_submission_states_its_cost_and_warns_when_the_specimen_is_larger_than_the_sample(client, valid_request):
    lab = valid_request.pop("tests")[1]
    rows = "\n".join(f"{a},{q},{v}" for a, q, v in zip(lab["axial_strain"], lab["deviatoric_stress_mpa"],
                                                      lab["volumetric_strain"], strict=True))
    text = f"Diameter (mm): 44.3\nHeight (mm): 88.6\naxial_strain,deviatoric_stress_mpa,volumetric_strain\n{rows}"
    response = client.post("/calibrations", data={"job": json.dumps(valid_request), "confining_pressures_mpa": "5"},
                           files=[("tests", ("specimen.csv", text.encode(), "text/csv"))])
    assert response.status_code == 202, response.text
    cost = response.json()["cost_estimate"]
    assert cost["simulations"] > 0 and 0 < cost["wall_hours"] and cost["core_hours"] > 0
    assert f"{cost['simulations']} simulations" in cost["summary"]
    warnings = client.get(response.headers["location"]).json()["warnings"]
    assert any("specimen.csv" in w and "44.3 mm across" in w for w in warnings), warnings
    # The same file, its specimen the sample's size: no resolution warning.
    geometry = client.get(f"{response.headers['location']}/export").json()["request"]["sample"]
    same = text.replace("44.3", f"{geometry['width_mm']:g}").replace("88.6", f"{geometry['height_mm']:g}")
    again = client.post("/calibrations", data={"job": json.dumps(valid_request), "confining_pressures_mpa": "5"},
                        files=[("tests", ("specimen.csv", same.encode(), "text/csv"))])
    assert not any("mm across" in w for w in client.get(again.headers["location"]).json()["warnings"])


def test_a_cheap_fidelity_lowers_the_cost_estimate_and_a_sample_too_small_for_it_is_refused_by_name(
        client, valid_request):
    valid_request["sample"] = {"preset": "small"}
    one = {"method": "bayesian", "batch_size": 4, "max_evaluations": 32}
    costs = {}
    for name, optimizer in (("one", one), ("two", {**one, "low_fidelity_scale": 0.5, "low_fidelity_points": 24})):
        response = client.post("/calibrations", json={**valid_request, "optimizer": optimizer})
        assert response.status_code == 202, response.text
        costs[name] = response.json()["cost_estimate"]
    # The same 32 evaluations and 2 scatter points on 2 more packings each: 36 point-packings, of which the cheap
    # design's 24 cost about 1/16 (an eighth of the spheres in half the height): (8 + 4 + 24/16) / 36 ≈ 0.375.
    assert costs["two"]["simulations"] == costs["one"]["simulations"]
    assert 0.3 < costs["two"]["core_hours"] / costs["one"]["core_hours"] < 0.4, costs
    refused = client.post("/calibrations", json={**valid_request, "sample": {"preset": "tiny"},
                                                 "optimizer": {**one, "low_fidelity_scale": 0.2}})
    assert refused.status_code == 422 and "low_fidelity_scale 0.2" in refused.text, refused.text
    assert client.get("/calibrations").json()["total"] == 2
