"""The whole path, real: API and worker processes, SQLite file, HTTP, Yade.

Tiny preset, one lab test (σ3 = 5 MPa) made by Yade with Table 3.2's
microparameters, Em and φb free, a handful of evaluations.
"""

from __future__ import annotations

import json
import signal
import time
from datetime import datetime
from pathlib import Path

import httpx
import numpy as np
import pytest

from devtools.processes import (
    create_api_key,
    free_port,
    service_environment,
    start,
    wait_until_healthy,
)
from tests.samples import PIPELINE_SAMPLE_REQUEST

pytestmark = pytest.mark.yade
EVALUATIONS = 4


@pytest.fixture
def running_service(tmp_path, packing_cache):
    environment = service_environment(tmp_path, packing_cache)
    api_key = create_api_key(environment, "e2e")
    port = free_port()
    api = start("demcal.service", environment, tmp_path / "api.log", "--port", str(port))
    worker = start("demcal.worker", environment, tmp_path / "worker.log")
    url = f"http://127.0.0.1:{port}"
    wait_until_healthy(url)
    yield url, api_key, tmp_path
    api.terminate()
    worker.terminate()
    # uvicorn shuts down gracefully, then re-raises SIGTERM; the worker exits 0.
    assert api.wait(timeout=30) in (0, -signal.SIGTERM)
    assert worker.wait(timeout=30) == 0


def wait_until_finished(client: httpx.Client, location: str, limit_s: float = 600.0) -> dict:
    """The calibration once it is no longer queued or running, within `limit_s`."""
    deadline = time.monotonic() + limit_s
    while (calibration := client.get(location).json())["status"] in ("queued", "running"):
        assert time.monotonic() < deadline, calibration
        time.sleep(1.0)
    return calibration


def test_a_calibration_runs_end_to_end_over_http(running_service, synthetic_lab_tests):
    url, api_key, tmp_path = running_service
    lab_test = synthetic_lab_tests[5.0]
    started = time.monotonic()
    assert httpx.get(f"{url}/calibrations").status_code == 401
    with httpx.Client(base_url=url, timeout=30.0, headers={"X-API-Key": api_key}) as client:
        response = client.post("/calibrations", json={
            "name": "end to end",
            "tests": [lab_test],
            "parameters": {"em_gpa": {"lower": 5, "upper": 120, "start": 38.9},
                           "phi_b_deg": {"lower": 10, "upper": 50, "start": 31.4}},
            "optimizer": {"max_evaluations": EVALUATIONS},
            "sample": PIPELINE_SAMPLE_REQUEST,
        })
        assert response.status_code == 202, response.text
        location = response.headers["location"]
        calibration = wait_until_finished(client, location)
        worker_log = (tmp_path / "worker.log").read_text()
        assert calibration["status"] == "succeeded", (calibration, worker_log[-3000:])
        assert calibration["evaluations_done"] == EVALUATIONS and calibration["failed_evaluations"] == 0

        evaluations = client.get(f"{location}/evaluations").json()["items"]
        assert [e["index"] for e in evaluations] == list(range(EVALUATIONS))
        assert evaluations[0]["parameters"] == {"em_gpa": 38.9, "phi_b_deg": 31.4}
        for evaluation in evaluations:
            assert evaluation["status"] == "succeeded" and evaluation["r2"] > 0.0
            (test,) = evaluation["tests"]
            diagnostics = test["diagnostics"]
            assert diagnostics["spheres"] > 100 and diagnostics["time_step_s"] > 0
            assert diagnostics["loading_iterations"] > 1000
            assert 0 < diagnostics["bonds_at_loading_start"] <= diagnostics["bonds_created"]

        accepted = client.get(f"{location}/accepted").json()
        assert accepted and accepted[0]["evaluation_index"] == 0
        by_index = {e["index"]: e for e in evaluations}
        for point in accepted:
            assert point["r2"] == by_index[point["evaluation_index"]]["r2"]

        best = client.get(f"{location}/best").json()
        assert best["r2"] == min(e["r2"] for e in evaluations) == calibration["best_r2"]
        (best_test,) = best["tests"]
        assert best_test["experimental"]["axial_strain"] == lab_test["axial_strain"]
        assert len(best_test["simulated"]["axial_strain"]) > 10
        assert best["macro_properties"]["simulated"]["tests"][0]["peak_deviatoric_stress_mpa"] > 0
    print(f"end-to-end calibration: {time.monotonic() - started:.1f} s for {EVALUATIONS} evaluations")


def test_independent_runs_and_a_sensitivity_job_end_to_end(running_service, synthetic_lab_tests):
    url, api_key, tmp_path = running_service
    lab_test = synthetic_lab_tests[1.0]
    with httpx.Client(base_url=url, timeout=30.0, headers={"X-API-Key": api_key}) as client:
        calibration = client.post("/calibrations", json={
            "tests": [lab_test],
            "parameters": {"em_gpa": {"lower": 5, "upper": 120}, "phi_b_deg": {"lower": 10, "upper": 50}},
            "optimizer": {"max_evaluations": 2, "independent_runs": 2, "random_starts": True},
            "sample": PIPELINE_SAMPLE_REQUEST,
        }).raise_for_status().headers["location"]
        sensitivity = client.post("/sensitivities", json={
            "tests": [lab_test], "sweeps": {"em_gpa": [28.0, 74.0]}, "repeats": 1, "sample": PIPELINE_SAMPLE_REQUEST,
        }).raise_for_status().headers["location"]
        deadline = time.monotonic() + 600
        while client.get(calibration).json()["status"] in ("queued", "running") or \
                client.get(sensitivity).json()["job"]["status"] in ("queued", "running"):
            assert time.monotonic() < deadline
            time.sleep(1.0)

        summary = client.get(calibration).json()
        assert summary["status"] == "succeeded", summary
        assert [r["evaluations_done"] for r in summary["runs"]] == [2, 2]
        assert set(summary["parameter_statistics"]) == {"em_gpa", "phi_b_deg"}

        result = client.get(sensitivity).json()
        assert result["job"]["status"] == "succeeded", result
        # The lab curves were made with Table 3.2, the base point: R2 is exactly 0 there.
        assert result["base_r2"] == 0.0
        assert [(row["parameter"], row["value"]) for row in result["table"]] == [("em_gpa", 28.0), ("em_gpa", 74.0)]
        assert all(row["r2"] > 0 for row in result["table"])
        assert result["determinism"]["runs"] == 2 and result["determinism"]["deterministic"] is True


def test_a_calibration_on_two_replicate_packings_against_a_held_out_specimen(running_service, synthetic_lab_tests):
    """The lab curve comes from packing 1; the model runs on packings 2 and 3, as a real specimen is never the
    model's packing."""
    url, api_key, tmp_path = running_service
    with httpx.Client(base_url=url, timeout=30.0, headers={"X-API-Key": api_key}) as client:
        location = client.post("/calibrations", json={
            "tests": [synthetic_lab_tests[5.0]],
            "parameters": {"em_gpa": {"lower": 5, "upper": 120, "start": 38.9},
                           "phi_b_deg": {"lower": 10, "upper": 50, "start": 31.4}},
            "optimizer": {"max_evaluations": 3},
            "sample": {**PIPELINE_SAMPLE_REQUEST, "packing_seed": 2, "replicates": 2},
            "uncertainty": {"method": "noise likelihood"},
        }).raise_for_status().headers["location"]
        calibration = wait_until_finished(client, location)
        assert calibration["status"] == "succeeded", (calibration, (tmp_path / "worker.log").read_text()[-3000:])

        for evaluation in client.get(f"{location}/evaluations").json()["items"]:
            (test,) = evaluation["tests"]
            assert [r["replicate"] for r in test["replicates"]] == [0, 1]
            for replicate in test["replicates"]:
                diagnostics = replicate["diagnostics"]
                assert 0 < diagnostics["bonds_at_loading_start"] <= diagnostics["bonds_created"]
                assert diagnostics["time_step_s"] > 0 and diagnostics["loading_iterations"] > 1000
            # Two packings, two samples: their bonds and their R2 differ.
            assert test["replicates"][0]["diagnostics"]["bonds_created"] != \
                test["replicates"][1]["diagnostics"]["bonds_created"]
            assert evaluation["replicate_noise"] > 0 and evaluation["r2"] > 0

        best = client.get(f"{location}/best").json()
        (best_test,) = best["tests"]
        mean = best_test["simulated"]
        replicates = [np.interp(mean["axial_strain"], r["axial_strain"], r["deviatoric_stress_mpa"])
                      for r in best_test["replicates"]]
        assert np.all(np.min(replicates, axis=0) - 1e-9 <= mean["deviatoric_stress_mpa"])
        assert np.all(mean["deviatoric_stress_mpa"] <= np.max(replicates, axis=0) + 1e-9)
        assert not np.allclose(replicates[0], replicates[1])
        uncertainty = calibration["uncertainty"]
        assert uncertainty["reason"] is None and uncertainty["expected_floor"] > 0
        assert set(uncertainty["intervals"]) == {"em_gpa", "phi_b_deg"}
        assert calibration["best_evaluation_index"] in uncertainty["indistinguishable"]


def test_a_tpe_calibration_end_to_end(running_service, synthetic_lab_tests):
    url, api_key, tmp_path = running_service
    with httpx.Client(base_url=url, timeout=30.0, headers={"X-API-Key": api_key}) as client:
        location = client.post("/calibrations", json={
            "tests": [synthetic_lab_tests[5.0]],
            "parameters": {"em_gpa": {"lower": 5, "upper": 120, "start": 38.9},
                           "phi_b_deg": {"lower": 10, "upper": 50, "start": 31.4}},
            "optimizer": {"method": "tpe", "max_evaluations": 3},
            "sample": PIPELINE_SAMPLE_REQUEST,
        }).raise_for_status().headers["location"]
        calibration = wait_until_finished(client, location)
        assert calibration["status"] == "succeeded", (calibration, (tmp_path / "worker.log").read_text()[-3000:])
        evaluations = client.get(f"{location}/evaluations").json()["items"]
        assert [e["optimizer_fields"]["trial"] for e in evaluations] == [0, 1, 2]
        assert evaluations[0]["parameters"] == {"em_gpa": 38.9, "phi_b_deg": 31.4}
        assert all(e["r2"] > 0 and e["tests"][0]["diagnostics"]["bonds_at_loading_start"] > 0 for e in evaluations)
        assert client.get(f"{location}/best").json()["r2"] == min(e["r2"] for e in evaluations)


def test_a_calibration_over_unconfined_triaxial_and_brazilian_tests_end_to_end(running_service, synthetic_lab_tests):
    url, api_key, tmp_path = running_service
    with httpx.Client(base_url=url, timeout=30.0, headers={"X-API-Key": api_key}) as client:
        location = client.post("/calibrations", json={
            "tests": [synthetic_lab_tests[0.0], synthetic_lab_tests[5.0]],
            "brazilian_tests": [{"tensile_strength_mpa": 5.8}],
            "parameters": {"t_mpa": {"lower": 1, "upper": 13, "start": 9.0},
                           "em_gpa": {"lower": 5, "upper": 120, "start": 38.9}},
            "optimizer": {"max_evaluations": 2},
            "sample": PIPELINE_SAMPLE_REQUEST,
        }).raise_for_status().headers["location"]
        calibration = wait_until_finished(client, location)
        assert calibration["status"] == "succeeded", (calibration, (tmp_path / "worker.log").read_text()[-3000:])
        evaluations = client.get(f"{location}/evaluations").json()["items"]
        for evaluation in evaluations:
            ucs, triaxial = evaluation["tests"]
            (brazilian,) = evaluation["brazilian_tests"]
            assert (ucs["test_type"], triaxial["test_type"]) == ("ucs", "triaxial")
            assert ucs["diagnostics"]["confinement_iterations"] == 0
            disc = brazilian["diagnostics"]
            assert disc["stop_reason"] == "post_peak_drop" and 0 < disc["bonds_at_end"] < disc["bonds_created"]
            simulated = brazilian["simulated_tensile_strength_mpa"]
            assert brazilian["r2"] == pytest.approx(((simulated - 5.8) / 5.8) ** 2)
            assert evaluation["r2"] == pytest.approx((ucs["r2"] + triaxial["r2"] + 0.5 * brazilian["r2"]) / 2.5)
        # t moved from 9 MPa: the disc's strength follows it.
        first, second = (e["brazilian_tests"][0]["simulated_tensile_strength_mpa"] for e in evaluations)
        t_first, t_second = (e["parameters"]["t_mpa"] for e in evaluations)
        assert (second - first) * (t_second - t_first) > 0
        best = client.get(f"{location}/best").json()
        simulated_macro = best["macro_properties"]["simulated"]
        assert simulated_macro["ucs_mpa"] > 0 and simulated_macro["tensile_strength_mpa"] > 0
        assert simulated_macro["ucs_to_tensile_ratio"] == pytest.approx(
            simulated_macro["ucs_mpa"] / simulated_macro["tensile_strength_mpa"])


def run_batch_calibration(url: str, api_key: str, lab_test: dict, log: Path) -> list[dict]:
    """A bayesian calibration with q = 2 over HTTP; its evaluations, once it has succeeded."""
    with httpx.Client(base_url=url, timeout=30.0, headers={"X-API-Key": api_key}) as client:
        location = client.post("/calibrations", json={
            "tests": [lab_test],
            "parameters": {"em_gpa": {"lower": 5, "upper": 120, "start": 38.9},
                           "phi_b_deg": {"lower": 10, "upper": 50, "start": 31.4}},
            # scatter_points 0: each round's two points on one packing each, so that they take alike and the
            # test can see them run at once (the scatter points are tested on the fake, tests/demcal/test_bayes.py).
            "optimizer": {"method": "bayesian", "batch_size": 2, "max_evaluations": 4, "scatter_points": 0},
            "sample": PIPELINE_SAMPLE_REQUEST,
        }).raise_for_status().headers["location"]
        calibration = wait_until_finished(client, location)
        assert calibration["status"] == "succeeded", (calibration, log.read_text()[-3000:])
        assert calibration["runs"][0]["method_settings"]["batch_size"] == 2
        evaluations = client.get(f"{location}/evaluations").json()["items"]
    assert sorted(e["optimizer_fields"]["round"] for e in evaluations) == [0, 0, 1, 1]
    assert {"em_gpa": 38.9, "phi_b_deg": 31.4} in [e["parameters"] for e in evaluations]
    for round_index in (0, 1):
        first, second = (e for e in evaluations if e["optimizer_fields"]["round"] == round_index)
        # Simulated at once: the two finished within a fraction of one simulation of each other.
        finished = [datetime.fromisoformat(e["created_at"]).timestamp() for e in (first, second)]
        assert abs(finished[0] - finished[1]) < 0.5 * min(first["duration_s"], second["duration_s"])
        assert all(e["r2"] > 0 and e["tests"][0]["diagnostics"]["bonds_at_loading_start"] > 0
                   for e in (first, second))
    return evaluations


def test_a_bayesian_calibration_simulates_each_round_at_once_end_to_end(running_service, synthetic_lab_tests):
    url, api_key, tmp_path = running_service
    run_batch_calibration(url, api_key, synthetic_lab_tests[5.0], tmp_path / "worker.log")


GRANITE = Path(__file__).resolve().parent.parent / "docs" / "examples" / "lac_du_bonnet_granite"


def test_a_granite_file_of_sigma_d_alone_and_its_strength_and_modulus_are_calibrated_end_to_end(running_service):
    # One σ3 of real rock without εv, uploaded as it comes, with its peak strength and a modulus as value tests at
    # the same σ3 (no simulation more); about 164 spheres, two evaluations of one round.
    url, api_key, tmp_path = running_service
    started = time.monotonic()
    peak_sigma1_mpa = max(float(line.split()[1]) for line in (GRANITE / "p_10.txt").read_text().splitlines()
                          if line.strip())
    job = {"name": "granite σd–εa", "parameters": {"em_gpa": {"lower": 40, "upper": 120},
                                                    "phi_b_deg": {"lower": 10, "upper": 50}},
           "strength_tests": [{"confining_pressure_mpa": 10, "peak_axial_stress_mpa": peak_sigma1_mpa}],
           "modulus_tests": [{"confining_pressure_mpa": 10, "youngs_modulus_gpa": 65.0}],
           "optimizer": {"method": "bayesian", "max_evaluations": 2, "batch_size": 2},
           "sample": {"width_mm": 7, "height_mm": 14, "mean_radius_mm": 0.8}}
    with httpx.Client(base_url=url, timeout=30.0, headers={"X-API-Key": api_key}) as client:
        response = client.post("/calibrations", files=[("tests", ("p_10.txt", (GRANITE / "p_10.txt").read_bytes()))],
                               data={"job": json.dumps(job), "columns": "axial_strain[%],axial_stress[MPa]",
                                     "confining_pressures_mpa": "10"})
        assert response.status_code == 202, response.text
        location = response.headers["location"]
        calibration = wait_until_finished(client, location)
        assert calibration["status"] == "succeeded", (calibration, (tmp_path / "worker.log").read_text()[-3000:])
        assert calibration["evaluations_done"] == 2 and calibration["failed_evaluations"] == 0
        assert any("p_10.txt: dropped 31 points after the peak" in w for w in calibration["warnings"])
        for evaluation in client.get(f"{location}/evaluations").json()["items"]:
            (test,) = evaluation["tests"]
            assert test["r2_volumetric_strain"] is None and test["r2"] == test["r2_deviatoric_stress"] > 0
            assert [v["test_type"] for v in evaluation["value_tests"]] == ["strength", "moduli"]
            assert all(v["r2"] > 0 and v["status"] == "succeeded" for v in evaluation["value_tests"])
        best = client.get(f"{location}/best").json()
        (best_test,) = best["tests"]
        assert best_test["experimental"]["volumetric_strain"] is None
        assert len(best_test["simulated"]["volumetric_strain"]) == len(best_test["simulated"]["axial_strain"]) > 10
        # The strength is read off the very simulations the curve was scored against: the mean of their peaks
        # (the design's first points run on several packings).
        strength, modulus = best["value_tests"]
        assert strength["lab_values"]["peak_deviatoric_stress_mpa"] == pytest.approx(peak_sigma1_mpa - 10)
        runs = best_test["replicates"] or [best_test["simulated"]]
        assert strength["simulated_values"]["peak_deviatoric_stress_mpa"] == pytest.approx(
            np.mean([max(run["deviatoric_stress_mpa"]) for run in runs]))
        assert modulus["simulated_values"]["youngs_modulus_gpa"] > 0
    print(f"granite end to end: {time.monotonic() - started:.1f} s for 2 evaluations")
