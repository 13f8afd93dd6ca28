"""The API keeps answering while a worker writes: 100 concurrent pollers, a real worker and Yade."""

from __future__ import annotations

import asyncio

import httpx
import pytest

from demcal.storage.database import create_database_engine, create_session_factory
from demcal.storage.models import Job
from devtools.polling import poll
from devtools.processes import (
    create_api_key,
    free_port,
    service_environment,
    start,
    wait_until_healthy,
)
from tests.samples import PIPELINE_SAMPLE_REQUEST

pytestmark = pytest.mark.yade
CLIENTS, SECONDS, INTERVAL_S = 100, 20.0, 1.0
# On a loaded machine one tiny evaluation can outlast a round: poll more rounds until the worker has committed.
MAX_ROUNDS = 6


def test_hundred_pollers_get_no_error_while_the_worker_commits(tmp_path, packing_cache, synthetic_lab_tests,
                                                              database_url):
    environment = service_environment(tmp_path, packing_cache, database_url, DEMCAL_MAX_PARALLEL_SIMULATIONS="1")
    key = create_api_key(environment, "load")
    port = free_port()
    api = start("demcal.service", environment, tmp_path / "api.log", "--port", str(port))
    worker = start("demcal.worker", environment, tmp_path / "worker.log")
    url = f"http://127.0.0.1:{port}"
    try:
        wait_until_healthy(url)
        created = httpx.post(f"{url}/calibrations", headers={"X-API-Key": key}, json={
            "tests": [synthetic_lab_tests[1.0]],
            "parameters": {"em_gpa": {"lower": 5, "upper": 120}},
            "optimizer": {"max_evaluations": 100}, "sample": PIPELINE_SAMPLE_REQUEST,
        }).raise_for_status().json()
        paths = [created["url"], f"{created['url']}/evaluations?limit=20", f"{created['url']}/accepted",
                 "/calibrations"]
        engine = create_database_engine(environment["DEMCAL_DATABASE_URL"])

        def evaluations_done() -> int:
            with create_session_factory(engine)() as session:
                return session.get(Job, created["id"]).evaluations_done

        before = evaluations_done()
        reports = []
        while len(reports) < MAX_ROUNDS:
            reports.append(asyncio.run(poll(url, {"X-API-Key": key}, paths, CLIENTS, SECONDS, INTERVAL_S)))
            after = evaluations_done()
            if after > before:
                break
        engine.dispose()
    finally:
        worker.terminate()
        api.terminate()
        worker.wait(timeout=30)
        api.wait(timeout=30)
    for report in reports:
        assert report["failures"] == [], (len(report["failures"]), report["failures"][:5], report)
        assert report["requests"] > CLIENTS
    assert after > before, f"the worker committed nothing in {len(reports)} rounds of {SECONDS:g} s of polling"
    first = reports[0]
    print(f"{CLIENTS} clients, {len(reports)} × {SECONDS:g} s: {first['requests']} requests in the first, "
          f"p50 {first['p50_ms']:.0f} ms, p99 {first['p99_ms']:.0f} ms, {after - before} evaluations committed")
