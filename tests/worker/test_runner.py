import signal
import threading
import time

import pytest
from sqlalchemy import select

from demcal.calibration import SimulationOutcome
from demcal.executor import SimulationProgress, packing_indices
from demcal.parameters import complete_microparameters
from demcal.presets import SAMPLE_PRESETS
from demcal.scatter_prior import scatter_prior_for
from demcal.storage.models import AcceptedPoint, Evaluation, Job
from demcal.storage.queue import claim_next
from demcal.worker.__main__ import stopping_on_signal
from demcal.worker.runner import CANCEL_POLL_S, WorkerShutdown, run_job
from tests.conftest import lab_test_json
from tests.fakes import FakeSimulator


def submit(client, request):
    response = client.post("/calibrations", json=request)
    assert response.status_code == 202
    return response.json()["id"]


def run_next(sessions, simulator, worker_id="w1", shutdown=None):
    calibration_id = claim_next(sessions, worker_id, 60)
    status = run_job(sessions, calibration_id, worker_id, lambda sample, loading: simulator, 60,
                             shutdown or threading.Event())
    return calibration_id, status


def test_every_evaluation_and_accepted_point_is_stored_and_served(client, sessions, valid_request):
    valid_request["optimizer"]["max_evaluations"] = 12
    calibration_id = submit(client, valid_request)
    simulator = FakeSimulator()
    _, status = run_next(sessions, simulator)
    assert status == "succeeded"
    summary = client.get(f"/calibrations/{calibration_id}").json()
    assert summary["status_reason"] == "evaluation limit reached"
    assert summary["evaluations_done"] == 12 == len(simulator.calls)
    assert summary["estimated_time_left_s"] == 0.0 and summary["evaluations_per_hour"] > 0
    evaluations = client.get(f"/calibrations/{calibration_id}/evaluations", params={"limit": 5}).json()
    assert [e["index"] for e in evaluations["items"]] == [0, 1, 2, 3, 4] and evaluations["next_after"] == 4
    rest = client.get(f"/calibrations/{calibration_id}/evaluations", params={"after": 4}).json()
    assert [e["index"] for e in rest["items"]] == list(range(5, 12)) and rest["next_after"] is None
    first = evaluations["items"][0]
    assert first["parameters"] == {"em_gpa": 38.9, "phi_b_deg": 30.0}
    assert [t["confining_pressure_mpa"] for t in first["tests"]] == [1.0, 5.0]
    assert all(t["r2"] is not None and t["r2_deviatoric_stress"] is not None for t in first["tests"])
    accepted = client.get(f"/calibrations/{calibration_id}/accepted").json()
    assert accepted[0]["evaluation_index"] == 0 and [a["index"] for a in accepted] == list(range(len(accepted)))
    best = client.get(f"/calibrations/{calibration_id}/best").json()
    every = evaluations["items"] + rest["items"]
    assert best["r2"] == min(e["r2"] for e in every if e["r2"] is not None) == summary["best_r2"]
    # GSA's certain rejections are stopped early: stored with their bound, counted, and never the best.
    stopped = [e for e in every if e["status"] == "stopped_early"]
    assert stopped and summary["stopped_early_evaluations"] == len(stopped)
    assert all(e["r2"] is None and e["r2_lower_bound"] > best["r2"] for e in stopped)
    assert summary["simulation_cpu_seconds"] == sum(e["cpu_seconds"] for e in every) > 0
    assert len(best["tests"]) == 2 and len(best["tests"][0]["simulated"]["axial_strain"]) == 60
    macro = best["macro_properties"]
    assert macro["experimental"]["youngs_modulus_gpa"] > 0 and macro["simulated"]["youngs_modulus_gpa"] > 0
    assert set(macro["relative_difference"]) >= {"youngs_modulus", "poissons_ratio", "peak_deviatoric_stress_1mpa"}


def test_failures_are_recorded_with_reason_and_end_the_calibration(client, sessions, valid_request):
    valid_request["optimizer"]["max_evaluations"] = 50
    calibration_id = submit(client, valid_request)
    _, status = run_next(sessions, FakeSimulator(lambda m: "simulation timed out after 5 s"))
    assert status == "failed"
    summary = client.get(f"/calibrations/{calibration_id}").json()
    assert summary["status_reason"] == "5 evaluations failed in a row" and summary["failed_evaluations"] == 5
    evaluation = client.get(f"/calibrations/{calibration_id}/evaluations").json()["items"][0]
    assert evaluation["status"] == "failed" and evaluation["r2"] is None
    assert "timed out" in evaluation["failure_reason"] and evaluation["tests"][0]["log_tail"] == "log"
    assert client.get(f"/calibrations/{calibration_id}/best").status_code == 404


def test_cancel_while_running_stops_after_the_current_evaluation(client, sessions, valid_request):
    valid_request["optimizer"]["max_evaluations"] = 100
    calibration_id = submit(client, valid_request)
    simulator = FakeSimulator()

    def cancel_on_third_call(microparameters):
        if len(simulator.calls) == 3:
            assert client.post(f"/calibrations/{calibration_id}/cancel").status_code == 202
        return None

    simulator.fail_when = cancel_on_third_call
    _, status = run_next(sessions, simulator)
    assert status == "cancelled" and len(simulator.calls) == 3
    assert client.get(f"/calibrations/{calibration_id}").json()["evaluations_done"] == 3


class SimulatorThatRunsUntilKilled:
    """Each call blocks as a long Yade run would, until `terminate_all` kills it."""

    max_parallel_simulations = 1

    def __init__(self):
        self.started, self.killed = threading.Event(), threading.Event()

    def __call__(self, microparameters, pressures, replicates=1, simulations=(), stop_early=None):
        self.started.set()
        assert self.killed.wait(60), "the simulation was never killed"
        return [SimulationOutcome(p, None, {}, "Yade was killed (signal 9)", replicate=r)
                for p in pressures for r in packing_indices(replicates)]

    def terminate_all(self):
        self.killed.set()


@pytest.mark.parametrize("kind", ["calibration", "bayesian round", "sensitivity"])
def test_cancel_reaches_the_simulation_in_flight(client, sessions, valid_request, kind):
    if kind == "calibration":
        job_id = submit(client, valid_request)
    elif kind == "bayesian round":  # a round of 2 points simulated at once: cancel reaches both
        job_id = submit(client, {**valid_request, "optimizer": {"method": "bayesian", "batch_size": 2,
                                                                "max_evaluations": 4}})
    else:
        response = client.post("/sensitivities", json={
            "tests": valid_request["tests"], "sample": valid_request["sample"], "base": {},
            "sweeps": {"em_gpa": [30.0, 40.0]}})
        assert response.status_code == 202, response.text
        job_id = response.json()["id"]
    simulator = SimulatorThatRunsUntilKilled()
    result = {}
    worker = threading.Thread(target=lambda: result.update(status=run_next(sessions, simulator)[1]))
    worker.start()
    assert simulator.started.wait(30)
    cancel_sent = time.monotonic()
    assert client.post(f"/{'sensitivities' if kind == 'sensitivity' else 'calibrations'}/{job_id}/cancel"
                       ).status_code == 202
    worker.join(30)
    assert not worker.is_alive() and simulator.killed.is_set()
    assert time.monotonic() - cancel_sent < CANCEL_POLL_S + 5
    assert result["status"] == "cancelled"
    summary = client.get(f"/sensitivities/{job_id}").json()["job"] if kind == "sensitivity" else \
        client.get(f"/calibrations/{job_id}").json()
    # The killed evaluation is not a result: nothing is stored for it.
    assert summary["status"] == "cancelled" and summary["evaluations_done"] == 0


def test_the_workers_shutdown_kills_the_simulation_in_flight_and_gives_the_job_back(client, sessions, valid_request):
    job_id = submit(client, valid_request)
    simulator, shutdown, result = SimulatorThatRunsUntilKilled(), WorkerShutdown(), {}
    worker = threading.Thread(target=lambda: result.update(status=run_next(sessions, simulator, "w1", shutdown)[1]))
    worker.start()
    assert simulator.started.wait(30)
    shutdown.set()  # what the worker's SIGTERM handler does, and all it does
    worker.join(10)
    assert not worker.is_alive() and simulator.killed.is_set() and result["status"] == "running"
    # Nothing of the killed evaluation is stored, and the lease is given back: another worker claims the job now.
    assert client.get(f"/calibrations/{job_id}").json()["evaluations_done"] == 0
    assert claim_next(sessions, "w2", 60) == job_id


def uninterrupted_and_resumed(client, sessions, request, stop_after_calls):
    """(reference id, interrupted id): the request run to its end, and again with its worker shut down once the
    simulator has been called `stop_after_calls` times and another worker finishing it."""
    reference_id = submit(client, request)
    run_next(sessions, FakeSimulator())
    interrupted_id = submit(client, request)
    shutdown = threading.Event()
    first = FakeSimulator(lambda m: shutdown.set() if len(first.calls) == stop_after_calls else None)
    assert run_next(sessions, first, "w1", shutdown)[1] == "running"
    assert run_next(sessions, FakeSimulator(), "w2")[1] == "succeeded"
    return reference_id, interrupted_id


def test_an_interrupted_bayesian_calibration_resumes_by_replay_through_the_database(client, sessions, valid_request):
    """Its first round's scatter points (3 packings each) are stored and read back as they were seen live."""
    valid_request["optimizer"] = {"method": "bayesian", "batch_size": 2, "max_evaluations": 10}
    reference_id, interrupted_id = uninterrupted_and_resumed(client, sessions, valid_request, 5)
    with sessions() as session:
        def history(calibration_id):
            # By the optimizer's index: a round's evaluations are stored in the order they finish.
            evaluations = session.scalars(select(Evaluation).where(Evaluation.job_id == calibration_id)
                                          .order_by(Evaluation.run_index)).all()
            calibration = session.get(Job, calibration_id)
            return ([(e.run_index, e.parameters, e.r2, e.optimizer_fields) for e in evaluations],
                    (calibration.best_r2, calibration.best_parameters, calibration.status,
                     calibration.uncertainty["intervals"]))
        reference = history(reference_id)
        assert history(interrupted_id) == reference
        stored = session.scalars(select(Evaluation).where(Evaluation.job_id == reference_id)
                                 .order_by(Evaluation.run_index)).all()
        assert [len(e.replicate_curves[0]) if e.replicate_curves else 1 for e in stored][:3] == [3, 3, 1]


def test_an_interrupted_calibration_resumes_without_simulating_twice(client, sessions, valid_request):
    valid_request["optimizer"]["max_evaluations"] = 20
    reference_id = submit(client, valid_request)
    run_next(sessions, FakeSimulator())
    interrupted_id = submit(client, valid_request)
    shutdown = threading.Event()
    first = FakeSimulator(lambda m: shutdown.set() if len(first.calls) == 8 else None)
    _, status = run_next(sessions, first, "w1", shutdown)
    assert status == "running"  # lease given back, nothing finished
    second = FakeSimulator()
    assert run_next(sessions, second, "w2")[1] == "succeeded"
    assert len(first.calls) + len(second.calls) == 20 + 1  # the abandoned 8th evaluation ran again
    with sessions() as session:
        def history(calibration_id):
            evaluations = session.scalars(select(Evaluation).where(Evaluation.job_id == calibration_id)
                                          .order_by(Evaluation.index)).all()
            accepted = session.scalars(select(AcceptedPoint).where(AcceptedPoint.job_id == calibration_id)
                                       .order_by(AcceptedPoint.index)).all()
            calibration = session.get(Job, calibration_id)
            return ([(e.index, e.parameters, e.r2) for e in evaluations],
                    [(a.evaluation_index, a.r2) for a in accepted],
                    (calibration.best_r2, calibration.best_parameters, calibration.status))
        assert history(interrupted_id) == history(reference_id)


def test_independent_runs_each_report_their_best_and_the_spread_across_them(client, sessions, valid_request):
    valid_request["optimizer"].update(max_evaluations=10, independent_runs=3, random_starts=True, seed=100)
    calibration_id = submit(client, valid_request)
    simulator = FakeSimulator()
    assert run_next(sessions, simulator)[1] == "succeeded"
    summary = client.get(f"/calibrations/{calibration_id}").json()
    assert summary["max_evaluations"] == 30 == summary["evaluations_done"] == len(simulator.calls)
    runs = summary["runs"]
    assert [r["seed"] for r in runs] == [100, 101, 102]
    assert len({tuple(r["start"].values()) for r in runs}) == 3  # random starts differ
    assert all(r["evaluations_done"] == 10 and r["stop_reason"] == "max_evaluations" for r in runs)
    assert summary["best_r2"] == min(r["best_r2"] for r in runs)
    statistics = summary["parameter_statistics"]
    values = [r["best_parameters"]["em_gpa"] for r in runs]
    assert statistics["em_gpa"]["runs"] == 3
    assert statistics["em_gpa"]["mean"] == pytest.approx(sum(values) / 3)
    assert statistics["em_gpa"]["std"] > 0
    evaluations = client.get(f"/calibrations/{calibration_id}/evaluations").json()["items"]
    assert sorted(e["index"] for e in evaluations) == list(range(30))
    for run in range(3):
        mine = [e for e in evaluations if e["run"] == run]
        assert sorted(e["run_index"] for e in mine) == list(range(10))
        first = next(e for e in mine if e["run_index"] == 0)
        assert first["parameters"] == runs[run]["start"]
    accepted = client.get(f"/calibrations/{calibration_id}/accepted").json()
    assert {a["run"] for a in accepted} == {0, 1, 2}
    assert [a["index"] for a in accepted] == list(range(len(accepted)))


def test_independent_runs_resume_each_from_their_own_history(client, sessions, valid_request):
    valid_request["optimizer"].update(max_evaluations=8, independent_runs=2, seed=5)
    reference_id, interrupted_id = uninterrupted_and_resumed(client, sessions, valid_request, 7)

    def per_run(calibration_id):
        items = client.get(f"/calibrations/{calibration_id}/evaluations").json()["items"]
        return sorted((e["run"], e["run_index"], e["parameters"], e["r2"]) for e in items)

    assert per_run(interrupted_id) == per_run(reference_id)
    reference, resumed = (client.get(f"/calibrations/{i}").json() for i in (reference_id, interrupted_id))
    def without_global_index(runs):  # which run finishes an evaluation first is up to the threads
        return [{k: v for k, v in run.items() if k != "best_evaluation_index"} for run in runs]

    assert without_global_index(resumed["runs"]) == without_global_index(reference["runs"])
    assert resumed["best_r2"] == reference["best_r2"]


def test_a_sensitivity_job_sweeps_one_at_a_time_and_checks_determinism(client, sessions, valid_request):
    analysis = {
        "tests": valid_request["tests"],
        "base": {"em_gpa": 50.0},
        "sweeps": {"em_gpa": [5.0, 28.0, 74.0, 120.0], "phi_b_deg": [10.0, 30.0, 50.0]},
        "repeats": 2,
        "sample": {"preset": "tiny"},
    }
    response = client.post("/sensitivities", json=analysis)
    assert response.status_code == 202, response.text
    job_id = response.json()["id"]
    assert client.get(f"/calibrations/{job_id}").status_code == 404  # not a calibration
    simulator = FakeSimulator()
    assert run_next(sessions, simulator)[1] == "succeeded"
    assert len(simulator.calls) == 1 + 4 + 3 + 2
    result = client.get(f"/sensitivities/{job_id}").json()
    assert result["job"]["status"] == "succeeded" and result["job"]["evaluations_done"] == 10
    assert result["base_r2"] == 0.0  # the fake's lab curves are made at Table 3.2
    table = [(row["parameter"], row["value"]) for row in result["table"]]
    assert table == [("em_gpa", 5.0), ("em_gpa", 28.0), ("em_gpa", 74.0), ("em_gpa", 120.0),
                     ("phi_b_deg", 10.0), ("phi_b_deg", 30.0), ("phi_b_deg", 50.0)]
    em_r2 = [row["r2"] for row in result["table"][:4]]
    assert em_r2[0] > em_r2[1] > 0 and em_r2[3] > em_r2[2] > 0  # worse the further from 50 GPa
    assert simulator.calls[5]["phi_c_deg"] == 10.0  # φc follows the swept φb
    assert result["determinism"] == {"runs": 3, "repeat_nudge_relative": 0.0, "r2_values": [0.0, 0.0, 0.0],
                                     "spread": 0.0, "standard_deviation": 0.0, "deterministic": True}


def test_nudged_repeats_measure_the_noise_floor(client, sessions, valid_request):
    response = client.post("/sensitivities", json={
        "tests": valid_request["tests"], "repeats": 2, "repeat_nudge_relative": 1e-3, "sample": {"preset": "tiny"},
    })
    assert response.status_code == 202, response.text
    simulator = FakeSimulator()
    assert run_next(sessions, simulator)[1] == "succeeded"
    base = simulator.calls[0]
    assert simulator.calls[2] == {name: value * (1 + 2e-3) for name, value in base.items()}
    determinism = client.get(f"/sensitivities/{response.json()['id']}").json()["determinism"]
    assert determinism["repeat_nudge_relative"] == 1e-3 and determinism["runs"] == 3
    first, *nudged = determinism["r2_values"]
    assert first == 0.0 and 0.0 < nudged[0] < nudged[1]  # the fake is smooth: R2 grows with the nudge
    assert determinism["spread"] == nudged[1] and determinism["deterministic"] is None


def test_sensitivity_requests_are_validated(client, valid_request):
    response = client.post("/sensitivities", json={"tests": valid_request["tests"], "sweeps": {"em_gpa": [-1]}})
    assert response.status_code == 422 and "admissible range" in response.text
    response = client.post("/sensitivities", json={"tests": valid_request["tests"]})
    assert response.status_code == 422 and "at least one sweep" in response.text
    response = client.post("/sensitivities", json={"tests": valid_request["tests"], "sweeps": {"em_gpa": [28.0]},
                                                   "repeat_nudge_relative": 1e-6})
    assert response.status_code == 422 and "repeat_nudge_relative needs repeats > 0" in response.text
    response = client.post("/sensitivities", json={"tests": valid_request["tests"], "repeats": 1,
                                                   "repeat_nudge_relative": 0.5})
    assert response.status_code == 422 and "repeat_nudge_relative" in response.text


def test_a_slow_but_alive_worker_keeps_its_calibration(client, sessions, valid_request):
    valid_request["optimizer"]["max_evaluations"] = 3
    calibration_id = submit(client, valid_request)
    stolen = []

    def slow(microparameters):
        time.sleep(1.0)  # each evaluation lasts over three leases of 0.3 s
        stolen.append(claim_next(sessions, "thief", 0.3))
        return None

    simulator = FakeSimulator(slow)
    claimed = claim_next(sessions, "w1", 0.3)
    assert run_job(sessions, claimed, "w1", lambda sample, loading: simulator, 0.3, threading.Event()) == "succeeded"
    assert stolen == [None] * len(simulator.calls) and calibration_id == claimed


def test_samples_that_lose_most_bonds_before_loading_flag_the_calibration(client, sessions, valid_request):
    valid_request["optimizer"]["max_evaluations"] = 2
    calibration_id = submit(client, valid_request)
    run_next(sessions, FakeSimulator(bonds_intact=30))
    warnings = client.get(f"/calibrations/{calibration_id}").json()["warnings"]
    assert len(warnings) == 2  # one per σ3, not one per evaluation
    assert "σ3 = 1 MPa: samples lose most bonds before loading (evaluation 0: 30 of 100 intact)" in warnings[0]


def test_the_noise_floor_of_a_calibration_reruns_its_best_point(client, sessions, valid_request):
    calibration_id = submit(client, valid_request)
    assert client.post(f"/calibrations/{calibration_id}/noise-floor").status_code == 404  # no best yet
    run_next(sessions, FakeSimulator())
    response = client.post(f"/calibrations/{calibration_id}/noise-floor", json={"repeats": 2})
    assert response.status_code == 202, response.text
    assert response.headers["location"] == response.json()["url"]
    simulator = FakeSimulator()
    assert run_next(sessions, simulator)[1] == "succeeded"
    best = client.get(f"/calibrations/{calibration_id}/best").json()
    assert simulator.calls == [best["microparameters"]] + [
        {name: value * (1 + k * 1e-6) for name, value in best["microparameters"].items()} for k in (1, 2)]
    job = client.get(response.json()["url"]).json()
    assert job["base_r2"] == best["r2"] and job["determinism"]["repeat_nudge_relative"] == 1e-6
    assert job["job"]["sample"] == client.get(f"/calibrations/{calibration_id}").json()["sample"]
    assert job["job"]["confining_pressures_mpa"] == [t["confining_pressure_mpa"] for t in valid_request["tests"]]
    for body, problem in (({"repeats": 0}, "repeats"), ({"repeat_nudge_relative": 0}, "repeat_nudge_relative"),
                          ({"nudge": 1e-6}, "nudge")):
        response = client.post(f"/calibrations/{calibration_id}/noise-floor", json=body)
        assert response.status_code == 422 and problem in response.text, response.text


def test_the_pre_peak_objective_reaches_the_evaluations_and_the_noise_floor_job(client, sessions, valid_request):
    valid_request["objective"] = {"pre_peak_fraction": 0.8}
    calibration_id = submit(client, valid_request)
    run_next(sessions, FakeSimulator())
    evaluations = client.get(f"/calibrations/{calibration_id}/evaluations").json()["items"]
    for evaluation in evaluations:
        for test in evaluation["tests"]:
            assert test["r2"] == pytest.approx(
                0.5 * test["r2_deviatoric_stress"] + 0.5 * test["r2_volumetric_strain"] + test["peak_stress_term"])
    job_url = client.post(f"/calibrations/{calibration_id}/noise-floor").json()["url"]
    run_next(sessions, FakeSimulator())
    base_run = client.get(f"{job_url}/evaluations").json()["items"][0]
    assert all(test["peak_stress_term"] is not None for test in base_run["tests"])
    valid_request["objective"] = {"pre_peak_fraction": 0.1}
    response = client.post("/calibrations", json=valid_request)
    assert response.status_code == 422 and "pre_peak_fraction" in response.text


def test_a_calibration_on_replicate_packings_stores_each_one_and_reports_intervals(client, sessions, valid_request):
    valid_request["optimizer"]["max_evaluations"] = 16
    valid_request["sample"]["replicates"] = 2
    calibration_id = submit(client, valid_request)
    simulator = FakeSimulator()
    _, status = run_next(sessions, simulator)
    assert status == "succeeded"
    base = f"/calibrations/{calibration_id}"
    first = client.get(f"{base}/evaluations").json()["items"][0]
    assert first["replicate_noise"] > 0
    for test in first["tests"]:
        assert [r["replicate"] for r in test["replicates"]] == [0, 1]
        assert all(r["r2"] > 0 and r["diagnostics"]["bonds_created"] == 100 for r in test["replicates"])
    best = client.get(f"{base}/best").json()
    for test in best["tests"]:
        assert len(test["replicates"]) == 2
        stiffer, softer = (max(r["deviatoric_stress_mpa"]) for r in test["replicates"])
        assert softer < max(test["simulated"]["deviatoric_stress_mpa"]) < stiffer  # the mean lies between
    summary = client.get(base).json()
    uncertainty = summary["uncertainty"]
    assert uncertainty == best["uncertainty"] and uncertainty["reason"] is None
    # The default: the surrogate posterior, whose noise includes the replicates' scatter.
    assert uncertainty["method"] == "surrogate posterior" and uncertainty["posterior"]["parameters"] == \
        ["em_gpa", "phi_b_deg"]
    assert uncertainty["expected_floor"] >= max(uncertainty["model_noise"], uncertainty["best_r2"])
    truth = complete_microparameters({})  # the lab curves' microparameters (conftest.lab_test_json)
    bounds = {name: b["upper"] - b["lower"] for name, b in valid_request["parameters"].items()}
    for name, interval in uncertainty["intervals"].items():
        assert summary["best_parameters"][name] == interval["best"]
        # At, or within 2 % of the bounds of, the truth: the fake's peak strain moves in steps of its strain grid.
        assert interval["lower"] - 0.02 * bounds[name] <= truth[name] <= interval["upper"] + 0.02 * bounds[name]
        assert interval["share_of_bounds"] < 0.25
    samples = client.get(f"{base}/posterior.csv").text.splitlines()
    assert samples[0] == "em_gpa,phi_b_deg" and len(samples) > 100
    assert all(len(row.split(",")) == 2 for row in samples[1:])
    rows = client.get(f"{base}/intervals.csv").text.splitlines()
    assert rows[0].startswith("parameter,best,lower,upper") and {r.split(",")[0] for r in rows[1:]} == \
        {"em_gpa", "phi_b_deg"}
    evaluations_csv = client.get(f"{base}/evaluations.csv").text.splitlines()
    assert "replicate_noise_r2" in evaluations_csv[0].split(",")
    for image_format in ("png", "svg"):
        assert client.get(f"{base}/plots/pairs.{image_format}").status_code == 200
        assert client.get(f"{base}/plots/curves.{image_format}").status_code == 200
    assert "DEM packings (range)" in client.get(f"{base}/plots/curves.svg").text


def test_on_one_packing_the_interval_rests_on_the_residual_and_says_so(client, sessions, valid_request):
    valid_request["uncertainty"] = {"method": "noise likelihood"}
    calibration_id = submit(client, valid_request)
    run_next(sessions, FakeSimulator())
    uncertainty = client.get(f"/calibrations/{calibration_id}").json()["uncertainty"]
    assert uncertainty["model_noise"] is None and uncertainty["expected_floor"] == uncertainty["best_r2"]
    assert set(uncertainty["intervals"]) == {"em_gpa", "phi_b_deg"}
    assert any("sample.replicates ≥ 2" in w for w in uncertainty["warnings"])
    assert client.get(f"/calibrations/{calibration_id}/intervals.csv").text.splitlines()[0] == \
        "parameter,best,lower,upper,share_of_bounds,method,floor_multiple,expected_floor_r2,threshold_r2"
    assert client.get(f"/calibrations/{calibration_id}/posterior.csv").status_code == 404  # no posterior asked


def test_on_one_packing_the_posterior_says_its_noise_rests_on_the_residuals(client, sessions, valid_request):
    valid_request["optimizer"]["max_evaluations"] = 12
    # tiny's packing scatter is measured (demcal.scatter_prior): the noise rests on that, and no warning is due.
    calibration_id = submit(client, valid_request)
    run_next(sessions, FakeSimulator())
    uncertainty = client.get(f"/calibrations/{calibration_id}").json()["uncertainty"]
    assert uncertainty["method"] == "surrogate posterior" and uncertainty["reason"] is None
    assert not any("sample.replicates ≥ 2" in w for w in uncertainty["warnings"])
    valid_request["sample"] = {"width_mm": 10, "height_mm": 20, "mean_radius_mm": 1.0}  # spheres nobody measured
    calibration_id = submit(client, valid_request)
    run_next(sessions, FakeSimulator())
    uncertainty = client.get(f"/calibrations/{calibration_id}").json()["uncertainty"]
    assert any("surrogate's trend alone" in w and "sample.replicates ≥ 2" in w for w in uncertainty["warnings"])
    valid_request["optimizer"]["max_evaluations"] = 3  # fewer than a surrogate needs
    calibration_id = submit(client, valid_request)
    run_next(sessions, FakeSimulator())
    uncertainty = client.get(f"/calibrations/{calibration_id}").json()["uncertainty"]
    assert uncertainty["intervals"] == {} and "too few successful evaluations" in uncertainty["reason"]


def test_a_calibration_may_stop_within_the_noise_and_says_so(client, sessions, valid_request):
    valid_request["optimizer"].update(max_evaluations=300, stop_within_noise_chains=2, target_r2=0.0)
    valid_request["sample"]["replicates"] = 2
    calibration_id = submit(client, valid_request)
    run_next(sessions, FakeSimulator())
    summary = client.get(f"/calibrations/{calibration_id}").json()
    assert summary["status"] == "succeeded" and summary["evaluations_done"] < 300
    assert summary["status_reason"].startswith("stopped within the noise")


def test_tpe_runs_k_independent_runs_and_the_page_data_reads_its_fields(client, sessions, valid_request):
    valid_request["optimizer"].update(method="tpe", max_evaluations=8, independent_runs=2, random_starts=True)
    calibration_id = submit(client, valid_request)
    _, status = run_next(sessions, FakeSimulator())
    assert status == "succeeded"
    summary = client.get(f"/calibrations/{calibration_id}").json()
    assert [r["evaluations_done"] for r in summary["runs"]] == [8, 8]
    assert summary["runs"][0]["start"] != summary["runs"][1]["start"]
    evaluations = client.get(f"/calibrations/{calibration_id}/evaluations", params={"limit": 500}).json()["items"]
    assert sorted(e["optimizer_fields"]["trial"] for e in evaluations if e["run"] == 1) == list(range(8))
    accepted = client.get(f"/calibrations/{calibration_id}/accepted").json()
    assert accepted and all("trial" in a["optimizer_fields"] for a in accepted)
    header = client.get(f"/calibrations/{calibration_id}/evaluations.csv").text.splitlines()[0].split(",")
    assert header[:4] == ["index", "run", "run_index", "trial"]


def test_the_interval_method_and_the_local_exploration_come_from_the_request(client, sessions, valid_request):
    valid_request["optimizer"]["max_evaluations"] = 10
    valid_request["sample"]["replicates"] = 2
    valid_request["uncertainty"] = {"method": "noise likelihood", "floor_multiple": 2.0, "local_evaluations": 4}
    calibration_id = submit(client, valid_request)
    run_next(sessions, FakeSimulator())
    summary = client.get(f"/calibrations/{calibration_id}").json()
    assert summary["max_evaluations"] == summary["evaluations_done"] == 14
    uncertainty = summary["uncertainty"]
    assert (uncertainty["method"], uncertainty["floor_multiple"]) == ("noise likelihood", 2.0)
    assert uncertainty["effective_points"] >= 1.0
    evaluations = client.get(f"/calibrations/{calibration_id}/evaluations").json()["items"]
    assert [e["optimizer_fields"] for e in evaluations[10:]] == [{"local": k} for k in range(4)]


def test_the_simulator_gets_the_jobs_strain_limit(client, sessions, valid_request):
    # Jobs stored before the limit followed the lab keep the thesis's 0.7 %: tests/storage/test_migrations.py.
    from demcal.worker.requests import job_from_request

    calibration_id = submit(client, valid_request)
    claimed = claim_next(sessions, "w1", 60)
    asked = []
    run_job(sessions, claimed, "w1", lambda sample, loading: asked.append(loading) or FakeSimulator(), 60,
            threading.Event())
    longest = max(t["axial_strain"][-1] for t in valid_request["tests"])
    assert calibration_id == claimed and asked[0].max_axial_strain == pytest.approx(1.05 * longest)
    assert job_from_request(client.get(f"/calibrations/{claimed}/export").json()["request"]).loading == asked[0]


@pytest.mark.parametrize("sample", [{"width_mm": 10, "height_mm": 20, "mean_radius_mm": 1.0}, {"preset": "tiny"}],
                         ids=["unmeasured", "tiny"])
def test_a_calibration_predicts_a_lab_test_it_did_not_fit_at_draws_of_its_posterior(client, sessions, valid_request,
                                                                                   sample):
    valid_request["optimizer"]["max_evaluations"] = 12
    # The band adds a specimen's noise: on spheres demcal has no measure of (1 mm), the packing scatter the fake's own
    # 2 packings measure; at tiny the preset's measure at the test's σ3 (demcal.scatter_prior).
    valid_request["sample"] = {**sample, "replicates": 2}
    calibration_id = submit(client, valid_request)
    unseen = lab_test_json(10.0)
    assert client.post(f"/calibrations/{calibration_id}/predictions", json={"tests": [unseen]}).status_code == 404
    run_next(sessions, FakeSimulator())
    calibration = client.get(f"/calibrations/{calibration_id}").json()
    posterior = calibration["uncertainty"]["posterior"]
    response = client.post(f"/calibrations/{calibration_id}/predictions", json={"tests": [unseen], "draws": 4})
    assert response.status_code == 202, response.text
    simulator = FakeSimulator()
    assert run_next(sessions, simulator)[1] == "succeeded"
    best = client.get(f"/calibrations/{calibration_id}/best").json()
    # The best point, then 4 of the posterior's samples evenly spaced, with the calibration's fixed values.
    samples = posterior["samples"]
    draws = [dict(zip(posterior["parameters"], samples[k * len(samples) // 4], strict=True)) for k in range(4)]
    assert simulator.calls == [best["microparameters"]] + [{**best["microparameters"], **d} for d in draws]
    job = client.get(response.json()["url"]).json()
    assert job["job"]["confining_pressures_mpa"] == [10.0] and job["job"]["sample"] == calibration["sample"]
    (predicted,) = job["prediction"]["tests"]
    assert job["prediction"]["draws"] == job["prediction"]["done"] == 4 and job["prediction"]["failed"] == 0
    assert predicted["lab_peak_deviatoric_stress_mpa"] == max(unseen["deviatoric_stress_mpa"])
    assert len(predicted["simulated_peaks_mpa"]) == 4 and len(predicted["r2"]) == 4
    inside = min(predicted["simulated_peaks_mpa"]) <= predicted["lab_peak_deviatoric_stress_mpa"] <= \
        max(predicted["simulated_peaks_mpa"])
    assert predicted["lab_within_range"] is inside
    if "preset" not in sample:
        # The fake's packings scatter its stiffness, and so its peaks, by ±1 %: the specimen's noise is (1 + 1/2)·s².
        share = posterior["specimen_noise_share"]["peak_deviatoric_stress_mpa"]
        assert 0.005 < share < 0.02
    else:
        sd = scatter_prior_for(SAMPLE_PRESETS["tiny"]).scatter["σ3 = 10 MPa: peak_deviatoric_stress_mpa"]["sd"]
        share = (1 + 1 / 2) ** 0.5 * sd
    mean, sd = predicted["mean_mpa"], predicted["sd_mpa"]
    half = 1.96 * (sd**2 + (share * mean) ** 2) ** 0.5
    assert predicted["band_mpa"] == pytest.approx([mean - half, mean + half])
    assert predicted["lab_within_band"] is (mean - half <= predicted["lab_peak_deviatoric_stress_mpa"] <= mean + half)
    assert job["table"] == [] and job["base_r2"] is not None


def test_a_prediction_needs_a_posterior_and_a_draws_count_within_limits(client, sessions, valid_request):
    valid_request["uncertainty"] = {"method": "noise likelihood"}
    calibration_id = submit(client, valid_request)
    run_next(sessions, FakeSimulator())
    response = client.post(f"/calibrations/{calibration_id}/predictions", json={"tests": [lab_test_json(10.0)]})
    assert response.status_code == 409 and "surrogate posterior" in response.text
    for body, problem in (({"tests": []}, "tests"), ({"tests": [lab_test_json(10.0)], "draws": 1}, "draws"),
                          ({"tests": [lab_test_json(10.0)], "draws": 33}, "draws")):
        response = client.post(f"/calibrations/{calibration_id}/predictions", json=body)
        assert response.status_code == 422 and problem in response.text, response.text


def test_the_stop_signal_never_waits_for_the_lock_an_interrupted_wait_holds():
    # The handler runs in the main thread, which may be inside shutdown.wait() holding the Event's lock: setting
    # the Event there would deadlock (a worker that logged "SIGTERM: stopping" and never exited).
    shutdown = WorkerShutdown()
    handler = stopping_on_signal(shutdown)

    def interrupted_wait() -> None:
        with shutdown._cond:  # as Event.wait holds it between its timeout and its return
            handler(signal.SIGTERM, None)

    waiting = threading.Thread(target=interrupted_wait, daemon=True)
    waiting.start()
    waiting.join(timeout=5)
    assert not waiting.is_alive(), "the handler waited for a lock its own thread holds"
    assert shutdown.wait(5)


def test_a_two_fidelity_calibration_runs_its_cheap_design_on_the_scaled_sample_and_serves_only_its_own(
        client, sessions, valid_request):
    valid_request["optimizer"] = {"method": "bayesian", "batch_size": 2, "max_evaluations": 10,
                                  "low_fidelity_scale": 0.5, "low_fidelity_points": 4, "scatter_points": 0}
    calibration_id = submit(client, valid_request)
    claimed = claim_next(sessions, "w1", 60)
    simulators = {}

    class LabsOwnCurves(FakeSimulator):
        """A cheap sample that fits the lab perfectly wherever it is asked (R2 0): it must still not be the best."""

        def __call__(self, microparameters, *args, **kwargs):
            self.calls.append(dict(microparameters))
            return super().__call__(complete_microparameters({}), *args, **kwargs)

    def make_simulator(sample, loading):
        simulators[sample.width_mm] = LabsOwnCurves() if simulators else FakeSimulator()
        return simulators[sample.width_mm]

    assert run_job(sessions, claimed, "w1", make_simulator, 60, threading.Event()) == "succeeded"
    (width, calibration_sample), (cheap_width, cheap) = simulators.items()
    assert cheap_width == pytest.approx(0.5 * width)
    assert len(cheap.calls) == 2 * 4 and len(calibration_sample.calls) == 6
    evaluations = client.get(f"/calibrations/{calibration_id}/evaluations").json()["items"]
    cheap_r2 = [e["r2"] for e in evaluations if e["optimizer_fields"].get("low_fidelity")]
    assert len(cheap_r2) == 4 and max(cheap_r2) < 1e-9
    calibration = client.get(f"/calibrations/{calibration_id}").json()
    best = client.get(f"/calibrations/{calibration_id}/best").json()
    own = {e["index"]: e["r2"] for e in evaluations if not e["optimizer_fields"].get("low_fidelity")}
    assert best["evaluation_index"] in own and calibration["best_r2"] == best["r2"] == min(own.values())
    assert calibration["uncertainty"]["method"] == "surrogate posterior"


class LongSimulationReportingProgress(SimulatorThatRunsUntilKilled):
    """A long run that says how far its loading has gone, as `YadeSimulator.in_flight` does."""

    def __init__(self):
        super().__init__()
        self.strain_percent = 0.1

    def in_flight(self):
        return [SimulationProgress("σ3 = 10 MPa", 0, 12.0, self.strain_percent, 0.7)] if self.started.is_set() \
            and not self.killed.is_set() else []


def test_a_running_calibration_shows_its_simulations_in_flight_and_their_strain(client, sessions, valid_request):
    job_id = submit(client, valid_request)
    simulator = LongSimulationReportingProgress()
    claim_next(sessions, "w1", 0.6)
    worker = threading.Thread(target=run_job, args=(sessions, job_id, "w1", lambda sample, loading: simulator, 0.6,
                                                    threading.Event()))
    worker.start()

    def shown(strain_percent):
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            response = client.get(f"/calibrations/{job_id}")
            if [s["axial_strain_percent"] for s in response.json()["simulations_in_flight"]] == [strain_percent]:
                return response
            time.sleep(0.05)
        raise AssertionError(f"{strain_percent} % never shown")

    first = shown(0.1)
    assert first.json()["simulations_in_flight"] == [{"test": "σ3 = 10 MPa", "replicate": 0, "elapsed_s": 12.0,
                                                      "axial_strain_percent": 0.1, "strain_limit_percent": 0.7}]
    evaluations = client.get(f"/calibrations/{job_id}/evaluations").headers["ETag"]
    simulator.strain_percent = 0.35  # the loading goes on: the status changes, though no evaluation was stored
    later = shown(0.35)
    assert later.headers["ETag"] != first.headers["ETag"]
    # The evaluations page has nothing new: its validator does not move with the simulations' strain.
    assert client.get(f"/calibrations/{job_id}/evaluations",
                      headers={"If-None-Match": evaluations}).status_code == 304
    assert client.post(f"/calibrations/{job_id}/cancel").status_code == 202
    worker.join(30)
    assert client.get(f"/calibrations/{job_id}").json()["simulations_in_flight"] == []
