"""Simulations on a real Dask cluster: a scheduler and two single-threaded workers on loopback, sharing no disk."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from demcal.parameters import complete_microparameters
from demcal.worker.simulator import YadeSimulator
from devtools.processes import free_port, start_scheduler, start_worker, yade_processes_under
from tests.samples import PIPELINE_SAMPLE

pytestmark = pytest.mark.yade
distributed = pytest.importorskip("distributed")
TABLE_3_2 = complete_microparameters({})


def wait_for(condition, timeout_s, what):
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.1)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """For the whole module, so that each worker packs the sample once; the test that kills a worker comes last."""
    tmp_path = tmp_path_factory.mktemp("dask")
    address, scheduler = start_scheduler(tmp_path)
    workers = {name: start_worker(address, tmp_path, name) for name in ("a", "b")}
    client = distributed.Client(address, timeout=30, set_as_default=False)
    client.wait_for_workers(2, timeout=60)
    yield address, client, workers, tmp_path
    client.close()
    for process in [*workers.values(), scheduler]:
        if process.poll() is None:
            process.terminate()
            process.wait(timeout=30)


def test_each_simulation_runs_on_a_dask_worker_as_it_would_locally(cluster, synthetic_lab_tests):
    from demcal.worker.dask_simulator import DaskSimulator

    address, client, _, tmp_path = cluster
    sample = PIPELINE_SAMPLE
    outcomes = DaskSimulator(sample, YadeSimulator(sample).protocol, address, client=client)(TABLE_3_2, [1.0, 5.0])
    assert [o.failure for o in outcomes] == [None, None]
    # Both workers packed the sample themselves, in their own folders: the tasks ran there.
    assert all(list((tmp_path / name / "packings").glob("packing-*.json")) for name in ("a", "b"))
    assert {o.diagnostics["dask_worker"] for o in outcomes} <= {"a", "b"}
    # The same curve as the same run made locally (the session's Table 3.2 run at 1 MPa).
    assert outcomes[0].curves.deviatoric_stress_mpa.tolist() == synthetic_lab_tests[1.0]["deviatoric_stress_mpa"]


def test_workers_sharing_a_packing_cache_build_a_missing_packing_once_and_a_corrupted_one_again(tmp_path):
    """Two Dask workers with one DEMCAL_PACKING_CACHE_DIR (a cluster's shared directory): a miss is built by one
    task while the other waits for it; a cache file cut short is built again, whole, and then read by both."""
    from demcal.worker.dask_simulator import DaskSimulator

    shared = tmp_path / "shared-packings"
    address, scheduler = start_scheduler(tmp_path)
    workers = [start_worker(address, tmp_path, name, packing_cache_dir=shared) for name in ("a", "b")]
    client = distributed.Client(address, timeout=30, set_as_default=False)
    try:
        client.wait_for_workers(2, timeout=60)
        simulator = DaskSimulator(PIPELINE_SAMPLE, YadeSimulator(PIPELINE_SAMPLE).protocol, address, client=client)
        outcomes = simulator(TABLE_3_2, [1.0, 2.0])
        assert [o.failure for o in outcomes] == [None, None]
        assert {o.diagnostics["dask_worker"] for o in outcomes} == {"a", "b"}
        assert sorted(o.diagnostics["packing_cache_hit"] for o in outcomes) == [False, True]
        (cached,) = shared.glob("packing-*.json")
        cached.write_text(cached.read_text()[:1000])  # a write cut short
        rebuilt = simulator(TABLE_3_2, [1.0, 2.0])
        assert [o.failure for o in rebuilt] == [None, None]
        assert sorted(o.diagnostics["packing_cache_hit"] for o in rebuilt) == [False, True]
        assert len(json.loads(cached.read_text())["spheres"]) == outcomes[0].diagnostics["spheres"]  # whole again
        assert rebuilt[0].curves.to_lists() == outcomes[0].curves.to_lists()
    finally:
        client.close()
        for process in [*workers, scheduler]:
            process.terminate()
            process.wait(timeout=30)


def test_a_wrong_scheduler_address_stops_the_worker_at_start_naming_it(tmp_path):
    from devtools.processes import service_environment

    environment = service_environment(tmp_path, tmp_path / "packings")
    wrong = f"tcp://127.0.0.1:{free_port()}"
    done = subprocess.run([sys.executable, "-m", "demcal.worker", "--once"], capture_output=True, text=True,
                          timeout=120, env={**environment, "DEMCAL_DASK_SCHEDULER": wrong})
    assert done.returncode != 0 and wrong in done.stderr and "DEMCAL_DASK_SCHEDULER" in done.stderr


def test_terminate_all_kills_the_tasks_in_flight_on_the_workers(cluster):
    """What a cancel or a shutdown does to an evaluation running on Dask."""
    from demcal.worker.dask_simulator import DaskSimulator

    address, client, _, tmp_path = cluster
    sample = PIPELINE_SAMPLE
    simulator = DaskSimulator(sample, YadeSimulator(sample).protocol, address, client=client)
    result = {}
    call = threading.Thread(target=lambda: result.update(outcomes=simulator(TABLE_3_2, [1.0, 5.0])))
    call.start()
    wait_for(lambda: yade_processes_under(tmp_path / "a" / "work") or yade_processes_under(tmp_path / "b" / "work"),
             120, "a worker to start a simulation")
    killed_at = time.monotonic()
    simulator.terminate_all()
    call.join(timeout=60)
    assert not call.is_alive() and time.monotonic() - killed_at < 30
    assert all(o.failure for o in result["outcomes"]), [o.failure for o in result["outcomes"]]
    wait_for(lambda: not (yade_processes_under(tmp_path / "a" / "work") or
                          yade_processes_under(tmp_path / "b" / "work")), 30, "the workers' Yade to die")


def test_a_lost_scheduler_gives_the_calibration_back_and_a_later_worker_resumes_it(tmp_path, client, sessions,
                                                                                    valid_request):
    """Its own scheduler and worker, since it kills the scheduler."""
    from demcal.storage.queue import claim_next
    from demcal.worker.dask_simulator import DaskSimulator
    from demcal.worker.runner import run_job
    from tests.fakes import FakeSimulator

    address, scheduler = start_scheduler(tmp_path)
    worker = start_worker(address, tmp_path, "solo")
    dask_client = distributed.Client(address, timeout=30, set_as_default=False)
    try:
        dask_client.wait_for_workers(1, timeout=60)
        job_id = client.post("/calibrations", json=valid_request).json()["id"]
        assert claim_next(sessions, "w1", 60) == job_id
        shutdown, result = threading.Event(), {}

        def make_simulator(sample, loading):
            return DaskSimulator(sample, loading, address, client=dask_client)

        first = threading.Thread(target=lambda: result.update(
            status=run_job(sessions, job_id, "w1", make_simulator, 60, shutdown)))
        first.start()
        wait_for(lambda: yade_processes_under(tmp_path / "solo" / "work"), 120,
                 "the Dask worker to start a simulation")
        scheduler.kill()
        first.join(60)
        assert not first.is_alive()
        # Given back, not failed: the worker stops (its simulations cannot run) and another may claim the job.
        assert result["status"] == "running" and shutdown.is_set()
        assert client.get(f"/calibrations/{job_id}").json()["evaluations_done"] == 0
        assert claim_next(sessions, "w2", 60) == job_id
        assert run_job(sessions, job_id, "w2", lambda sample, loading: FakeSimulator(), 60,
                       threading.Event()) == "succeeded"
    finally:
        dask_client.close()
        for process in (worker, scheduler):
            process.kill()
            process.wait()


def test_a_bayesian_calibration_runs_its_rounds_on_the_cluster_over_http(cluster, synthetic_lab_tests, tmp_path):
    from devtools.processes import create_api_key, service_environment, start, wait_until_healthy
    from tests.test_end_to_end import run_batch_calibration

    address, _, _, _ = cluster
    environment = service_environment(tmp_path, tmp_path / "packings", DEMCAL_DASK_SCHEDULER=address)
    api_key = create_api_key(environment, "dask")
    port = free_port()
    api = start("demcal.service", environment, tmp_path / "api.log", "--port", str(port))
    worker = start("demcal.worker", environment, tmp_path / "worker.log")
    try:
        url = f"http://127.0.0.1:{port}"
        wait_until_healthy(url)
        evaluations = run_batch_calibration(url, api_key, synthetic_lab_tests[5.0], tmp_path / "worker.log")
        # Each round's two simulations ran on the two workers.
        for round_index in (0, 1):
            hosts = {e["tests"][0]["diagnostics"]["dask_worker"] for e in evaluations
                     if e["optimizer_fields"]["round"] == round_index}
            assert len(hosts) == 2
    finally:
        api.terminate()
        worker.terminate()
        api.wait(timeout=30)
        worker.wait(timeout=30)


def test_a_worker_killed_during_a_simulation_costs_nothing_but_time(cluster):
    from demcal.worker.dask_simulator import DaskSimulator

    address, client, workers, tmp_path = cluster
    sample = PIPELINE_SAMPLE
    simulator = DaskSimulator(sample, YadeSimulator(sample).protocol, address, client=client)
    result = {}
    call = threading.Thread(target=lambda: result.update(outcomes=simulator(TABLE_3_2, [1.0, 5.0])))
    call.start()
    wait_for(lambda: yade_processes_under(tmp_path / "a" / "work"), 120, "worker a to start a simulation")
    os.kill(workers["a"].pid, signal.SIGKILL)
    workers["a"].wait()
    # Its Yade dies with it (PR_SET_PDEATHSIG), and the scheduler gives the task to worker b.
    wait_for(lambda: not yade_processes_under(tmp_path / "a" / "work"), 30, "worker a's Yade to die")
    call.join(timeout=600)
    assert [o.failure for o in result["outcomes"]] == [None, None]
    assert [o.confining_pressure_mpa for o in result["outcomes"]] == [1.0, 5.0]
