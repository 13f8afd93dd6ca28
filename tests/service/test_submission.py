import copy
import io
import json
import math

import pytest
from sqlalchemy import event, func, select
from sqlalchemy.engine import Engine

from demcal.storage.models import Job


def queued_count(sessions):
    with sessions() as session:
        return session.scalar(select(func.count(Job.id)))


def test_valid_submission_is_queued_with_a_location(client, valid_request, sessions):
    response = client.post("/calibrations", json=valid_request)
    assert response.status_code == 202, response.text
    body = response.json()
    assert response.headers["location"] == f"/calibrations/{body['id']}" == body["url"]
    calibration = client.get(body["url"]).json()
    assert calibration["status"] == "queued"
    assert calibration["max_evaluations"] == 3
    assert calibration["free_parameters"] == ["em_gpa", "phi_b_deg"]
    assert calibration["sample"]["preset"] == "tiny" and calibration["sample"]["width_mm"] == 10.0
    assert queued_count(sessions) == 1


def _mutate(request, path, value):
    target = request
    for key in path[:-1]:
        target = target[key]
    if value is _DELETE:
        del target[path[-1]]
    else:
        target[path[-1]] = value


_DELETE = object()
INVALID = [
    ("lengths differ", ("tests", 0, "volumetric_strain"), [0.001] * 5, "equal lengths"),
    ("NaN", ("tests", 0, "deviatoric_stress_mpa", 3), math.nan, "finite number"),
    ("infinite", ("tests", 1, "axial_strain", 3), math.inf, "finite number"),
    ("too few points", ("tests", 0), {"confining_pressure_mpa": 1.0, "axial_strain": [0.001 * i for i in range(5)],
                                      "deviatoric_stress_mpa": [1.0] * 5, "volumetric_strain": [0.001] * 5},
     "at least 10 points"),
    ("strain not increasing", ("tests", 0, "axial_strain", 4), 0.0, "strictly increasing"),
    ("lower >= upper", ("parameters", "em_gpa"), {"lower": 50, "upper": 50}, "must be below upper"),
    ("start outside", ("parameters", "em_gpa", "start"), 200.0, "must lie within"),
    ("unknown parameter", ("parameters", "young"), {"lower": 1, "upper": 2}, "unknown parameter 'young'"),
    ("negative sigma3", ("tests", 0, "confining_pressure_mpa"), -1.0, "greater than or equal to 0"),
    ("no replicate", ("sample", "replicates"), 0, "greater than or equal to 1"),
    ("unknown optimizer", ("optimizer", "method"), "random", "unknown optimizer method 'random'; known: gsa, tpe"),
    ("unknown interval method", ("uncertainty",), {"method": "bootstrap"},
     "'indistinguishable set' or 'noise likelihood'"),
    ("too many replicates", ("sample", "replicates"), 17, "less than or equal to 16"),
    ("noise stop of 0 chains", ("optimizer", "stop_within_noise_chains"), 0, "greater than or equal to 1"),
    ("unknown field", ("tests", 0, "color"), "red", "Extra inputs are not permitted"),
    ("no parameters", ("parameters",), {}, "at least 1 item"),
    ("fixed and free", ("fixed",), {"em_gpa": 40.0}, "both calibrated and fixed"),
    ("bad preset", ("sample", "preset"), "huge", "tiny"),
    ("absurd bound", ("parameters", "phi_b_deg"), {"lower": 10, "upper": 95}, "outside its admissible range"),
]


@pytest.mark.parametrize("case, path, value, message", INVALID, ids=[case[0] for case in INVALID])
def test_invalid_submission_names_the_problem_and_queues_nothing(client, valid_request, sessions, case, path, value,
                                                                  message):
    request = copy.deepcopy(valid_request)
    _mutate(request, path, value)
    response = client.post("/calibrations", content=json.dumps(request), headers={"content-type": "application/json"})
    assert response.status_code == 422, response.text
    details = response.json()["detail"]
    assert any(message in d["msg"] for d in details), details
    assert all(d["loc"][0] == "body" for d in details)
    assert queued_count(sessions) == 0


def test_error_location_names_the_test_and_field(client, valid_request):
    valid_request["tests"][1]["deviatoric_stress_mpa"][2] = "abc"
    detail = client.post("/calibrations", json=valid_request).json()["detail"]
    assert detail[0]["loc"] == ["body", "tests", 1, "deviatoric_stress_mpa", 2]


def test_malformed_json_is_422(client):
    response = client.post("/calibrations", content=b'{"tests": [', headers={"content-type": "application/json"})
    assert response.status_code == 422 and "not valid JSON" in response.json()["detail"][0]["msg"]


def csv_file(test):
    rows = ["axial_strain,deviatoric_stress_mpa,volumetric_strain"]
    rows += [f"{a},{s},{v}" for a, s, v in
             zip(test["axial_strain"], test["deviatoric_stress_mpa"], test["volumetric_strain"], strict=True)]
    return io.BytesIO("\n".join(rows).encode())


def test_multipart_with_pressures_in_file_names(client, valid_request):
    tests = valid_request.pop("tests")
    files = [("tests", ("sandstone_1MPa.csv", csv_file(tests[0]), "text/csv")),
             ("tests", ("sandstone_5MPa.csv", csv_file(tests[1]), "text/csv"))]
    response = client.post("/calibrations", data={"job": json.dumps(valid_request)}, files=files)
    assert response.status_code == 202, response.text
    assert client.get(response.headers["location"]).json()["confining_pressures_mpa"] == [1.0, 5.0]


def test_multipart_errors_name_the_file_and_line(client, valid_request):
    tests = valid_request.pop("tests")
    broken = csv_file(tests[0]).getvalue().decode().replace("\n0.0001", "\nabc", 1).encode()
    files = [("tests", ("t.csv", io.BytesIO(broken), "text/csv"))]
    response = client.post("/calibrations", data={"job": json.dumps(valid_request), "confining_pressures_mpa": "1"},
                           files=files)
    assert response.status_code == 422
    detail = response.json()["detail"][0]
    assert detail["loc"] == ["body", "tests", "t.csv"] and "line" in detail["msg"] and "not a number" in detail["msg"]

    files = [("tests", ("no_pressure.csv", csv_file(tests[0]), "text/csv"))]
    response = client.post("/calibrations", data={"job": json.dumps(valid_request)}, files=files)
    assert response.status_code == 422 and "confining pressure" in response.json()["detail"][0]["msg"]


def test_unknown_calibration_is_404(client):
    assert client.get("/calibrations/999").status_code == 404
    assert client.post("/calibrations/999/cancel").status_code == 404


def test_list_is_paginated_newest_first(client, valid_request):
    ids = [client.post("/calibrations", json=valid_request).json()["id"] for _ in range(3)]
    page = client.get("/calibrations", params={"page": 1, "page_size": 2}).json()
    assert [c["id"] for c in page["items"]] == ids[::-1][:2] and page["total"] == 3
    second_page = client.get("/calibrations", params={"page": 2, "page_size": 2}).json()["items"]
    assert [c["id"] for c in second_page] == [ids[0]]


def test_cancel_a_queued_calibration_and_it_never_starts(client, valid_request, sessions):
    from demcal.storage.queue import claim_next

    calibration_id = client.post("/calibrations", json=valid_request).json()["id"]
    response = client.post(f"/calibrations/{calibration_id}/cancel")
    assert response.status_code == 202 and response.json()["status"] == "cancelled"
    assert claim_next(sessions, "w", 60) is None
    assert client.post(f"/calibrations/{calibration_id}/cancel").status_code == 409


def test_multipart_with_one_series_file_holding_a_sigma3_column(client, valid_request):
    tests = valid_request.pop("tests")
    rows = ["confining_pressure_mpa,axial_strain,deviatoric_stress_mpa,volumetric_strain"]
    for test in tests:
        rows += [f"{test['confining_pressure_mpa']},{a},{s},{v}" for a, s, v in
                 zip(test["axial_strain"], test["deviatoric_stress_mpa"], test["volumetric_strain"], strict=True)]
    files = [("tests", ("series.csv", io.BytesIO("\n".join(rows).encode()), "text/csv"))]
    response = client.post("/calibrations", data={"job": json.dumps(valid_request)}, files=files)
    assert response.status_code == 202, response.text
    calibration_id = response.json()["id"]
    assert client.get(f"/calibrations/{calibration_id}").json()["confining_pressures_mpa"] == [1.0, 5.0]


def test_several_specimens_at_one_sigma3_are_accepted_and_one_specimen_twice_is_not(client, valid_request, sessions):
    second_specimen = copy.deepcopy(valid_request["tests"][1])
    second_specimen["deviatoric_stress_mpa"] = [1.02 * v for v in second_specimen["deviatoric_stress_mpa"]]
    valid_request["tests"].append(second_specimen)
    response = client.post("/calibrations", json=valid_request)
    assert response.status_code == 202, response.text
    assert client.get(response.headers["location"]).json()["confining_pressures_mpa"] == [1.0, 5.0, 5.0]

    valid_request["tests"].append(copy.deepcopy(valid_request["tests"][0]))
    response = client.post("/calibrations", json=valid_request)
    assert response.status_code == 422
    assert "tests 0 and 3 are the same specimen" in response.json()["detail"][0]["msg"]
    assert queued_count(sessions) == 1


def test_replicates_beyond_the_process_budget_are_queued_with_a_warning(client, valid_request):
    valid_request["sample"]["replicates"] = 3  # 2 distinct σ3 × 3 packings = 6 simulations, budget 2
    calibration = client.get(client.post("/calibrations", json=valid_request).headers["location"]).json()
    assert calibration["sample"]["replicates"] == 3
    (warning,) = calibration["warnings"]
    assert "6 simulations" in warning and "at most 2 at once" in warning and "3 rounds" in warning
    valid_request["sample"]["replicates"] = 1
    assert client.get(client.post("/calibrations", json=valid_request).headers["location"]).json()["warnings"] == []


GDS_EXPORT = ("Specimen:,FB-3\nCell pressure (kPa):,5000\n\n"
              "Axial Strain (%),Deviator Stress (kPa),Volumetric Strain (%)\n"
              + "\n".join(f"{0.025 * i},{2500.0 * i - 40.0 * i * i},{0.01 * i - 0.0008 * i * i}" for i in range(20)))


def test_a_lab_export_is_previewed_then_queued_with_what_was_read_from_it(client, valid_request):
    files = [("tests", ("FB3.csv", GDS_EXPORT.encode("latin-1"), "text/csv"))]
    (preview,) = client.post("/lab-files/preview", files=files).json()
    assert preview["metadata"] == {"specimen": "FB-3", "confining_pressure_mpa": 5.0}
    assert any("read 'Axial Strain (%)' as axial strain in %" in c for c in preview["conversions"])
    assert preview["tests"][0]["confining_pressure_mpa"] == 5.0
    assert preview["tests"][0]["deviatoric_stress_mpa"][1] == pytest.approx(2.46)
    valid_request.pop("tests")
    response = client.post("/calibrations", data={"job": json.dumps(valid_request)}, files=files)
    assert response.status_code == 202, response.text
    assert response.json()["lab_files"][0]["conversions"] == preview["conversions"]
    stored = client.get(f"{response.headers['location']}/export").json()["request"]
    assert stored["tests"][0]["confining_pressure_mpa"] == 5.0 and stored["lab_files"][0]["file"] == "FB3.csv"
    broken = [("tests", ("b.csv", b"axial_strain,deviatoric_stress_mpa,volumetric_strain\n2,3,4\n", "text/csv"))]
    detail = client.post("/lab-files/preview", files=broken).json()["detail"][0]
    assert detail["loc"] == ["body", "tests", "b.csv"] and "name the unit in the header" in detail["msg"]


def test_a_team_may_have_so_many_jobs_queued_and_no_job_may_cost_too_much(client, valid_request, sessions):
    client.app.state.settings.max_active_jobs_per_team = 2
    assert [client.post("/calibrations", json=valid_request).status_code for _ in range(3)] == [202, 202, 429]
    response = client.post("/calibrations", json=valid_request)
    assert "has 2 jobs queued or running" in response.json()["detail"] and "DEMCAL_MAX_ACTIVE_JOBS_PER_TEAM" in \
        response.json()["detail"]
    first = client.get("/calibrations").json()["items"][-1]["id"]
    client.post(f"/calibrations/{first}/cancel")
    assert client.post("/calibrations", json=valid_request).status_code == 202
    assert queued_count(sessions) == 3

    client.app.state.settings.max_active_jobs_per_team = 100
    valid_request["optimizer"].update(max_evaluations=100_000, independent_runs=16)
    response = client.post("/calibrations", json=valid_request)
    assert response.status_code == 422
    message = response.json()["detail"][0]["msg"]
    assert "1.53e+09 sphere-simulations" in message and "DEMCAL_MAX_JOB_SPHERE_SIMULATIONS" in message
    assert queued_count(sessions) == 3


def test_plausible_but_suspect_lab_values_are_queued_with_a_warning(client, valid_request):
    softening = copy.deepcopy(valid_request["tests"][1])
    softening["deviatoric_stress_mpa"][-1] = 0.5 * max(softening["deviatoric_stress_mpa"])
    kpa_test = copy.deepcopy(valid_request["tests"][0])
    # A 2.6 MPa peak written in kPa into the MPa column (the 26 MPa curve as 2,621 "MPa").
    kpa_test["deviatoric_stress_mpa"] = [100 * v for v in kpa_test["deviatoric_stress_mpa"]]
    unconfined = {**copy.deepcopy(valid_request["tests"][0]), "confining_pressure_mpa": 0.0}
    valid_request["tests"] = [softening, kpa_test, unconfined]
    # 10 MPa against a 26 MPa UCS: a rock 2.6 times weaker in tension, where rocks are 10–20 (400 MPa is refused).
    valid_request["brazilian_tests"] = [{"tensile_strength_mpa": 10.0}]
    created = client.post("/calibrations", json=valid_request)
    assert created.status_code == 202, created.text
    warnings = client.get(created.json()["url"]).json()["warnings"]
    assert any(w.startswith("tests[0] (σ3 = 5 MPa): the lab curve goes on past its peak down to 50 %") and
               "below 90 %" in w for w in warnings), warnings
    assert any(w.startswith("tests[1] (σ3 = 1 MPa)") and "is it in kPa?" in w for w in warnings), warnings
    assert any(w.startswith("brazilian_tests[0]: UCS/σt = 2.6") and "check the units" in w for w in warnings), warnings


def test_the_strain_limit_follows_the_longest_lab_curve(client, valid_request):
    valid_request["tests"][1]["axial_strain"] = [2.5 * v for v in valid_request["tests"][1]["axial_strain"]]
    created = client.post("/calibrations", json=valid_request).json()
    stored = client.get(f"{created['url']}/export").json()["request"]
    longest = valid_request["tests"][1]["axial_strain"][-1]
    assert stored["loading"]["max_axial_strain"] == pytest.approx(1.05 * longest) and longest > 0.007


def test_a_plain_submission_has_no_warning(client, valid_request):
    created = client.post("/calibrations", json=valid_request).json()
    assert client.get(created["url"]).json()["warnings"] == []


# The optimizer object derives from the registry (demcal.optimizers): each method, its own settings.
OPTIMIZER_REFUSALS = [
    ("unknown method", {"method": "bayes"}, "unknown optimizer method 'bayes'; known: gsa, tpe"),
    ("GSA's setting with TPE", {"method": "tpe", "initial_temperature": 5},
     "initial_temperature is a setting of gsa, not of tpe"),
    ("two of GSA's settings with TPE", {"method": "tpe", "visiting_q": 2.5, "max_chains": 3},
     "visiting_q is a setting of gsa, not of tpe; max_chains is a setting of gsa, not of tpe"),
    ("a stored-only setting", {"visiting_distribution": "student_t_legacy"}, "Extra inputs are not permitted"),
    ("no method's setting", {"method": "tpe", "temperature": 5}, "Extra inputs are not permitted"),
    ("a method that is not a string", {"method": ["gsa"]}, "method must be one of: gsa, tpe"),
]


@pytest.mark.parametrize("case, optimizer, message", OPTIMIZER_REFUSALS, ids=[c[0] for c in OPTIMIZER_REFUSALS])
def test_an_optimizer_object_is_refused_by_name_and_queues_nothing(client, valid_request, sessions, case, optimizer,
                                                                     message):
    response = client.post("/calibrations", json={**valid_request, "optimizer": optimizer})
    assert response.status_code == 422, response.text
    details = response.json()["detail"]
    assert any(message in d["msg"] for d in details), details
    assert all(d["loc"][:2] == ["body", "optimizer"] for d in details), details
    assert queued_count(sessions) == 0


def test_a_limit_of_a_methods_own_setting_is_reported_at_its_field(client, valid_request):
    response = client.post("/calibrations", json={**valid_request, "optimizer": {"visiting_q": 3.5}})
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"] == ["body", "optimizer", "visiting_q"]


@pytest.mark.parametrize("optimizer, method, max_evaluations", [
    ({"method": "gsa", "max_evaluations": 3, "initial_temperature": 5}, "gsa", 3),  # as clients send it today
    ({"max_chains": 7}, "gsa", 2 * 2 * 7 + 1),  # no method: GSA; its default limit follows its chains
    ({"method": "tpe"}, "tpe", 2 * 2 * 120 + 1),  # TPE's default: the thesis's GSA budget
])
def test_each_method_is_queued_with_its_own_settings_and_defaults(client, valid_request, optimizer, method,
                                                                  max_evaluations):
    response = client.post("/calibrations", json={**valid_request, "optimizer": optimizer})
    assert response.status_code == 202, response.text
    stored = client.get(f"{response.headers['location']}/export").json()["request"]["optimizer"]
    assert (stored["method"], stored["max_evaluations"]) == (method, max_evaluations)
    if method == "gsa":
        assert (stored["visiting_q"], stored["visiting_distribution"]) == (2.2, "tsallis")
        assert stored["initial_temperature"] == optimizer.get("initial_temperature", 10.0)
    else:
        assert "visiting_q" not in stored and "initial_temperature" not in stored


def test_the_api_lists_each_methods_own_settings_and_the_schema_each_methods_model(client):
    methods = client.get("/parameters").json()["optimizer_methods"]
    assert methods["gsa"]["settings"] == {"visiting_q": 2.2, "acceptance_q": -5.0, "initial_temperature": 10.0,
                                          "max_chains": 120}
    assert methods["tpe"]["settings"] == {}
    schemas = client.get("/openapi.json").json()["components"]["schemas"]
    gsa = schemas["GSAOptimizerIn"]["properties"]
    assert gsa["visiting_q"]["exclusiveMaximum"] == 3.0 and gsa["visiting_q"]["description"].startswith("qv")
    assert "visiting_q" not in schemas["TPEOptimizerIn"]["properties"]
def test_the_list_and_the_status_poll_read_no_request(client, valid_request):
    """Their rows come from the jobs' own columns (the summary): the request, with its lab curves, is not read."""
    created = client.post("/calibrations", json=valid_request).json()
    statements = []

    def record(connection, cursor, statement, parameters, context, executemany):
        statements.append(statement)

    event.listen(Engine, "before_cursor_execute", record)
    try:
        listed = client.get("/calibrations?page_size=100").json()
        polled = client.get(created["url"]).json()
    finally:
        event.remove(Engine, "before_cursor_execute", record)
    assert listed["items"][0]["confining_pressures_mpa"] == [1.0, 5.0] == polled["confining_pressures_mpa"]
    assert polled["free_parameters"] == ["em_gpa", "phi_b_deg"] and polled["sample"]["preset"] == "tiny"
    jobs_reads = [s for s in statements if "FROM jobs" in s]
    assert jobs_reads and not any("jobs.request" in s for s in jobs_reads), jobs_reads
