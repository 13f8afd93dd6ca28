"""A database that stops answering mid-calibration (a PostgreSQL restart): the worker keeps its evaluations, or
gives the job back to be resumed by replay, and never fails it for that (bench/soak.py does it for real)."""

import pytest
from sqlalchemy import select
from sqlalchemy.exc import OperationalError

from demcal.storage import queue
from demcal.storage.database import retry_while_unavailable
from demcal.storage.models import Evaluation, Job
from demcal.worker import runner
from tests.fakes import FakeSimulator
from tests.worker.test_runner import run_next, submit

DOWN = OperationalError("INSERT …", None, Exception("connection failed: the database system is shutting down"))


def history(sessions, calibration_id):
    with sessions() as session:
        job = session.get(Job, calibration_id)
        rows = session.scalars(select(Evaluation).where(Evaluation.job_id == calibration_id)
                               .order_by(Evaluation.index)).all()
        return job.status, job.best_r2, [(e.run_index, e.parameters, e.r2) for e in rows]


def flaky_stores(monkeypatch, failing_calls):
    """queue.store_evaluation that fails (the database down) at the given calls, counted from 1."""
    real, calls = queue.store_evaluation, []

    def store(*args, **kwargs):
        calls.append(1)
        if len(calls) in failing_calls:
            raise DOWN
        return real(*args, **kwargs)

    monkeypatch.setattr(queue, "store_evaluation", store)
    return calls


@pytest.fixture
def reference_request(client, valid_request):
    valid_request["optimizer"]["max_evaluations"] = 6
    submit(client, valid_request)
    return valid_request


def test_an_outage_while_an_evaluation_is_stored_loses_nothing_and_simulates_nothing_twice(
        client, sessions, reference_request, monkeypatch):
    reference_simulator = FakeSimulator()
    reference = history(sessions, run_next(sessions, reference_simulator)[0])
    calibration_id = submit(client, reference_request)
    calls = flaky_stores(monkeypatch, {3, 4})  # the third evaluation's store fails twice, then goes in
    simulator = FakeSimulator()
    assert run_next(sessions, simulator) == (calibration_id, "succeeded")
    assert history(sessions, calibration_id) == reference
    assert len(calls) == 6 + 2 and len(simulator.calls) == len(reference_simulator.calls) == 6


def test_an_outage_longer_than_the_patience_gives_the_job_back_and_it_resumes_identically(
        client, sessions, reference_request, monkeypatch):
    reference = history(sessions, run_next(sessions, FakeSimulator())[0])
    calibration_id = submit(client, reference_request)
    monkeypatch.setattr(runner, "DATABASE_PATIENCE_S", 0.0)
    flaky_stores(monkeypatch, {4})
    assert run_next(sessions, FakeSimulator()) == (calibration_id, "running")  # given back, not failed
    status, _, stored = history(sessions, calibration_id)
    assert status == "running" and stored == reference[2][:3]
    monkeypatch.undo()
    simulator = FakeSimulator()
    assert run_next(sessions, simulator, worker_id="w2") == (calibration_id, "succeeded")
    assert history(sessions, calibration_id) == reference and len(simulator.calls) == 3


def test_a_store_under_a_lease_taken_over_writes_nothing(client, sessions, reference_request):
    calibration_id = submit(client, reference_request)
    assert queue.claim_next(sessions, "w1", 60) is not None  # the reference request's job
    assert queue.claim_next(sessions, "w2", 60) == calibration_id
    row = Evaluation(job_id=calibration_id, run=0, run_index=0, parameters={}, r2=1.0, optimizer_fields={},
                     microparameters={}, tests=[], duration_s=1.0)
    with pytest.raises(queue.LeaseLost):
        queue.store_evaluation(sessions, row, worker_id="w1")
    with sessions() as session:
        assert session.get(Job, calibration_id).evaluations_done == 0
        assert not session.scalars(select(Evaluation).where(Evaluation.job_id == calibration_id)).all()


def test_the_retry_waits_longer_each_time_and_gives_up_after_its_patience():
    failures, waits = [DOWN, DOWN], []

    def action():
        if failures:
            raise failures.pop()
        return "stored"

    assert retry_while_unavailable(action, 60.0, "a write", waits.append) == "stored" and waits == [0.5, 1.0]
    failures.append(DOWN)
    with pytest.raises(OperationalError):
        retry_while_unavailable(action, 0.0, "a write", waits.append)
