"""Real demcal processes for the end-to-end tests and the benchmarks."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

from demcal.storage.database import create_database_engine, upgrade_database

UNLIMITED_RATES = {f"DEMCAL_RATE_LIMIT_{kind}_PER_MINUTE": "1000000"
                   for kind in ("SUBMISSIONS", "PLOTS", "EVENT_STREAMS")}


def service_environment(tmp_path: Path, packing_cache: Path, database_url: str | None = None,
                        **overrides: str) -> dict[str, str]:
    """Settings for processes sharing one migrated database: `database_url`, or a SQLite file under tmp_path."""
    if database_url is None:
        database_url = f"sqlite:///{tmp_path / 'demcal.db'}"
        create_database_engine(database_url).dispose()
        upgrade_database(database_url)
    return {
        **os.environ,
        "DEMCAL_DATABASE_URL": database_url,
        "DEMCAL_WORK_DIR": str(tmp_path / "work"),
        "DEMCAL_PACKING_CACHE_DIR": str(packing_cache),
        "DEMCAL_POLL_INTERVAL_S": "0.2",
        **overrides,
    }


def create_api_key(environment: dict[str, str], team: str) -> str:
    """A key made by the real admin command."""
    return subprocess.run([sys.executable, "-m", "demcal.storage", "create-key", "--team", team], env=environment,
                          check=True, capture_output=True, text=True).stdout.strip()


def start(module: str, environment: dict[str, str], log_path: Path, *arguments: str) -> subprocess.Popen:
    with open(log_path, "ab") as log:
        return subprocess.Popen([sys.executable, "-m", module, *arguments], env=environment,
                                stdout=log, stderr=subprocess.STDOUT)


def yade_processes_under(directory: Path) -> list[int]:
    """PIDs of running Yade simulations whose input lies under `directory`."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            command_line = (entry / "cmdline").read_bytes().decode(errors="replace")
        except OSError:
            continue
        if "triaxial.py" in command_line and str(directory) in command_line:
            pids.append(int(entry.name))
    return pids


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def wait_until_healthy(url: str, timeout_s: float = 60.0) -> None:
    # 60 s: the API imports in about 4 s of CPU, but on two cores shared with Yade runs its start was measured at
    # over 20 s, which failed real-process tests for the machine's load, not for the code.
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            httpx.get(f"{url}/health").raise_for_status()
            return
        except httpx.HTTPError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


DASK = str(Path(sys.executable).with_name("dask"))


def dask_process(log_path: Path, *arguments: str, **environment: str) -> subprocess.Popen:
    """A `dask` command, its output in log_path."""
    with open(log_path, "wb") as log:
        return subprocess.Popen([DASK, *arguments], stdout=log, stderr=subprocess.STDOUT,
                                env={**os.environ, **environment})


def start_scheduler(directory: Path) -> tuple[str, subprocess.Popen]:
    """A loopback Dask scheduler without a dashboard: its address, and its process."""
    port = free_port()
    return f"tcp://127.0.0.1:{port}", dask_process(directory / "scheduler.log", "scheduler", "--host", "127.0.0.1",
                                                   "--port", str(port), "--no-dashboard")


def start_worker(address: str, directory: Path, name: str, packing_cache_dir: Path | None = None,
                 **environment: str) -> subprocess.Popen:
    """A single-threaded Dask worker with its own work folder under directory/name; its own packing cache there too,
    unless `packing_cache_dir` is one that several workers share (a cluster's shared directory)."""
    return dask_process(directory / f"worker-{name}.log", "worker", address, "--nthreads", "1", "--no-nanny",
                        "--no-dashboard", "--host", "127.0.0.1", "--name", name,
                        DEMCAL_WORK_DIR=str(directory / name / "work"),
                        DEMCAL_PACKING_CACHE_DIR=str(packing_cache_dir or directory / name / "packings"), **environment)
