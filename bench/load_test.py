"""The API under load while Yade holds both cores: one API process against several, with and without the key cache.

    .venv/bin/python bench/load_test.py [--seconds 60] [--clients 100]

Starts an API on a fresh SQLite file (WAL, no connection pool) and queues a
long calibration (real Yade, tiny preset, σ3 = 1 MPa, two independent runs, so
that two simulations hold both cores). Then, once per phase, with an API and a
worker of its own (simulations at nice 10, clients that send back the ETag
they were given, as a browser's cache does):

- **one process**: `DEMCAL_API_WORKERS=1`, no key cache (`DEMCAL_API_KEY_CACHE_S=0`): the API as it was;
- **one process, key cache**: the key → team lookup cached for 5 s;
- **two processes, key cache**: `DEMCAL_API_WORKERS=2` as well.

Each time it measures wrk (Debian package `wrk`), 100 connections back to back
on the status route (conditional: bench/wrk_conditional.lua), and 100 Python
pollers, one request per second each, cycling through four routes. Prints a
Markdown table for docs/load_test.md.
"""

from __future__ import annotations

import argparse
import asyncio
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import psutil

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from demcal.storage.database import create_database_engine, create_session_factory  # noqa: E402
from demcal.storage.models import Job  # noqa: E402
from demcal.worker.synthetic import read_curves_csv  # noqa: E402
from devtools.polling import poll  # noqa: E402
from devtools.processes import free_port, service_environment, start, wait_until_healthy  # noqa: E402

WRK_CONDITIONAL = ROOT / "bench" / "wrk_conditional.lua"
PHASES = (("one process", "1", "0"), ("one process, key cache", "1", "5"), ("two processes, key cache", "2", "5"))
"""(name, DEMCAL_API_WORKERS, DEMCAL_API_KEY_CACHE_S)."""


def lab_test(environment: dict, directory: Path) -> dict:
    subprocess.run([sys.executable, "-m", "demcal.worker.synthetic", "--preset", "tiny", "--sigma3", "1",
                    "--out", str(directory)], env=environment, check=True, cwd=ROOT)
    return read_curves_csv(directory / "synthetic_tiny_1MPa.csv", 1.0)


def wrk_report(output: str) -> dict:
    found = dict(re.findall(r"^\s+(50|75|90|99)%\s+([\d.]+\w+)", output, re.MULTILINE))
    requests = re.search(r"(\d+) requests in", output)
    rate = re.search(r"Requests/sec:\s+([\d.]+)", output)
    non_2xx = re.search(r"Non-2xx or 3xx responses: (\d+)", output)
    errors = re.search(r"Socket errors: (.*)", output)
    return {"percentiles": found, "requests": int(requests.group(1)) if requests else None,
            "requests_per_s": float(rate.group(1)) if rate else None,
            "non_2xx": int(non_2xx.group(1)) if non_2xx else 0, "socket_errors": errors.group(1) if errors else "none"}


def yade_processes() -> int:
    return int(subprocess.run(["pgrep", "-c", "-f", "yade_scripts/triaxial.py"], capture_output=True,
                              text=True).stdout.strip() or 0)


def cpu_seconds(pid: int | None = None, children: bool = True) -> float:
    """User + system CPU so far of a process (this one by default) and, with `children`, of its descendants (the
    uvicorn workers)."""
    process = psutil.Process(pid)
    processes = [process, *process.children(recursive=True)] if children else [process]
    return sum(sum(p.cpu_times()[:2]) for p in processes)


def profile(pid: int, directory: Path, phase: str, seconds: int) -> subprocess.Popen:
    """py-spy sampling `pid` and its children (the uvicorn workers) for `seconds`, idle frames left out."""
    directory.mkdir(parents=True, exist_ok=True)
    return subprocess.Popen(["py-spy", "record", "--pid", str(pid), "--subprocesses", "--duration", str(seconds),
                             "--rate", "200", "--format", "raw", "--nonblocking",
                             "--output", str(directory / f"{phase.replace(' ', '_').replace(',', '')}.txt")],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=int, default=60)
    parser.add_argument("--clients", type=int, default=100)
    parser.add_argument("--phases", nargs="+", choices=[name for name, *_ in PHASES], default=[n for n, *_ in PHASES])
    parser.add_argument("--profile", type=Path, default=None, metavar="DIR",
                        help="record the API's processes with py-spy (on PATH) during the pollers: DIR/<phase>.txt, "
                             "collapsed stacks")
    args = parser.parse_args()
    if not shutil.which("wrk"):
        sys.exit("wrk is missing: apt-get install wrk")
    directory = Path(tempfile.mkdtemp(prefix="demcal-load-"))
    environment = service_environment(directory, ROOT / "var" / "packings", DEMCAL_MAX_PARALLEL_SIMULATIONS="2")
    test = lab_test(environment, directory)
    key = subprocess.run([sys.executable, "-m", "demcal.storage", "create-key", "--team", "load"], env=environment,
                         check=True, capture_output=True, text=True, cwd=ROOT).stdout.strip()
    engine = create_database_engine(environment["DEMCAL_DATABASE_URL"])
    sessions = create_session_factory(engine)

    def evaluations_done(calibration_id: int) -> int:
        with sessions() as session:
            return session.get_one(Job, calibration_id).evaluations_done

    results: list[tuple] = []
    created: dict = {}
    conditional = True
    try:
        for phase, api_workers, key_cache_s in [p for p in PHASES if p[0] in args.phases]:
            port = free_port()
            url = f"http://127.0.0.1:{port}"
            api = start("demcal.service", {**environment, "DEMCAL_API_WORKERS": api_workers,
                                           "DEMCAL_API_KEY_CACHE_S": key_cache_s},
                        directory / f"api-{phase}.log", "--port", str(port))
            wait_until_healthy(url)
            if not created:
                created = httpx.post(f"{url}/calibrations", headers={"X-API-Key": key}, json={
                    "tests": [test], "parameters": {"em_gpa": {"lower": 5, "upper": 120}},
                    "optimizer": {"max_evaluations": 10_000, "independent_runs": 2},
                    "sample": {"preset": "tiny"}}).raise_for_status().json()
            status_url = f"{url}{created['url']}"
            worker = start("demcal.worker", {**environment, "DEMCAL_SIMULATION_NICENESS": "10"},
                           directory / f"worker-{phase}.log")
            try:
                started_with = evaluations_done(created["id"])
                while evaluations_done(created["id"]) == started_with or yade_processes() < 2:
                    time.sleep(0.5)
                before = evaluations_done(created["id"])
                wrk = ["wrk", "-t2", f"-c{args.clients}", f"-d{args.seconds}s", "--latency", "--timeout", "30s",
                       "-H", f"X-API-Key: {key}", *(["-s", str(WRK_CONDITIONAL)] if conditional else []), status_url]
                cpu_before = cpu_seconds(api.pid)
                parsed = wrk_report(subprocess.run(wrk, capture_output=True, text=True, check=True).stdout)
                wrk_cpu_ms = (cpu_seconds(api.pid) - cpu_before) * 1000 / max(parsed["requests"] or 1, 1)
                results.append((phase, f"wrk, {args.clients} connections back to back", parsed["percentiles"].get("50"),
                                parsed["percentiles"].get("90"), parsed["percentiles"].get("99"),
                                f"{parsed['requests_per_s']:.0f}", parsed["requests"],
                                f"{parsed['non_2xx']} non-2xx, socket errors: {parsed['socket_errors']}",
                                f"{wrk_cpu_ms:.1f}", evaluations_done(created["id"]) - before))
                paths = [created["url"], f"{created['url']}/evaluations?limit=20", f"{created['url']}/accepted",
                         "/calibrations"]
                before = evaluations_done(created["id"])
                cpu_before, client_before = cpu_seconds(api.pid), cpu_seconds(children=False)
                profiler = None if args.profile is None else profile(api.pid, args.profile, phase, args.seconds)
                report = asyncio.run(poll(url, {"X-API-Key": key}, paths, args.clients, args.seconds, 1.0,
                                          conditional=conditional))
                poll_cpu_ms = (cpu_seconds(api.pid) - cpu_before) * 1000 / max(report["requests"], 1)
                # The pollers are 100 httpx clients in this process, on the same cores: their own CPU is part of
                # every latency they measure.
                client_cpu_ms = (cpu_seconds(children=False) - client_before) * 1000 / max(report["requests"], 1)
                if profiler is not None:
                    profiler.wait(timeout=120)
                locked = sum("database is locked" in f for f in report["failures"])
                results.append((phase, f"{args.clients} pollers, 1 request/s each, 4 routes",
                                f"{report['p50_ms']:.0f}ms", f"{report['p90_ms']:.0f}ms", f"{report['p99_ms']:.0f}ms",
                                f"{report['requests'] / args.seconds:.0f}", report["requests"],
                                f"{len(report['failures'])} errors ({locked} 'database is locked'), "
                                f"{report['not_modified']} answered 304, max {report['max_ms']:.0f}ms, "
                                f"client CPU {client_cpu_ms:.1f} ms/request",
                                f"{poll_cpu_ms:.1f}", evaluations_done(created["id"]) - before))
            finally:
                worker.terminate()
                worker.wait(timeout=120)
                api.terminate()
                api.wait(timeout=60)
    finally:
        engine.dispose()
    print(f"{args.seconds} s per load, loopback, one worker committing real Yade evaluations (two simulations at "
          "once) meanwhile")
    print("| | load | p50 | p90 | p99 | requests/s | requests | errors | API CPU per request (ms) "
          "| evaluations committed |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for row in results:
        print("| " + " | ".join(str(cell) for cell in row) + " |")


if __name__ == "__main__":
    main()
