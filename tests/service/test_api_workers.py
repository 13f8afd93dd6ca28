"""`demcal-api` with DEMCAL_API_WORKERS=2, a real process over HTTP on one SQLite file: both processes serve, each
counts its own rate limits (docs/deployment.md), event streams show what another process commits, and a key revoked
with `demcal-admin revoke-key` is refused by every process once DEMCAL_API_KEY_CACHE_S has passed."""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest

from devtools.processes import create_api_key, free_port, service_environment, start, wait_until_healthy
from tests.fakes import FakeSimulator
from tests.worker.test_runner import run_next

CACHE_S = 10.0


def worker_processes(parent: int) -> list[int]:
    """The processes uvicorn spawned for its workers (multiprocessing's spawn_main), children of `parent`."""
    pids = []
    for entry in Path("/proc").iterdir():
        try:
            stat = (entry / "stat").read_text()
            command_line = (entry / "cmdline").read_bytes().decode(errors="replace")
        except (OSError, ValueError):
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) == parent and "spawn_main" in command_line:
            pids.append(int(entry.name))
    return pids


async def fresh_connections(url: str, method: str, path: str, headers: dict, count: int, **kwargs) -> list[int]:
    """`count` requests at once, each on a connection of its own (no keep-alive): the kernel hands each new
    connection to whichever process accepts it first."""
    async with httpx.AsyncClient(base_url=url, headers=headers, timeout=60,
                                 limits=httpx.Limits(max_keepalive_connections=0)) as client:
        responses = await asyncio.gather(*(client.request(method, path, **kwargs) for _ in range(count)))
    return [r.status_code for r in responses]


def statuses(url, method, path, headers, count=20, **kwargs) -> list[int]:
    return asyncio.run(fresh_connections(url, method, path, headers, count, **kwargs))


def read_stream(url: str, headers: dict, path: str, events: list, limit_s: float = 120.0) -> None:
    with httpx.stream("GET", f"{url}{path}", headers=headers, timeout=limit_s) as response:
        assert response.status_code == 200
        name = None
        for line in response.iter_lines():
            if line.startswith("event: "):
                name = line.removeprefix("event: ")
            elif line.startswith("data: "):
                events.append((name, json.loads(line.removeprefix("data: "))))
                if name == "end":
                    return


@pytest.mark.slow  # a real two-process API, three admin commands, a fake calibration: 60 s on 2 busy cores
def test_two_api_processes_serve_one_database(tmp_path, database_url, sessions, valid_request):
    environment = service_environment(
        tmp_path, tmp_path / "packings", database_url, DEMCAL_API_WORKERS="2", DEMCAL_API_KEY_CACHE_S=str(CACHE_S),
        DEMCAL_RATE_LIMIT_SUBMISSIONS_PER_MINUTE="1", DEMCAL_RATE_LIMIT_EVENT_STREAMS_PER_MINUTE="100")
    key = create_api_key(environment, "two-processes")
    headers = {"X-API-Key": key}
    # Revoked at the end, first used just before: each process's entry for it dates from then.
    revoked_key = create_api_key(environment, "two-processes")
    port = free_port()
    api = start("demcal.service", environment, tmp_path / "api.log", "--port", str(port))
    url = f"http://127.0.0.1:{port}"
    try:
        wait_until_healthy(url)
        workers = worker_processes(api.pid)
        assert len(workers) == 2, (workers, (tmp_path / "api.log").read_text()[-2000:])

        # One submission a minute per key and process: the first goes through in one process, and the only other
        # one that can go through (422 here, an invalid body, counts as well) is the other process's.
        created = httpx.post(f"{url}/calibrations", headers=headers, json=valid_request)
        assert created.status_code == 202, created.text
        seen: list[int] = []
        deadline = time.monotonic() + 30
        while 422 not in seen and time.monotonic() < deadline:
            seen += statuses(url, "POST", "/calibrations", headers, json={})
        assert seen.count(422) == 1 and set(seen) == {422, 429}, seen  # both processes served; each let one go

        # Event streams read the database: they show evaluations that another process (this test's worker) commits.
        streams: list[list] = [[], []]
        readers = [threading.Thread(target=read_stream, args=(url, headers, f"/calibrations/{created.json()['id']}"
                                                              "/events", events)) for events in streams]
        for reader in readers:
            reader.start()
        time.sleep(1.0)
        _, status = run_next(sessions, FakeSimulator())
        for reader in readers:
            reader.join(timeout=120)
        assert status == "succeeded"
        for events in streams:
            assert [e["index"] for name, e in events if name == "evaluation"] == [0, 1, 2], events
            assert events[-1][0] == "end" and events[-2] == ("progress", events[-2][1])
            assert events[-2][1]["status"] == "succeeded"

        # Revocation: a process that checked the key keeps it at most CACHE_S after that check, then refuses it.
        revoked_headers = {"X-API-Key": revoked_key}
        # Taken before the checks: a process's entry dates from its first check there, which on a starved machine
        # may come seconds after this but never before, so every entry lives at least until checked + CACHE_S.
        checked = time.monotonic()
        assert set(statuses(url, "GET", "/calibrations", revoked_headers)) == {200}
        subprocess.run([sys.executable, "-m", "demcal.storage", "revoke-key", revoked_key.split("_")[1]],
                       env=environment, check=True, capture_output=True)
        revoked = time.monotonic()
        just_after = statuses(url, "GET", "/calibrations", revoked_headers)
        if time.monotonic() - checked < CACHE_S - 1:  # on a starved machine the admin command alone can take longer
            assert 200 in just_after, just_after
        time.sleep(max(0.0, revoked + CACHE_S - time.monotonic()))
        assert set(statuses(url, "GET", "/calibrations", revoked_headers, count=40)) == {401}
        assert set(statuses(url, "GET", "/calibrations", headers)) == {200}
    finally:
        api.terminate()
        api.wait(timeout=30)
    log = (tmp_path / "api.log").read_text()
    assert not [pid for pid in workers if Path(f"/proc/{pid}").exists()], log[-2000:]  # no worker outlives it
    assert "Traceback" not in log, log[-4000:]
