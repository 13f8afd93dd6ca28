"""More concurrent requests than the API has database connections: they wait their turn, none times out.

The deadlock this guards against needed more requests in flight than pool + overflow: with the default 60 it took
100 pollers on a loaded machine; here a pool of 2 makes it certain without the session slots of service/deps.py.
"""

from __future__ import annotations

import asyncio

import httpx
import pytest

from devtools.polling import poll
from devtools.processes import create_api_key, free_port, service_environment, start, wait_until_healthy
from tests.conftest import lab_test_json

CLIENTS, SECONDS, INTERVAL_S = 100, 6.0, 0.5


@pytest.mark.slow  # a real API process polled by 100 clients for 6 s, on each backend
def test_a_hundred_clients_share_two_connections_without_a_timeout(tmp_path, database_url):
    environment = service_environment(tmp_path, tmp_path / "packings", database_url, DEMCAL_DATABASE_POOL_SIZE="2",
                                      DEMCAL_DATABASE_MAX_OVERFLOW="0", DEMCAL_DATABASE_POOL_TIMEOUT_S="5")
    key = create_api_key(environment, "pool")
    port = free_port()
    api = start("demcal.service", environment, tmp_path / "api.log", "--port", str(port))
    url = f"http://127.0.0.1:{port}"
    try:
        wait_until_healthy(url)
        created = httpx.post(f"{url}/calibrations", headers={"X-API-Key": key}, json={
            "tests": [lab_test_json(1.0)], "parameters": {"em_gpa": {"lower": 5, "upper": 120}},
            "optimizer": {"max_evaluations": 3}, "sample": {"preset": "tiny"},
        }).raise_for_status().json()
        paths = [created["url"], f"{created['url']}/evaluations?limit=20", f"{created['url']}/accepted",
                 "/calibrations"]
        report = asyncio.run(poll(url, {"X-API-Key": key}, paths, CLIENTS, SECONDS, INTERVAL_S))
    finally:
        api.terminate()
        api.wait(timeout=30)
    log = (tmp_path / "api.log").read_text()
    assert report["failures"] == [] and "QueuePool limit" not in log, (report["failures"][:3], log[-2000:])
    assert report["requests"] > CLIENTS
