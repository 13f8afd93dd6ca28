"""Workers as real processes over one SQLite file, with real Yade (tiny preset, σ3 = 1 MPa)."""

from __future__ import annotations

import os
import shutil
import signal
import time

import pytest
from sqlalchemy import select

from demcal.service.schemas import CalibrationRequest
from demcal.storage.database import create_database_engine, create_session_factory
from demcal.storage.models import AcceptedPoint, Evaluation, Job
from devtools.processes import service_environment, start, yade_processes_under
from tests.samples import PIPELINE_SAMPLE_REQUEST

# One worker runs the module, so that its uninterrupted run is simulated once for both backends.
pytestmark = [pytest.mark.yade, pytest.mark.xdist_group("crash_safety")]


def submit(sessions, lab_test, evaluations) -> int:
    request = CalibrationRequest.model_validate({
        "tests": [lab_test],
        "parameters": {"em_gpa": {"lower": 5, "upper": 120, "start": 38.9}, "phi_b_deg": {"lower": 10, "upper": 50}},
        "optimizer": {"max_evaluations": evaluations, "seed": 20261213},
        "sample": PIPELINE_SAMPLE_REQUEST,
    })
    with sessions.begin() as session:
        calibration = Job(request=request.to_stored(), max_evaluations=evaluations, warnings=[])
        session.add(calibration)
        session.flush()
        return calibration.id


def history(sessions, calibration_id):
    with sessions() as session:
        evaluations = session.scalars(select(Evaluation).where(Evaluation.job_id == calibration_id)
                                      .order_by(Evaluation.index)).all()
        accepted = session.scalars(select(AcceptedPoint).where(AcceptedPoint.job_id == calibration_id)
                                   .order_by(AcceptedPoint.index)).all()
        calibration = session.get(Job, calibration_id)
        return {
            "evaluations": [(e.index, e.parameters, e.r2) for e in evaluations],
            "accepted": [(a.evaluation_index, a.parameters, a.r2) for a in accepted],
            "final": (calibration.status, calibration.status_reason, calibration.best_r2,
                      calibration.best_parameters, calibration.evaluations_done),
        }


def run_diagnostics(sessions, calibration_id, index):
    """The Yade diagnostics of evaluation `index`'s (only) simulation."""
    with sessions() as session:
        evaluation = session.scalars(select(Evaluation).where(Evaluation.job_id == calibration_id,
                                                              Evaluation.index == index)).one()
        return evaluation.tests[0]["diagnostics"]


def wait_for(condition, timeout_s, what):
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.1)


EVALUATIONS, KILLED_DURING = 5, 2
# Every worker of the module saves its Yade runs every ~200 iterations of the 164-sphere prism (~20 saves a run), so
# that the run the kill cuts has a save to go on from.
CHECKPOINTS = {"DEMCAL_SIMULATION_CHECKPOINT_SPHERE_ITERATIONS": str(164 * 200)}


@pytest.fixture(scope="module")
def uninterrupted_history(tmp_path_factory, packing_cache, synthetic_lab_tests, sqlite_template):
    """The calibration run by one worker without a kill, once for both backends' variants: Yade is deterministic
    for a packing, so the history does not depend on the database that stores it."""
    directory = tmp_path_factory.mktemp("uninterrupted")
    shutil.copyfile(sqlite_template, directory / "demcal.db")
    environment = service_environment(directory, packing_cache, f"sqlite:///{directory / 'demcal.db'}", **CHECKPOINTS)
    engine = create_database_engine(environment["DEMCAL_DATABASE_URL"])
    reference = submit(create_session_factory(engine), synthetic_lab_tests[1.0], EVALUATIONS)
    assert start("demcal.worker", environment, directory / "reference.log", "--once").wait(timeout=600) == 0
    assert run_diagnostics(create_session_factory(engine), reference, KILLED_DURING)["checkpoint_saves"] > 5
    yield history(create_session_factory(engine), reference)
    engine.dispose()


def test_kill_9_during_an_evaluation_then_another_worker_finishes_it_identically(tmp_path, packing_cache,
                                                                                 synthetic_lab_tests, database_url,
                                                                                 uninterrupted_history):
    environment = service_environment(tmp_path, packing_cache, database_url, DEMCAL_LEASE_S="3", **CHECKPOINTS)
    engine = create_database_engine(environment["DEMCAL_DATABASE_URL"])
    sessions = create_session_factory(engine)
    lab_test, evaluations, killed_during = synthetic_lab_tests[1.0], EVALUATIONS, KILLED_DURING

    interrupted = submit(sessions, lab_test, evaluations)
    first = start("demcal.worker", environment, tmp_path / "first.log")
    wait_for(lambda: history(sessions, interrupted)["final"][4] == killed_during, 300, "two evaluations")
    wait_for(lambda: yade_processes_under(tmp_path), 60, "evaluation 3 to start")
    wait_for(lambda: list((packing_cache / "checkpoints").glob("*.json")), 60, "evaluation 3's run to save")
    os.kill(first.pid, signal.SIGKILL)
    first.wait()
    # Its Yade run dies with it (PR_SET_PDEATHSIG), leaving no orphan.
    wait_for(lambda: not yade_processes_under(tmp_path), 10, "the orphaned Yade process to die")
    assert history(sessions, interrupted)["final"][0] == "running"

    second = start("demcal.worker", environment, tmp_path / "second.log")
    wait_for(lambda: history(sessions, interrupted)["final"][0] != "running", 600, "the calibration to finish")
    second.send_signal(signal.SIGTERM)
    assert second.wait(timeout=30) == 0

    assert history(sessions, interrupted) == uninterrupted_history
    # The run the kill cut went on from its save: the same history, not simulated again from the start.
    assert run_diagnostics(sessions, interrupted, KILLED_DURING)["resumed_at_iteration"] > 0
    assert not [p for p in (packing_cache / "checkpoints").glob("*") if p.suffix != ".lock"]  # no save left
    second_log = (tmp_path / "second.log").read_text()
    assert f"resuming after {killed_during} stored evaluations" in second_log
    simulated_by_second = [line for line in second_log.splitlines() if f"calibration {interrupted}: evaluation" in line]
    assert len(simulated_by_second) == evaluations - killed_during
    engine.dispose()


def test_two_workers_and_six_calibrations_each_runs_exactly_once(tmp_path, packing_cache, synthetic_lab_tests,
                                                                database_url):
    environment = service_environment(tmp_path, packing_cache, database_url, DEMCAL_MAX_PARALLEL_SIMULATIONS="1")
    engine = create_database_engine(environment["DEMCAL_DATABASE_URL"])
    sessions = create_session_factory(engine)
    ids = [submit(sessions, synthetic_lab_tests[1.0], 1) for _ in range(6)]
    workers = [start("demcal.worker", environment, tmp_path / f"worker{i}.log", "--once") for i in range(2)]
    assert [w.wait(timeout=600) for w in workers] == [0, 0]
    claims = {i: [] for i in ids}
    for i in range(2):
        for line in (tmp_path / f"worker{i}.log").read_text().splitlines():
            if "claimed calibration" in line:
                claims[int(line.rsplit(" ", 1)[1])].append(i)
    assert all(len(workers_) == 1 for workers_ in claims.values()), claims
    assert {w for workers_ in claims.values() for w in workers_} == {0, 1}  # both took a share
    for calibration_id in ids:
        final = history(sessions, calibration_id)
        assert final["final"][0] == "succeeded" and len(final["evaluations"]) == 1
    engine.dispose()
