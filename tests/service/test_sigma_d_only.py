"""Tests of σd–εa alone through the API: volumetric_strain may be absent or null, never half given; the
plausibility checks skip εv where there is none; a calibration of such tests is stored, run, served and exported
with its lab εv left empty."""

import copy
import csv
import io

import pytest

from demcal.service import plausibility
from demcal.service.schemas import CalibrationRequest, LabTestIn
from demcal.worker.requests import job_from_request
from tests.fakes import FakeSimulator
from tests.worker.test_runner import run_next, submit


def without_volumetric_strain(request, how="absent"):
    changed = copy.deepcopy(request)
    for test in changed["tests"]:
        if how == "absent":
            del test["volumetric_strain"]
        else:
            test["volumetric_strain"] = None
    return changed


@pytest.mark.parametrize("how", ["absent", "null"])
def test_tests_without_volumetric_strain_are_queued_and_stored_with_it_null(client, valid_request, how):
    response = client.post("/calibrations", json=without_volumetric_strain(valid_request, how))
    assert response.status_code == 202, response.text
    stored = client.get(f"{response.headers['location']}/export").json()["request"]
    assert [test["volumetric_strain"] for test in stored["tests"]] == [None, None]
    job = job_from_request(stored)
    assert [t.curves.volumetric_strain for t in job.problem.lab_tests] == [None, None]
    assert [t.curve_pairs for t in job.problem.lab_tests] == [1, 1]


def test_one_test_with_volumetric_strain_and_one_without_are_queued(client, valid_request):
    del valid_request["tests"][0]["volumetric_strain"]
    assert client.post("/calibrations", json=valid_request).status_code == 202


def volumetric_strain_of(request, index=1):
    return request["tests"][index]["volumetric_strain"]


@pytest.mark.parametrize("half_given, location, message", [
    (lambda v: [], ("volumetric_strain",), "omit volumetric_strain, or give it null"),
    (lambda v: v[:-3], ("volumetric_strain",), "must have equal lengths"),
    (lambda v: [None if i % 2 else x for i, x in enumerate(v)], ("volumetric_strain", 1), "valid number"),
    (lambda v: [0.0] * len(v), ("volumetric_strain",), "zero everywhere: for a test without εv, omit"),
])
def test_a_half_given_volumetric_strain_is_a_422_naming_it(client, valid_request, half_given, location, message):
    valid_request["tests"][1]["volumetric_strain"] = half_given(volumetric_strain_of(valid_request))
    response = client.post("/calibrations", json=valid_request)
    assert response.status_code == 422
    details = response.json()["detail"]
    named = [d for d in details if d["loc"][:3] == ["body", "tests", 1]]
    assert named, details
    assert any(message in d["msg"] for d in named), named
    if len(location) > 1:  # a null among the values: pydantic names the point
        assert any(tuple(d["loc"][3:]) == location for d in named), named
    assert client.get("/calibrations").json()["items"] == []


def test_a_snap_back_sent_as_json_is_refused_with_where_it_is(valid_request):
    test = valid_request["tests"][1]
    peak = test["deviatoric_stress_mpa"].index(max(test["deviatoric_stress_mpa"]))
    after, before = copy.deepcopy(test), copy.deepcopy(test)
    after["axial_strain"][peak + 2] = after["axial_strain"][peak]
    before["axial_strain"][3] = before["axial_strain"][1]
    with pytest.raises(ValueError, match="after the peak: a class II snap-back"):
        LabTestIn.model_validate(after)
    with pytest.raises(ValueError, match="before the peak"):
        LabTestIn.model_validate(before)


def test_plausibility_skips_the_volumetric_checks_without_volumetric_strain(valid_request):
    # εv in percent beside εa in fractions: refused with it, and nothing of it is read without it.
    test = valid_request["tests"][1]
    percent = {**test, "volumetric_strain": [100 * v for v in test["volumetric_strain"]]}
    with pytest.raises(ValueError, match="volumetric_strain reaches"):
        LabTestIn.model_validate(percent)
    alone = LabTestIn.model_validate({**test, "volumetric_strain": None})
    plausibility.check_compression_test(alone)
    assert plausibility.compression_warnings("t", alone) == []
    # A dilatant-from-the-start εv draws a warning with it; without εv, the same σd curve draws none.
    negated = LabTestIn.model_validate({**test, "volumetric_strain": [-v for v in test["volumetric_strain"]]})
    assert any("dilatant" in w for w in plausibility.compression_warnings("t", negated))


def test_a_curve_of_sigma1_from_zero_is_warned_about(valid_request):
    # As a digitised figure of σ1 from 0 reads once σd = σ1 − σ3: it starts at −σ3.
    test = valid_request["tests"][1]
    shifted = LabTestIn.model_validate({**test, "volumetric_strain": None,
                                        "deviatoric_stress_mpa": [s - 5.0 * (1 - min(1.0, 40 * a))
                                                                  for s, a in zip(test["deviatoric_stress_mpa"],
                                                                                  test["axial_strain"], strict=True)]})
    (warning,) = [w for w in plausibility.compression_warnings("t", shifted) if "−σ3" in w]
    assert warning.startswith("t: the curve starts at σd = -5 MPa, near −σ3")
    assert not any("−σ3" in w for w in plausibility.compression_warnings("t", LabTestIn.model_validate(test)))


def test_a_calibration_of_sigma_d_alone_runs_and_is_served_and_exported(client, sessions, valid_request):
    valid_request["optimizer"]["max_evaluations"] = 4
    request = without_volumetric_strain(valid_request)
    request["tests"][0]["volumetric_strain"] = valid_request["tests"][0]["volumetric_strain"]  # one with εv
    calibration_id = submit(client, request)
    run_next(sessions, FakeSimulator())
    evaluation = client.get(f"/calibrations/{calibration_id}/evaluations").json()["items"][0]
    assert [t["r2_volumetric_strain"] is None for t in evaluation["tests"]] == [False, True]
    best = client.get(f"/calibrations/{calibration_id}/best").json()
    assert [t["experimental"]["volumetric_strain"] is None for t in best["tests"]] == [False, True]
    assert all(t["simulated"]["volumetric_strain"] for t in best["tests"])
    lab_macro = best["macro_properties"]["experimental"]["tests"]
    assert lab_macro[1]["poissons_ratio"] is None and lab_macro[0]["poissons_ratio"] is not None
    rows = list(csv.DictReader(io.StringIO(client.get(f"/calibrations/{calibration_id}/best/curves.csv").text)))
    lab_at_5 = [r for r in rows if r["source"] == "lab" and r["confining_pressure_mpa"] == "5.0"]
    assert lab_at_5 and all(r["volumetric_strain"] == "" for r in lab_at_5)
    assert all(r["volumetric_strain"] != "" for r in rows if r["source"] == "dem")
    plot = client.get(f"/calibrations/{calibration_id}/plots/curves.svg")
    assert plot.status_code == 200 and "volumetric strain εv" in plot.text
    # Stored as the models read it: the worker's request model takes a null εv back.
    assert CalibrationRequest.model_validate(request).to_stored()["tests"][1]["volumetric_strain"] is None
