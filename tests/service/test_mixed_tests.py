"""A submission mixing triaxial, unconfined (σ3 = 0) and Brazilian tests, through the API and the worker (fake
simulator) to every view of its results."""

import csv
import io

import pytest

from tests.conftest import lab_test_json
from tests.fakes import FakeSimulator, analytic_tensile_strength
from tests.worker.test_runner import run_next, submit


@pytest.fixture
def mixed_request(valid_request):
    valid_request["tests"] = [lab_test_json(0.0), lab_test_json(5.0)]
    valid_request["parameters"] = {"em_gpa": {"lower": 5, "upper": 120}, "t_mpa": {"lower": 1, "upper": 13}}
    valid_request["brazilian_tests"] = [
        {"tensile_strength_mpa": 2.6},
        {"tensile_strength_mpa": 2.9, "platen_displacement_mm": [0.0, 0.01, 0.02], "force_kn": [0.0, 0.5, 0.2]},
    ]
    valid_request["objective"] = {"test_weights": {"brazilian": 1.0}}
    valid_request["optimizer"]["max_evaluations"] = 6
    return valid_request


def test_every_view_knows_each_test_type(client, sessions, mixed_request):
    calibration_id = submit(client, mixed_request)
    simulator = FakeSimulator()
    run_next(sessions, simulator)
    assert client.get(f"/calibrations/{calibration_id}").json()["status"] == "succeeded"

    evaluation = client.get(f"/calibrations/{calibration_id}/evaluations").json()["items"][0]
    assert [t["test_type"] for t in evaluation["tests"]] == ["ucs", "triaxial"]
    brazilian = evaluation["brazilian_tests"]
    strength = analytic_tensile_strength(evaluation["microparameters"])
    assert [t["lab_tensile_strength_mpa"] for t in brazilian] == [2.6, 2.9]
    assert brazilian[0]["simulated_tensile_strength_mpa"] == pytest.approx(strength)
    terms = [t["r2"] for t in evaluation["tests"]] + [t["r2"] for t in brazilian]
    # Weights: triaxial and UCS 1 (defaults), Brazilian 1 (asked).
    assert evaluation["r2"] == pytest.approx(sum(terms) / 4)
    assert brazilian[0]["r2"] == pytest.approx(((strength - 2.6) / 2.6) ** 2)

    best = client.get(f"/calibrations/{calibration_id}/best").json()
    assert [t["test_type"] for t in best["tests"]] == ["ucs", "triaxial"]
    assert best["brazilian_tests"][0]["experimental"] is None
    assert best["brazilian_tests"][1]["experimental"]["force_kn"] == [0.0, 0.5, 0.2]
    macro = best["macro_properties"]
    assert macro["experimental"]["tensile_strength_mpa"] == pytest.approx(2.75)
    assert macro["experimental"]["ucs_to_tensile_ratio"] == pytest.approx(macro["experimental"]["ucs_mpa"] / 2.75)
    assert {"ucs_test", "tensile_strength", "ucs_to_tensile_ratio"} <= set(macro["relative_difference"])

    rows = list(csv.DictReader(io.StringIO(client.get(f"/calibrations/{calibration_id}/evaluations.csv").text)))
    assert {"r2_ucs", "r2_sigma3_5mpa", "r2_brazilian_specimen1", "r2_brazilian_specimen2",
            "dem_tensile_strength_mpa"} <= set(rows[0])
    svg = client.get(f"/calibrations/{calibration_id}/plots/curves.svg").text
    assert "Brazilian test" in svg and "UCS" in svg


def test_brazilian_tests_cost_one_disc_per_replicate(client, mixed_request):
    mixed_request["sample"]["replicates"] = 3
    created = client.post("/calibrations", json=mixed_request).json()
    summary = client.get(created["url"]).json()
    assert summary["confining_pressures_mpa"] == [0.0, 5.0]
    stored = client.get(f"{created['url']}/export").json()["request"]
    assert stored["objective"]["test_weights"] == {"triaxial": 1.0, "ucs": 1.0, "brazilian": 1.0, "strength": 0.5,
                                                   "moduli": 0.5}
    assert len(stored["brazilian_tests"]) == 2
