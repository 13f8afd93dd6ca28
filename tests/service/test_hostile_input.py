"""A corpus of bad submissions: each gets a 4xx naming the problem, none a 5xx, nothing is queued."""

from __future__ import annotations

import copy
import json

import httpx
import pytest
from sqlalchemy import func, select

from demcal.storage.database import create_database_engine, create_session_factory
from demcal.storage.keys import create_key
from demcal.storage.models import Job
from devtools.processes import UNLIMITED_RATES, free_port, service_environment, start, wait_until_healthy
from tests.conftest import lab_test_json

GOOD_TEST = lab_test_json(5.0)
N = len(GOOD_TEST["axial_strain"])
GOOD_REQUEST = {
    "tests": [GOOD_TEST],
    "parameters": {"em_gpa": {"lower": 5, "upper": 120, "start": 38.9}, "phi_b_deg": {"lower": 10, "upper": 50}},
    "optimizer": {"max_evaluations": 3},
    "sample": {"preset": "tiny"},
}
HEADER = "axial_strain,deviatoric_stress_mpa,volumetric_strain"


def good_csv(delimiter=",") -> str:
    rows = zip(GOOD_TEST["axial_strain"], GOOD_TEST["deviatoric_stress_mpa"], GOOD_TEST["volumetric_strain"],
               strict=True)
    return "\n".join([HEADER.replace(",", delimiter)] + [delimiter.join(map(repr, row)) for row in rows]) + "\n"


def mutated(path, value):
    request = copy.deepcopy(GOOD_REQUEST)
    target = request
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    return request


def json_cases():
    body = json.dumps(GOOD_REQUEST)
    for cut in range(1, len(body), max(1, len(body) // 60)):
        yield f"truncated JSON at byte {cut}", body[:cut].encode()
    for text in ["", "null", "[]", '"calibrate"', "42", "true", "{", "}", '{"tests": }', "{'tests': []}",
                 "NaN", '{"tests": [1, 2,]}']:
        yield f"not a calibration object: {text!r}", text.encode()
    yield "invalid UTF-8", b'{"name": "\xff\xfe"}'
    yield "UTF-16 encoded JSON", json.dumps(GOOD_REQUEST).encode("utf-16")
    yield "deeply nested arrays", b"[" * 100_000 + b"]" * 100_000
    yield "deeply nested objects", b'{"a":' * 50_000 + b"1" + b"}" * 50_000
    yield "nested JSON inside a field", json.dumps(mutated(("name",), {"a": [[[[[]]]]]})).encode()
    yield "a 5000-digit integer", body.replace('"max_evaluations": 3', '"max_evaluations": ' + "9" * 5000).encode()
    yield "a 5000-digit integer as the whole body", b"9" * 5000


FIELD_CASES = [
    (("tests",), [], "nothing to calibrate against"),
    (("tests",), None, "valid list"),
    (("tests",), "tests.csv", "valid list"),
    (("tests",), [GOOD_TEST] * 2000, "at most 12 items"),
    (("tests", 0), [], "valid dictionary"),
    (("tests", 0, "confining_pressure_mpa"), "five", "valid number"),
    (("tests", 0, "confining_pressure_mpa"), None, "valid number"),
    (("tests", 0, "confining_pressure_mpa"), -0.5, "greater than or equal to 0"),
    (("tests", 0, "confining_pressure_mpa"), 1e9, "less than or equal to 1000"),
    (("tests", 0, "confining_pressure_mpa"), [5], "valid number"),
    (("brazilian_tests",), [{"tensile_strength_mpa": 0}], "greater than 0"),
    (("brazilian_tests",), [{"tensile_strength_mpa": "five"}], "valid number"),
    (("brazilian_tests",), [{"tensile_strength_mpa": 5e6}], "less than or equal to 500"),
    (("brazilian_tests",), [{}], "Field required"),
    (("brazilian_tests",), [{"tensile_strength_mpa": 5, "force_kn": [1, 2]}], "together, or neither"),
    (("brazilian_tests",), [{"tensile_strength_mpa": 5, "force_kn": [1, 2], "platen_displacement_mm": [0, 0]}],
     "strictly increasing"),
    (("brazilian_tests",), [{"tensile_strength_mpa": 5}] * 13, "at most 12 items"),
    (("strength_tests",), [{"confining_pressure_mpa": 5, "peak_axial_stress_mpa": 4}], "σ1 at the peak exceeds σ3"),
    (("strength_tests",), [{"confining_pressure_mpa": 5, "peak_axial_stress_mpa": 1e6}], "less than or equal to"),
    (("strength_tests",), [{"confining_pressure_mpa": "5", "peak_axial_stress_mpa": "x"}], "valid number"),
    (("strength_tests",), [{"confining_pressure_mpa": 5}], "Field required"),
    (("strength_tests",), [{"confining_pressure_mpa": 0, "peak_axial_stress_mpa": 50}] * 51, "at most 50 items"),
    (("strength_tests",), {"confining_pressure_mpa": 0}, "valid list"),
    (("modulus_tests",), [{"confining_pressure_mpa": 0, "youngs_modulus_gpa": 0}], "greater than or equal to 0.01"),
    (("modulus_tests",), [{"confining_pressure_mpa": 0, "youngs_modulus_gpa": 62000}], "less than or equal to 1200"),
    (("modulus_tests",), [{"confining_pressure_mpa": 0, "youngs_modulus_gpa": 60, "poissons_ratio": 25}],
     "less than 0.5"),
    (("modulus_tests",), [{"confining_pressure_mpa": 0, "youngs_modulus_gpa": 60, "stress_range_mpa": [50, 5]}],
     "lower < upper"),
    (("modulus_tests",), [{"confining_pressure_mpa": 0, "youngs_modulus_gpa": 60, "stress_range_mpa": [5]}],
     "Field required"),  # at stress_range_mpa.1: the range's upper end
    (("modulus_tests",), [{"confining_pressure_mpa": 0, "youngs_modulus_gpa": 60, "shear_modulus_gpa": 20}],
     "Extra inputs"),
    (("objective",), {"test_weights": {"triaxial": 0}}, "every test present has weight 0"),
    (("objective",), {"test_weights": {"brazilian": -1}}, "greater than or equal to 0"),
    (("tests", 0, "axial_strain"), "0,0.001", "valid list"),
    (("tests", 0, "axial_strain"), [0.0] * N, "strictly increasing"),
    (("tests", 0, "axial_strain"), list(reversed(GOOD_TEST["axial_strain"])), "strictly increasing"),
    (("tests", 0, "axial_strain"), [i * 0.5 for i in range(N)], "magnitude above 1"),
    (("tests", 0, "axial_strain"), [i * 1e-5 for i in range(N - 1)] + [None], "valid number"),
    (("tests", 0, "axial_strain"), [i * 1e-5 for i in range(30_000)], "equal lengths"),
    (("tests", 0, "deviatoric_stress_mpa"), [1e12] * N, "at most 10000 MPa"),
    (("tests", 0, "deviatoric_stress_mpa"), [0.0] * N, "zero everywhere"),
    (("tests", 0, "deviatoric_stress_mpa"), ["1"] * (N - 1) + ["x"], "valid number"),
    (("tests", 0, "volumetric_strain"), [0.0] * N, "zero everywhere"),
    (("tests", 0, "volumetric_strain"), [3.0] * N, "magnitude above 1"),
    (("tests", 0, "volumetric_strain"), {"a": 1}, "valid list"),
    (("tests", 0, "volumetric_strain"), [[0.1]] * N, "valid number"),
    (("parameters",), [], "valid dictionary"),
    (("parameters",), {"em_gpa": [5, 120]}, "valid dictionary"),
    (("parameters",), {"em_gpa": {"lower": 5}}, "Field required"),
    (("parameters",), {"em_gpa": {"lower": "low", "upper": 1}}, "valid number"),
    (("parameters",), {"em_gpa": {"lower": 120, "upper": 5}}, "must be below upper"),
    (("parameters",), {"em_gpa": {"lower": -5, "upper": 5}}, "admissible range"),
    (("parameters",), {"em_gpa": {"lower": 5, "upper": 1e300}}, "admissible range"),
    (("parameters",), {"damping": {"lower": 0.1, "upper": 1.5}}, "admissible range"),
    (("parameters",), {"ks_kn": {"lower": 0.2, "upper": 0.8, "start": 0.9}}, "must lie within"),
    (("parameters",), {"em_gpa": {"lower": 5, "upper": 10, "step": 1}}, "Extra inputs"),
    (("parameters",), {"EM": {"lower": 5, "upper": 10}}, "unknown parameter"),
    (("parameters",), {"": {"lower": 5, "upper": 10}}, "unknown parameter"),
    (("parameters",), {"em_gpa" * 1000: {"lower": 5, "upper": 10}}, "unknown parameter"),
    (("fixed",), {"c_mpa": "forty"}, "valid number"),
    (("fixed",), {"gravity": 9.81}, "unknown parameter"),
    (("fixed",), {"t_mpa": -1}, "admissible range"),
    (("fixed",), [1, 2], "valid dictionary"),
    (("optimizer",), "fast", "valid dictionary"),
    (("optimizer", "visiting_q"), 3.5, "less than 3"),
    (("optimizer", "visiting_q"), 1.0, "greater than 1"),
    (("optimizer", "acceptance_q"), 2.0, "less than or equal to 1"),
    (("optimizer", "initial_temperature"), -10, "greater than 0.01"),
    (("optimizer", "max_chains"), 0, "greater than or equal to 1"),
    (("optimizer", "max_chains"), 1.5, "valid integer"),
    (("optimizer", "seed"), -1, "greater than or equal to 0"),
    (("optimizer", "seed"), "419303a", "valid integer"),
    (("optimizer", "target_r2"), -0.1, "greater than or equal to 0"),
    (("optimizer", "max_evaluations"), 10**9, "less than or equal to 100000"),
    (("optimizer", "local_search"), True, "Extra inputs"),
    (("sample",), "tiny", "valid dictionary"),
    (("sample",), {"preset": "tiny", "width_mm": 10}, "not both"),
    (("sample",), {"width_mm": 10}, "all required"),
    (("sample",), {"width_mm": 10, "height_mm": 20, "mean_radius_mm": 0.001}, "spheres"),
    (("sample",), {"width_mm": 1, "height_mm": 2, "mean_radius_mm": 0.8}, "at least 4 largest sphere radii"),
    (("sample",), {"width_mm": -10, "height_mm": 20, "mean_radius_mm": 0.8}, "greater than 0"),
    (("sample",), {"preset": "tiny", "radius_fuzz": 1.0}, "less than 1"),
    # A fuzz below what separates two radii in floating point (found by schemathesis: a division by zero).
    (("sample",), {"width_mm": 50, "height_mm": 100, "mean_radius_mm": 10, "radius_fuzz": 1e-308}, "spheres"),
    # An estimated sphere count that under- or overflowed a float answered 500 (schemathesis: 1e-300).
    (("sample",), {"width_mm": 10, "height_mm": 20, "mean_radius_mm": 1e-300}, "greater than or equal to 0.001"),
    (("name",), "x" * 10_000, "at most 200 characters"),
    (("name",), 42, "valid string"),
    (("priority",), "high", "Extra inputs"),
]
for name in ("axial_strain", "deviatoric_stress_mpa", "volumetric_strain"):
    for bad in (float("nan"), float("inf"), float("-inf")):
        for position in (0, N // 2, N - 1):
            values = list(GOOD_TEST[name])
            values[position] = bad
            FIELD_CASES.append((("tests", 0, name), values, "finite number"))
    FIELD_CASES.append((("tests", 0, name), GOOD_TEST[name][:9], "equal lengths"))
for bad in (float("nan"), float("inf"), float("-inf")):
    FIELD_CASES.append((("strength_tests",), [{"confining_pressure_mpa": 5, "peak_axial_stress_mpa": bad}],
                        "finite number"))
    FIELD_CASES.append((("modulus_tests",), [{"confining_pressure_mpa": 5, "youngs_modulus_gpa": 60,
                                              "stress_range_mpa": [1, bad]}], "finite number"))
for short in range(0, 10):
    FIELD_CASES.append((("tests", 0), {**{k: v[:short] for k, v in GOOD_TEST.items() if k != "confining_pressure_mpa"},
                                       "confining_pressure_mpa": 5.0}, f"at least 10 points, got {short}"))
FIELD_CASES.append((("tests",), [GOOD_TEST, GOOD_TEST], "tests 0 and 1 are the same specimen"))


def scaled(name, factor, test=GOOD_TEST):
    return [factor * v for v in test[name]]


PEAK = max(GOOD_TEST["deviatoric_stress_mpa"])
# Physics with a name: finite values no rock test gives, each refused with the likely mistake.
PHYSICS_CASES = [
    (("tests", 0, "axial_strain"), scaled("axial_strain", 100), "percent numbers given as fractions"),
    (("tests", 0, "volumetric_strain"), [0.95 * v / max(GOOD_TEST["volumetric_strain"])
                                         for v in GOOD_TEST["volumetric_strain"]], "volume changes by a few percent"),
    (("tests", 0), {**GOOD_TEST, "axial_strain": scaled("axial_strain", 1e-300),
                    "volumetric_strain": scaled("volumetric_strain", 1e-300)}, "never exceeds"),
    (("tests", 0, "volumetric_strain"), scaled("volumetric_strain", 1e-300), "zero in effect"),
    (("tests", 0, "volumetric_strain"), scaled("volumetric_strain", 100), "different units"),
    (("tests", 0), {**GOOD_TEST, **{k: scaled(k, -1) for k in ("axial_strain", "deviatoric_stress_mpa",
                                                                 "volumetric_strain")}}, "compression-negative"),
    (("tests", 0, "deviatoric_stress_mpa"), scaled("deviatoric_stress_mpa", -1), "compression-negative"),
    (("tests", 0, "deviatoric_stress_mpa"), sorted(GOOD_TEST["deviatoric_stress_mpa"], reverse=True),
     "no loading part"),
    (("tests", 0, "confining_pressure_mpa"), 1000.0, "is σ3 in kPa (1 MPa)?"),
    (("tests", 0), {**GOOD_TEST, "axial_strain": scaled("axial_strain", 0.01), "volumetric_strain":
                    scaled("volumetric_strain", 0.01), "deviatoric_stress_mpa": scaled("deviatoric_stress_mpa", 100)},
     "stiffer than diamond"),
    (("fixed",), {"em_gpa": 0}, "at or near zero"),
    (("fixed",), {"em_gpa": 1e-9}, "at or near zero"),
    (("parameters", "em_gpa"), {"lower": 0, "upper": 120}, "at or near zero"),
    (("parameters", "em_gpa"), {"lower": 38.9, "upper": 38.9 + 1e-13}, "too narrow to search"),
    (("parameters", "phi_b_deg"), {"lower": 30, "upper": 30 * (1 + 1e-9)}, "too narrow to search"),
    (("brazilian_tests",), [{"tensile_strength_mpa": 100.0}], "at or above the lowest triaxial peak σ1"),
    (("tests", 0, "confining_pressure_mpa"), 0.0, None),  # placeholder, replaced below
]
PHYSICS_CASES[-1] = (("brazilian_tests",), [{"tensile_strength_mpa": 2 * PEAK}], "at or above the lowest triaxial")
FIELD_CASES += PHYSICS_CASES


def csv_cases():
    text = good_csv()
    lines = text.splitlines()
    yield "empty file", b"", "empty"
    yield "only blank lines", b"\n\n\n", "empty"
    yield "header but no rows", (HEADER + "\n").encode(), "no data rows"
    yield "no header", "\n".join(lines[1:]).encode(), "no row of column names"
    yield "stress with no unit", text.replace("deviatoric_stress_mpa", "q").encode(), "'q' has no unit"
    yield "unknown stress unit", text.replace("deviatoric_stress_mpa", "q [bar]").encode(), "unknown stress unit"
    # Space-separated files are read (a .txt of aligned columns); names with spaces in them cannot be told apart.
    spaced = text.replace(",", " ").replace("axial_strain", "axial strain")
    yield "space delimited, names with spaces", spaced.encode(), "no row of column names"
    yield "pipe delimited", text.replace(",", "|").encode(), "no row of column names"
    yield "UTF-16 without its BOM, cut short", text.encode("utf-16-le")[:-1], "UTF-16 text without a byte-order mark"
    yield "latin-1 garbage in a number", (HEADER + "\n0,1,\xb5\n").encode("latin-1"), "'µ' is not a number"
    yield "binary garbage", bytes(range(256)) * 4, "not a text file"
    # A file without εv is a test of σd–εa alone (tests/service/test_sigma_d_only.py); a column of zeros is not one.
    zeros = [lines[0]] + [",".join(line.split(",")[:2] + ["0"]) for line in lines[1:]]
    yield "volumetric strain all zeros", "\n".join(zeros).encode(), "for a test without εv, omit volumetric_strain"
    yield "truncated row", "\n".join(lines[:20] + ["0.0021,3"]).encode(), "not a number"
    yield "text in a number", "\n".join(lines[:5] + ["0.0005,abc,0.0001"] + lines[6:]).encode(), "not a number"
    commas = [line.replace(".", ",") for line in lines[1:]]
    yield "comma decimal with commas", "\n".join([lines[0]] + commas).encode(), \
        "decimal commas in a comma-separated file"
    yield "nan in file", "\n".join(lines[:5] + ["0.0005,nan,0.0001"] + lines[6:]).encode(), "'nan' is not a number"
    yield "inf in file", "\n".join(lines[:5] + ["0.0005,inf,0.0001"] + lines[6:]).encode(), "'inf' is not a number"
    yield "duplicated strain", "\n".join(lines[:5] + [lines[4]] + lines[5:]).encode(), "strictly increasing"
    # A whole file in reverse order is read from the last row up; two rows swapped are not.
    yield "decreasing strain", "\n".join(lines[:5] + [lines[6], lines[5]] + lines[7:]).encode(), "strictly increasing"
    yield "percent strain", "\n".join([lines[0]] + [
        ",".join([str(float(a) * 1000), s, v]) for a, s, v in (line.split(",") for line in lines[1:])]).encode(), \
        "name the unit in the header: 'axial_strain [%]'"
    yield "stress in Pa", "\n".join([lines[0]] + [
        ",".join([a, str(float(s) * 1e6 + 1), v]) for a, s, v in (line.split(",") for line in lines[1:])]).encode(), \
        "at most 10000 MPa"
    yield "too few rows", "\n".join(lines[:6]).encode(), "at least 10 points"
    yield "over the size limit", (text + "9" * (6 * 1024 * 1024)).encode(), "larger than 5 MiB"


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    """One real API process for the whole corpus, so the last test sees what the corpus left."""
    directory = tmp_path_factory.mktemp("hostile")
    # The corpus sends hundreds of submissions with one key: the rate limits have their own test.
    environment = service_environment(directory, directory / "packings", **UNLIMITED_RATES)
    engine = create_database_engine(environment["DEMCAL_DATABASE_URL"])
    sessions = create_session_factory(engine)
    with sessions.begin() as session:
        key = create_key(session, "lab-a")
    port = free_port()
    api = start("demcal.service", environment, directory / "api.log", "--port", str(port))
    url = f"http://127.0.0.1:{port}"
    wait_until_healthy(url)
    with httpx.Client(base_url=url, headers={"X-API-Key": key}, timeout=60.0) as client:
        yield client, sessions, api.pid
    api.terminate()
    api.wait(timeout=30)
    engine.dispose()


@pytest.fixture
def client(live):
    return live[0]


@pytest.fixture
def sessions(live):
    return live[1]


def peak_memory_kib(pid: int) -> int:
    return next(int(line.split()[1]) for line in open(f"/proc/{pid}/status") if line.startswith("VmHWM"))


def count_calibrations(sessions) -> int:
    with sessions() as session:
        return session.scalar(select(func.count(Job.id)))


JSON_CASES = list(json_cases())
CSV_CASES = list(csv_cases())


@pytest.mark.parametrize("case, body", JSON_CASES, ids=[c for c, _ in JSON_CASES])
def test_malformed_bodies(client, sessions, case, body):
    response = client.post("/calibrations", content=body, headers={"content-type": "application/json"})
    assert 400 <= response.status_code < 500, (case, response.text[:500])
    assert response.json()["detail"]
    assert count_calibrations(sessions) == 0


@pytest.mark.parametrize("path, value, message", FIELD_CASES,
                         ids=[f"{'.'.join(map(str, p))[:40]}-{m[:30]}" for p, _, m in FIELD_CASES])
def test_invalid_fields(client, sessions, path, value, message):
    response = client.post("/calibrations", content=json.dumps(mutated(path, value)),
                           headers={"content-type": "application/json"})
    assert response.status_code == 422, response.text[:500]
    assert any(message in d["msg"] for d in response.json()["detail"]), response.json()["detail"][:3]
    assert count_calibrations(sessions) == 0


@pytest.mark.parametrize("case, content, message", CSV_CASES, ids=[c for c, _, _ in CSV_CASES])
def test_bad_csv_files(client, sessions, case, content, message):
    job = {k: v for k, v in GOOD_REQUEST.items() if k != "tests"}
    response = client.post("/calibrations", data={"job": json.dumps(job)},
                           files=[("tests", ("lab_5MPa.csv", content, "text/csv"))])
    assert response.status_code == 422, (case, response.text[:500])
    assert any(message in d["msg"] for d in response.json()["detail"]), (case, response.json())
    assert count_calibrations(sessions) == 0


def form(job=None, pressures=None, files=()):
    """Multipart parts: the job and σ3 as plain fields, the CSVs as files."""
    parts = [] if job is None else [("job", (None, job))]
    parts += [] if pressures is None else [("confining_pressures_mpa", (None, pressures))]
    return parts + [("tests", (name, content, "text/csv")) for name, content in files]


JOB = json.dumps({"parameters": GOOD_REQUEST["parameters"]})
ONE_FILE = [("a_5MPa.csv", good_csv().encode())]
MULTIPART_CASES = [
    ("no job part", form(files=ONE_FILE), "'job' part"),
    ("job is not JSON", form("{tests", files=ONE_FILE), "not valid JSON"),
    ("job is a list", form("[]", files=ONE_FILE), "must be a JSON object"),
    ("tests in the job too", form(json.dumps(GOOD_REQUEST), files=ONE_FILE), "tests come as CSV files"),
    ("no files", form(JOB), "at least one CSV"),
    ("pressure count mismatch", form(JOB, "1,5", [("a.csv", good_csv().encode())]), "2 pressures for 1 files"),
    ("pressure not a number", form(JOB, "five", [("a.csv", good_csv().encode())]), "numbers separated by commas"),
    ("no pressure anywhere", form(JOB, files=[("a.csv", good_csv().encode())]), "no confining pressure"),
    ("thousands of files", form(JOB, files=[(f"t_{i}MPa.csv", b"x") for i in range(2000)]), "Too many files"),
    ("a 5000-digit integer in the job", form('{"optimizer": {"seed": ' + "9" * 5000 + "}}", files=ONE_FILE),
     "not valid JSON"),
    ("100,000 brackets as the job", form("[" * 100_000, files=ONE_FILE), "nested too deeply"),
]


@pytest.mark.parametrize("value", ["9" * 5000, "²".encode(), "1" * 20, "-5", "1e3", "4.0"])
def test_a_bad_last_event_id_is_4xx_and_the_api_stays_up(client, value):
    response = client.get("/calibrations/1/events", headers={"Last-Event-ID": value})
    assert response.status_code == 422 and response.json()["detail"][0]["loc"] == ["header", "last-event-id"]
    assert client.get("/health").status_code == 200


def test_the_key_cookie_opens_no_post_from_another_site(client, sessions):
    key = client.headers["X-API-Key"]
    before = count_calibrations(sessions)
    response = httpx.post(f"{client.base_url}/calibrations", json=GOOD_REQUEST, cookies={"demcal_api_key": key},
                          headers={"Origin": "https://evil.example"})
    assert response.status_code == 401 and "GET requests only" in response.json()["detail"]
    assert count_calibrations(sessions) == before
    assert httpx.get(f"{client.base_url}/calibrations", cookies={"demcal_api_key": key}).status_code == 200


def test_the_page_is_served_with_security_headers(client):
    headers = client.get("/").headers
    assert "default-src 'self'" in headers["content-security-policy"] and "frame-ancestors 'none'" in \
        headers["content-security-policy"]
    assert headers["x-content-type-options"] == "nosniff" and headers["x-frame-options"] == "DENY"


@pytest.mark.parametrize("case, parts, message", MULTIPART_CASES, ids=[c[0] for c in MULTIPART_CASES])
def test_bad_multipart_forms(client, sessions, case, parts, message):
    response = client.post("/calibrations", files=parts)
    assert 400 <= response.status_code < 500, (case, response.text[:300])
    assert message in json.dumps(response.json()), (case, response.json())
    assert count_calibrations(sessions) == 0


@pytest.mark.parametrize("content_type", ["text/plain", "application/x-www-form-urlencoded", "application/xml"])
def test_other_media_types_are_415(client, sessions, content_type):
    response = client.post("/calibrations", content=json.dumps(GOOD_REQUEST), headers={"content-type": content_type})
    assert response.status_code == 415 and "application/json" in response.json()["detail"]
    assert count_calibrations(sessions) == 0


def test_a_body_over_the_size_limit_is_413(client, sessions):
    response = client.post("/calibrations", content=b" " * (33 * 1024 * 1024),
                           headers={"content-type": "application/json"})
    assert response.status_code == 413
    assert count_calibrations(sessions) == 0


@pytest.mark.parametrize("path", ["/calibrations", "/lab-files/preview"])
def test_a_chunked_body_over_the_size_limit_is_413_and_not_read_whole(live, path):
    client, sessions, api_pid = live

    def two_hundred_mebibytes():  # a generator: httpx sends it chunked, with no Content-Length
        for _ in range(200):
            yield b" " * (1024 * 1024)

    before = peak_memory_kib(api_pid)
    content_type = "application/json" if path == "/calibrations" else "multipart/form-data; boundary=x"
    response = client.post(path, content=two_hundred_mebibytes(), headers={"content-type": content_type})
    assert response.status_code == 413 and "larger than" in response.json()["detail"]
    # Read whole, 200 MiB would have raised the API's peak memory by at least as much.
    assert peak_memory_kib(api_pid) - before < 100 * 1024
    assert client.get("/health").status_code == 200
    assert count_calibrations(sessions) == 0


def _starting_high(test):
    """The curve from where σd first passes 60 % of its peak: its loading part cut off."""
    first = next(i for i, v in enumerate(test["deviatoric_stress_mpa"]) if v > 0.6 * PEAK)
    return {**test, **{k: v[first:] for k, v in test.items() if k != "confining_pressure_mpa"}}


UNCONFINED = {**GOOD_TEST, "confining_pressure_mpa": 0.0}


def _splitting_after_the_peak(test):
    """A specimen that splits after its peak: |εv| grows to 7 times εa (a tiny Yade UCS curve does)."""
    peak_index = max(range(len(test["deviatoric_stress_mpa"])), key=test["deviatoric_stress_mpa"].__getitem__)
    volumetric = [v if i <= peak_index else -7.0 * a * (i - peak_index) / (len(test["axial_strain"]) - peak_index)
                  for i, (v, a) in enumerate(zip(test["volumetric_strain"], test["axial_strain"], strict=True))]
    return {**test, "volumetric_strain": volumetric}


# Plausible enough to run but likely a mistake: queued, with a warning that names it.
WARNING_CASES = [
    ("percent below 10 given as fractions", {"tests": [{**GOOD_TEST, "axial_strain": scaled("axial_strain", 25)}]},
     "are these percent numbers given as fractions?"),
    ("σ3 in kPa beside σd in MPa", {"tests": [{**GOOD_TEST, "confining_pressure_mpa": 1.5 * PEAK}]},
     "is σ3 in kPa?"),
    ("εv dilation-positive", {"tests": [{**GOOD_TEST, "volumetric_strain": scaled("volumetric_strain", -1)}]},
     "is εv given dilation-positive?"),
    ("compaction above the axial strain", {"tests": [{**GOOD_TEST, "volumetric_strain":
                                                      scaled("volumetric_strain", 15)}]}, "negative Poisson's ratio"),
    ("dilation 7 times εa after the peak", {"tests": [_splitting_after_the_peak(UNCONFINED)]},
     "a specimen that splits can do that"),
    ("loading part missing", {"tests": [_starting_high(GOOD_TEST)]}, "the lab's loading part is missing"),
    ("stress in GPa", {"tests": [{**UNCONFINED, "deviatoric_stress_mpa": scaled("deviatoric_stress_mpa", 1e-3)}]},
     "is it in GPa?"),
    ("modulus below rocks'", {"tests": [{**UNCONFINED, "deviatoric_stress_mpa":
                                          scaled("deviatoric_stress_mpa", 1e-3)}]}, "outside rocks' 0.05–150 GPa"),
    ("σt a third of the UCS", {"tests": [UNCONFINED], "brazilian_tests": [{"tensile_strength_mpa": PEAK / 3}]},
     "UCS/σt = 3"),
    ("squat specimen", {"sample": {"width_mm": 20, "height_mm": 10, "mean_radius_mm": 0.8}}, "height/width = 0.5"),
]


@pytest.mark.parametrize("case, change, message", WARNING_CASES, ids=[c for c, _, _ in WARNING_CASES])
def test_suspect_physics_is_queued_with_a_warning_that_names_it(client, sessions, case, change, message):
    before = count_calibrations(sessions)
    response = client.post("/calibrations", json={**GOOD_REQUEST, **change})
    assert response.status_code == 202, (case, response.text[:500])
    warnings = client.get(response.json()["url"]).json()["warnings"]
    assert any(message in w for w in warnings), (case, warnings)
    assert client.post(f"{response.json()['url']}/cancel").status_code == 202  # the team's quota stays free
    assert count_calibrations(sessions) == before + 1


def test_a_tensile_strength_above_the_ucs_is_refused(client, sessions):
    before = count_calibrations(sessions)
    response = client.post("/calibrations", json={**GOOD_REQUEST, "tests": [UNCONFINED],
                                                  "brazilian_tests": [{"tensile_strength_mpa": 1.2 * PEAK}]})
    assert response.status_code == 422 and "at or above the UCS" in response.json()["detail"][0]["msg"]
    assert count_calibrations(sessions) == before


NOISE_FLOOR = "/calibrations/1/noise-floor"
# Bodies whose echo in a 422 is not JSON as it stands (JSON has no NaN; UTF-8 has no lone surrogate).
UNSENDABLE_ECHOES = [
    (NOISE_FLOOR, '{"repeats": NaN}'),
    (NOISE_FLOOR, '{"repeats": Infinity}'),
    (NOISE_FLOOR, '{"repeat_nudge_relative": -Infinity}'),
    (NOISE_FLOOR, '{"repeats": 1e999}'),  # beyond floating point: json.loads gives inf
    (NOISE_FLOOR, '{"\\ud800": 1}'),
    (NOISE_FLOOR, '{"repeats": "\\udfff"}'),
    (NOISE_FLOOR, '{"repeats": [NaN, "\\ud800", {"\\udc00": Infinity}]}'),
    ("/calibrations", json.dumps({**GOOD_REQUEST, "name": "\ud800"})),
    ("/calibrations", json.dumps({**GOOD_REQUEST, "fixed": {"\ud800": 1.0}})),
    ("/calibrations", json.dumps({**GOOD_REQUEST, "\udbff": float("nan")})),
    ("/sensitivities", json.dumps({"tests": [GOOD_TEST], "sweeps": {"\ud800": [1.0]}, "sample": {"preset": "tiny"}})),
]


@pytest.mark.parametrize("path, body", UNSENDABLE_ECHOES, ids=[f"{p}-{b[:40]}" for p, b in UNSENDABLE_ECHOES])
def test_an_error_answer_is_json_whatever_the_input_held(client, sessions, path, body):
    before = count_calibrations(sessions)
    response = client.post(path, content=body.encode("utf-8", "surrogatepass"),
                           headers={"content-type": "application/json"})
    assert response.status_code == 422, (body, response.text[:300])
    assert json.loads(response.content.decode("utf-8"))["detail"]  # strict UTF-8, and JSON without NaN
    assert "NaN" not in response.text and "Infinity" not in response.text
    assert count_calibrations(sessions) == before


def test_the_trailing_slash_redirect_trusts_no_host_header(client):
    response = client.get("/calibrations/?page=2", headers={"host": "evil.example"}, follow_redirects=False)
    assert response.status_code == 307 and response.headers["location"] == "/calibrations?page=2"
    assert client.get("/calibrations//", follow_redirects=False).headers["location"] == "/calibrations"
    assert client.get("/ui", headers={"host": "evil.example"}, follow_redirects=False).headers["location"] == "/ui/"
    assert client.get("/calibrations/", follow_redirects=True).status_code == 200  # followed, on this host
    assert client.get("/no-such-route/", follow_redirects=False).status_code == 404


def test_the_corpus_has_at_least_200_cases():
    size = len(JSON_CASES) + len(FIELD_CASES) + len(CSV_CASES) + len(MULTIPART_CASES) + 3 + 1 + 6 + 1 \
        + len(WARNING_CASES) + 1 + len(UNSENDABLE_ECHOES) + 1
    assert size >= 200, size


def test_the_service_is_still_up_and_accepts_a_good_job_after_the_corpus(client):
    assert client.get("/health").json()["status"] == "ok"
    assert client.post("/calibrations", json=GOOD_REQUEST).status_code == 202
