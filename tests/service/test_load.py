"""The API keeps answering while a worker writes: 100 concurrent pollers, a real worker and Yade."""

from __future__ import annotations

import asyncio

import httpx
import pytest

from storage.database import create_database_engine, create_session_factory
from storage.models import Calibration
from tests.polling import poll
from tests.processes import (
    create_api_key,
    free_port,
    service_environment,
    start,
    wait_until_healthy,
)

pytestmark = pytest.mark.yade
CLIENTS, SECONDS, INTERVAL_S = 100, 20.0, 1.0


def test_hundred_pollers_get_no_error_while_the_worker_commits(tmp_path, packing_cache, synthetic_lab_tests):
    environment = service_environment(tmp_path, packing_cache, DEMCAL_MAX_PARALLEL_SIMULATIONS="1")
    key = create_api_key(environment, "load")
    port = free_port()
    api = start("service", environment, tmp_path / "api.log", "--port", str(port))
    worker = start("worker", environment, tmp_path / "worker.log")
    url = f"http://127.0.0.1:{port}"
    try:
        wait_until_healthy(url)
        created = httpx.post(f"{url}/calibrations", headers={"X-API-Key": key}, json={
            "tests": [synthetic_lab_tests[1.0]],
            "parameters": {"em_gpa": {"lower": 5, "upper": 120}},
            "optimizer": {"max_evaluations": 100}, "sample": {"preset": "tiny"},
        }).raise_for_status().json()
        paths = [created["url"], f"{created['url']}/evaluations?limit=20", f"{created['url']}/accepted", "/calibrations"]
        engine = create_database_engine(environment["DEMCAL_DATABASE_URL"])
        with create_session_factory(engine)() as session:
            before = session.get(Calibration, created["id"]).evaluations_done
        report = asyncio.run(poll(url, {"X-API-Key": key}, paths, CLIENTS, SECONDS, INTERVAL_S))
        with create_session_factory(engine)() as session:
            after = session.get(Calibration, created["id"]).evaluations_done
        engine.dispose()
    finally:
        worker.terminate()
        api.terminate()
        worker.wait(timeout=30)
        api.wait(timeout=30)
    assert report["failures"] == [], (len(report["failures"]), report["failures"][:5], report)
    assert report["requests"] > CLIENTS
    assert after > before, "the worker committed nothing while the clients polled"
    print(f"{CLIENTS} clients, {SECONDS:g} s: {report['requests']} requests, p50 {report['p50_ms']:.0f} ms, "
          f"p99 {report['p99_ms']:.0f} ms, {after - before} evaluations committed meanwhile")
