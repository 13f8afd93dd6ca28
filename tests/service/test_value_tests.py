"""Peak strengths and elastic moduli through the API and the worker (fake simulator): refused with the likely
mistake, stored, scored, served in the evaluations, /best, the export and the CSV."""

import csv
import io

import numpy as np
import pytest

from demcal.parameters import complete_microparameters
from tests.conftest import lab_test_json
from tests.fakes import FakeSimulator, analytic_curves
from tests.worker.test_runner import run_next, submit

TRUTH = complete_microparameters({})


def truth_peak_axial(pressure: float) -> float:
    return pressure + float(np.max(analytic_curves(TRUTH, pressure).deviatoric_stress_mpa))


@pytest.fixture
def value_request(valid_request):
    valid_request["tests"] = [lab_test_json(5.0)]
    valid_request["strength_tests"] = [{"confining_pressure_mpa": p, "peak_axial_stress_mpa": truth_peak_axial(p)}
                                       for p in (0.0, 10.0)]
    valid_request["modulus_tests"] = [{"confining_pressure_mpa": 5.0, "youngs_modulus_gpa": 20.0,
                                       "poissons_ratio": 0.2, "stress_range_mpa": [2.0, 8.0]}]
    valid_request["optimizer"]["max_evaluations"] = 4
    return valid_request


def test_strengths_and_moduli_are_stored_scored_and_served(client, sessions, value_request):
    calibration_id = submit(client, value_request)
    simulator = FakeSimulator()
    run_next(sessions, simulator)
    assert client.get(f"/calibrations/{calibration_id}").json()["status"] == "succeeded"
    assert simulator.pressures[0] == [5.0, 0.0, 10.0]  # the curve's σ3 serves the moduli too

    stored = client.get(f"/calibrations/{calibration_id}/export").json()["request"]
    assert [t["test_type"] for t in stored["value_tests"]] == ["strength", "strength", "moduli"]
    assert stored["objective"]["test_weights"]["strength"] == 0.5

    evaluation = client.get(f"/calibrations/{calibration_id}/evaluations").json()["items"][0]
    values = evaluation["value_tests"]
    assert [(v["test_type"], v["confining_pressure_mpa"]) for v in values] == [
        ("strength", 0.0), ("strength", 10.0), ("moduli", 5.0)]
    peak = float(np.max(analytic_curves(evaluation["microparameters"], 10.0).deviatoric_stress_mpa))
    lab_peak = truth_peak_axial(10.0) - 10.0
    assert values[1]["lab_values"] == {"peak_deviatoric_stress_mpa": pytest.approx(lab_peak)}
    assert values[1]["r2"] == pytest.approx(((peak - lab_peak) / lab_peak) ** 2)
    assert set(values[2]["simulated_values"]) == {"youngs_modulus_gpa", "poissons_ratio"}
    # Weights: the curve test 1; each strength 0.5; the moduli test 0.5 per value (two).
    terms = [evaluation["tests"][0]["r2"], *(v["r2"] for v in values)]
    assert evaluation["r2"] == pytest.approx(np.dot(terms, [1.0, 0.5, 0.5, 1.0]) / 3.0)

    best = client.get(f"/calibrations/{calibration_id}/best").json()
    assert [v["test_type"] for v in best["value_tests"]] == ["strength", "strength", "moduli"]
    assert best["value_tests"][2]["lab_test"]["stress_range_mpa"] == [2.0, 8.0]

    rows = list(csv.DictReader(io.StringIO(client.get(f"/calibrations/{calibration_id}/evaluations.csv").text)))
    assert {"r2_strength_sigma3_0mpa", "dem_peak_deviatoric_stress_mpa_sigma3_10mpa", "r2_moduli_sigma3_5mpa",
            "dem_youngs_modulus_gpa_sigma3_5mpa", "dem_poissons_ratio_sigma3_5mpa"} <= set(rows[0])
    assert float(rows[0]["r2_strength_sigma3_10mpa"]) == pytest.approx(values[1]["r2"])


def test_strengths_alone_are_a_calibration(client, sessions, value_request):
    value_request["tests"] = []
    value_request["modulus_tests"] = []
    calibration_id = submit(client, value_request)
    run_next(sessions, FakeSimulator())
    summary = client.get(f"/calibrations/{calibration_id}").json()
    assert summary["status"] == "succeeded"
    best = client.get(f"/calibrations/{calibration_id}/best").json()
    assert best["tests"] == [] and len(best["value_tests"]) == 2
    # The strengths alone give both sides' envelope and UCS.
    macro = best["macro_properties"]
    assert macro["experimental"]["ucs_mpa"] == pytest.approx(truth_peak_axial(0.0))
    assert macro["experimental"]["mohr_coulomb"]["friction_angle_deg"] > 0
    assert macro["simulated"]["ucs_mpa"] == pytest.approx(
        best["value_tests"][0]["simulated_values"]["peak_deviatoric_stress_mpa"])
    assert macro["relative_difference"]["friction_angle"] is not None


@pytest.mark.parametrize(("change", "field", "words"), [
    (lambda r: r.update(tests=[], strength_tests=[], modulus_tests=[]), "body", "nothing to calibrate against"),
    (lambda r: r["strength_tests"].append({"confining_pressure_mpa": 20.0, "peak_axial_stress_mpa": 15.0}),
     "strength_tests", "σ1 at the peak exceeds σ3"),
    (lambda r: r["modulus_tests"][0].update(youngs_modulus_gpa=60000.0), "youngs_modulus_gpa", "1200"),
    (lambda r: r["modulus_tests"][0].update(poissons_ratio=0.6), "poissons_ratio", "0.5"),
    (lambda r: r["modulus_tests"][0].update(stress_range_mpa=[8.0, 2.0]), "modulus_tests", "lower < upper"),
    (lambda r: r.update(objective={"test_weights": {"triaxial": 0, "strength": 0, "moduli": 0}}), "body",
     "weight 0"),
])
def test_value_tests_that_cannot_be_a_rocks_are_refused_by_name(client, value_request, change, field, words):
    change(value_request)
    before = client.get("/calibrations").json()["total"]
    response = client.post("/calibrations", json=value_request)
    assert response.status_code == 422
    text = str(response.json()["detail"])
    assert field in text and words in text
    assert client.get("/calibrations").json()["total"] == before


def test_a_falling_envelope_and_an_odd_modulus_are_queued_with_a_warning(client, value_request):
    value_request["strength_tests"] = [{"confining_pressure_mpa": 0.0, "peak_axial_stress_mpa": 200.0},
                                       {"confining_pressure_mpa": 20.0, "peak_axial_stress_mpa": 150.0}]
    value_request["modulus_tests"][0]["youngs_modulus_gpa"] = 400.0
    created = client.post("/calibrations", json=value_request)
    assert created.status_code == 202
    warnings = " ".join(client.get(created.json()["url"]).json()["warnings"])
    assert "strength grows with confinement" in warnings and "E = 400 GPa" in warnings


def test_a_bayesian_calibration_of_values_alone_gives_a_posterior_over_their_features(client, sessions,
                                                                                       value_request):
    value_request["tests"] = []
    value_request["modulus_tests"][0]["stress_range_mpa"] = None
    value_request["parameters"] = {"em_gpa": {"lower": 20, "upper": 80}}
    value_request["optimizer"] = {"method": "bayesian", "max_evaluations": 12, "batch_size": 3, "seed": 5}
    calibration_id = submit(client, value_request)
    run_next(sessions, FakeSimulator())
    summary = client.get(f"/calibrations/{calibration_id}").json()
    assert summary["status"] == "succeeded", summary["status_reason"]
    posterior = summary["uncertainty"]["posterior"]
    assert {band["name"] for band in posterior["bands"]} >= {
        "σ3 = 0 MPa: peak_deviatoric_stress_mpa", "σ3 = 10 MPa: peak_deviatoric_stress_mpa",
        "σ3 = 5 MPa: tangent_modulus_gpa", "σ3 = 5 MPa: poissons_ratio at 40–60 % of the peak"}
    interval = posterior["intervals"]["em_gpa"]["90"]
    assert interval["lower"] <= TRUTH["em_gpa"] <= interval["upper"]
