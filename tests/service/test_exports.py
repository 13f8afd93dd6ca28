import copy
import csv
import inspect
import io
import json

import pytest

from demcal.service.routes import exports
from demcal.service.routes.exports import _csv, neutralised
from tests.fakes import FakeSimulator
from tests.worker.test_runner import run_next, submit


@pytest.fixture
def finished(client, sessions, valid_request):
    valid_request["optimizer"]["max_evaluations"] = 8
    calibration_id = submit(client, valid_request)
    run_next(sessions, FakeSimulator())
    return calibration_id


@pytest.mark.parametrize("plot", ["r2", "curves"])
def test_plots_come_as_png_and_svg_with_labelled_axes(client, finished, plot):
    png = client.get(f"/calibrations/{finished}/plots/{plot}.png")
    assert png.status_code == 200 and png.headers["content-type"] == "image/png"
    assert png.content.startswith(b"\x89PNG")
    svg = client.get(f"/calibrations/{finished}/plots/{plot}.svg")
    assert svg.headers["content-type"].startswith("image/svg+xml")
    expected = "evaluation number" if plot == "r2" else "axial strain εa (%)"
    assert "<svg" in svg.text and expected in svg.text


def test_csv_downloads(client, finished):
    rows = list(csv.DictReader(io.StringIO(client.get(f"/calibrations/{finished}/evaluations.csv").text)))
    assert len(rows) == 8 and {"em_gpa", "phi_b_deg", "r2", "r2_sigma3_1mpa", "r2_sigma3_5mpa"} <= set(rows[0])
    accepted = list(csv.DictReader(io.StringIO(client.get(f"/calibrations/{finished}/accepted.csv").text)))
    assert accepted[0]["evaluation_index"] == "0"
    curves = list(csv.DictReader(io.StringIO(client.get(f"/calibrations/{finished}/best/curves.csv").text)))
    assert {row["source"] for row in curves} == {"lab", "dem"}
    assert {row["confining_pressure_mpa"] for row in curves} == {"1.0", "5.0"}


def test_the_whole_calibration_as_one_json_document(client, finished):
    document = client.get(f"/calibrations/{finished}/export").json()
    assert document["calibration"]["id"] == finished and len(document["evaluations"]) == 8
    assert document["best"]["r2"] == document["calibration"]["best_r2"]
    assert document["request"]["parameters"]["em_gpa"]["lower"] == 5


def events(text):
    parsed = []
    for block in text.strip().split("\n\n"):
        fields = dict(line.split(": ", 1) for line in block.splitlines() if ": " in line and not line.startswith(":"))
        if "event" in fields:
            parsed.append((fields["event"], fields.get("id"), json.loads(fields["data"])))
    return parsed


def test_events_stream_every_evaluation_then_ends_and_resume_with_last_event_id(client, finished):
    with client.stream("GET", f"/calibrations/{finished}/events") as response:
        assert response.headers["content-type"].startswith("text/event-stream")
        stream = events(response.read().decode())
    evaluations = [(i, data["r2"]) for kind, i, data in stream if kind == "evaluation"]
    assert [i for i, _ in evaluations] == [str(n) for n in range(8)]
    assert stream[-1][0] == "end"
    progress = [data for kind, _, data in stream if kind == "progress"]
    assert progress[-1]["status"] == "succeeded"
    with client.stream("GET", f"/calibrations/{finished}/events", headers={"Last-Event-ID": "5"}) as response:
        resumed = events(response.read().decode())
    assert [i for kind, i, _ in resumed if kind == "evaluation"] == ["6", "7"]


def test_the_api_key_also_works_as_a_cookie_for_the_web_page(client, finished, api_keys):
    key = client.headers.pop("X-API-Key")
    assert client.get(f"/calibrations/{finished}").status_code == 401
    client.cookies.set("demcal_api_key", key)
    assert client.get(f"/calibrations/{finished}").status_code == 200


def _degenerate(kind, n):
    strain = [i * 1e-4 for i in range(n)]
    return {
        "constant": {"axial_strain": strain, "deviatoric_stress_mpa": [5.0] * n, "volumetric_strain": [1e-4] * n},
        "vertical": {"axial_strain": [i * 1e-300 for i in range(n)],
                     "deviatoric_stress_mpa": [i * 1e10 for i in range(n)], "volumetric_strain": [1e-4] * n},
        "zero stress": {"axial_strain": strain, "deviatoric_stress_mpa": [0.0] * n, "volumetric_strain": [0.0] * n},
        "two points": {"axial_strain": [0.0, 1e-3], "deviatoric_stress_mpa": [0.0, 5.0],
                       "volumetric_strain": [0.0, 1e-4]},
    }[kind]


@pytest.mark.parametrize("where, kind", [("lab", "vertical"), ("lab", "constant"), ("dem", "zero stress"),
                                         ("dem", "two points")])
def test_degenerate_curves_are_not_computable_in_best_export_plots_and_csvs(client, sessions, finished, where, kind):
    """Curves the API now refuses may be in jobs stored before, and Yade may return them: every download still
    answers, with the properties those curves cannot give null and the reason said."""
    from demcal.storage.models import Evaluation, Job

    with sessions.begin() as session:
        job = session.get(Job, finished)
        if where == "lab":
            request = copy.deepcopy(job.request)
            request["tests"][0].update(_degenerate(kind, len(request["tests"][0]["axial_strain"])))
            job.request = request
        else:
            best = session.query(Evaluation).filter_by(job_id=finished, index=job.best_evaluation_index).one()
            curves = copy.deepcopy(best.simulated_curves)
            curves[0] = _degenerate(kind, len(curves[0]["axial_strain"]))
            best.simulated_curves = curves
    best = client.get(f"/calibrations/{finished}/best")
    assert best.status_code == 200, best.text[:300]
    resolution = best.json()["resolution"]  # the sample the answer holds for, beside it
    assert resolution["estimated_spheres"] > 0 and f"{resolution['width_mm']:g} × " in resolution["statement"]
    side = best.json()["macro_properties"]["experimental" if where == "lab" else "simulated"]
    assert side["tests"][0]["youngs_modulus_gpa"] is None
    assert side["tests"][0]["not_computable"]["youngs_modulus_gpa"].startswith("not computable")
    assert client.get(f"/calibrations/{finished}/export").status_code == 200
    for path in ("plots/curves.png", "plots/curves.svg", "plots/r2.png", "plots/pairs.png", "best/curves.csv",
                 "evaluations.csv", "accepted.csv", "intervals.csv"):
        assert client.get(f"/calibrations/{finished}/{path}").status_code == 200, path


@pytest.mark.parametrize("cell, sent", [
    ("=1+2", "'=1+2"), ("+1+2", "'+1+2"), ("-1+2", "'-1+2"), ("@SUM(A1)", "'@SUM(A1)"), ("\t=1", "'\t=1"),
    ("\r=1", "'\r=1"), ("-1.5e-3", "-1.5e-3"), ("+2", "+2"), ("plain", "plain"), (-0.25, -0.25), (None, None),
])
def test_a_cell_a_spreadsheet_would_run_is_text_and_a_negative_number_stays_a_number(cell, sent):
    assert neutralised(cell) == sent


def test_every_download_goes_through_the_neutralising_writer(client, finished):
    """No CSV route writes its own: each one's text is what `_csv` makes of its cells (a formula in the failure
    reason of a job, which Yade's log feeds, would go out as text)."""
    response = _csv("x.csv", ["=name", "value"], [['=HYPERLINK("http://evil.example","open")', -0.5], ["-1+2", "-2"]])
    assert response.headers["content-disposition"] == 'attachment; filename="x.csv"'
    rows = list(csv.reader(io.StringIO(response.body.decode())))
    assert rows == [["'=name", "value"], ['\'=HYPERLINK("http://evil.example","open")', "-0.5"], ["'-1+2", "-2"]]
    source = inspect.getsource(exports)
    assert source.count("csv.writer(") == 1 and source.count("return _csv(") == 5
    curves = list(csv.DictReader(io.StringIO(client.get(f"/calibrations/{finished}/best/curves.csv").text)))
    negative = [row["volumetric_strain"] for row in curves if row["volumetric_strain"].startswith("-")]
    assert negative and all(float(value) < 0 for value in negative)  # numbers stay numbers, unprefixed


def test_a_noise_floor_of_a_calibration_stored_before_todays_checks_is_422_not_500(client, sessions, finished):
    from demcal.storage.models import Job

    with sessions.begin() as session:
        job = session.get(Job, finished)
        request = copy.deepcopy(job.request)
        request["tests"][0]["axial_strain"] = [100 * v for v in request["tests"][0]["axial_strain"]]  # percent
        job.request = request
    response = client.post(f"/calibrations/{finished}/noise-floor", json={"repeats": 2})
    assert response.status_code == 422, response.text[:300]
    (error,) = response.json()["detail"]
    assert "stored request is refused" in error["msg"] and "percent numbers given as fractions" in error["msg"]
