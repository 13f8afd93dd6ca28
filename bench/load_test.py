"""The database under load: 100 concurrent clients poll a running calibration for 60 s.

    .venv/bin/python bench/load_test.py [--seconds 60] [--clients 100]

Starts an API and a worker (real Yade, tiny preset, σ3 = 1 MPa) on a fresh
SQLite file, queues a long calibration, waits for its first evaluation, then
loads the API over loopback twice while the worker keeps committing:
1. wrk (Debian package `wrk`), 100 connections back to back: saturation latency;
2. 100 Python pollers, one request per second each: what a room of users sees.
Prints a Markdown table (percentiles, requests, errors, "database is locked"
count, evaluations committed during the window) for docs/load_test.md.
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

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from storage.database import create_database_engine, create_session_factory  # noqa: E402
from storage.models import Calibration  # noqa: E402
from tests.polling import poll  # noqa: E402
from tests.processes import free_port, service_environment, start, wait_until_healthy  # noqa: E402
from worker.synthetic import read_curves_csv  # noqa: E402


def lab_test(environment: dict, directory: Path) -> dict:
    subprocess.run([sys.executable, "-m", "worker.synthetic", "--preset", "tiny", "--sigma3", "1",
                    "--out", str(directory)], env=environment, check=True, cwd=ROOT)
    return read_curves_csv(directory / "synthetic_tiny_1MPa.csv", 1.0)


def wrk_percentiles(output: str) -> dict:
    found = dict(re.findall(r"^\s+(50|75|90|99)%\s+([\d.]+\w+)", output, re.MULTILINE))
    requests = re.search(r"(\d+) requests in", output)
    non_2xx = re.search(r"Non-2xx or 3xx responses: (\d+)", output)
    errors = re.search(r"Socket errors: (.*)", output)
    return {"percentiles": found, "requests": int(requests.group(1)) if requests else None,
            "non_2xx": int(non_2xx.group(1)) if non_2xx else 0, "socket_errors": errors.group(1) if errors else "none"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=int, default=60)
    parser.add_argument("--clients", type=int, default=100)
    args = parser.parse_args()
    directory = Path(tempfile.mkdtemp(prefix="demcal-load-"))
    environment = service_environment(directory, ROOT / "var" / "packings", DEMCAL_MAX_PARALLEL_SIMULATIONS="1")
    test = lab_test(environment, directory)
    key = subprocess.run([sys.executable, "-m", "storage", "create-key", "--team", "load"], env=environment,
                         check=True, capture_output=True, text=True, cwd=ROOT).stdout.strip()
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    api = start("service", environment, directory / "api.log", "--port", str(port))
    worker = start("worker", environment, directory / "worker.log")
    engine = create_database_engine(environment["DEMCAL_DATABASE_URL"])
    sessions = create_session_factory(engine)

    def evaluations_done(calibration_id: int) -> int:
        with sessions() as session:
            return session.get(Calibration, calibration_id).evaluations_done

    try:
        wait_until_healthy(url)
        created = httpx.post(f"{url}/calibrations", headers={"X-API-Key": key}, json={
            "tests": [test], "parameters": {"em_gpa": {"lower": 5, "upper": 120}},
            "optimizer": {"max_evaluations": 10_000}, "sample": {"preset": "tiny"}}).raise_for_status().json()
        while evaluations_done(created["id"]) == 0:
            time.sleep(0.5)
        results = []
        if shutil.which("wrk"):
            before = evaluations_done(created["id"])
            output = subprocess.run(["wrk", "-t2", f"-c{args.clients}", f"-d{args.seconds}s", "--latency",
                                     "--timeout", "30s", "-H", f"X-API-Key: {key}", f"{url}{created['url']}"],
                                    capture_output=True, text=True, check=True).stdout
            parsed = wrk_percentiles(output)
            results.append((f"wrk, {args.clients} connections back to back", parsed["percentiles"].get("50"),
                            parsed["percentiles"].get("90"), parsed["percentiles"].get("99"), parsed["requests"],
                            f"{parsed['non_2xx']} non-2xx, socket errors: {parsed['socket_errors']}",
                            evaluations_done(created["id"]) - before))
        paths = [created["url"], f"{created['url']}/evaluations?limit=20", f"{created['url']}/accepted",
                 "/calibrations"]
        before = evaluations_done(created["id"])
        report = asyncio.run(poll(url, {"X-API-Key": key}, paths, args.clients, args.seconds, 1.0))
        locked = sum("database is locked" in f for f in report["failures"])
        results.append((f"{args.clients} pollers, 1 request/s each, 4 routes", f"{report['p50_ms']:.0f}ms",
                        f"{report['p90_ms']:.0f}ms", f"{report['p99_ms']:.0f}ms", report["requests"],
                        f"{len(report['failures'])} errors ({locked} 'database is locked'), "
                        f"max {report['max_ms']:.0f}ms",
                        evaluations_done(created["id"]) - before))
    finally:
        worker.terminate()
        api.terminate()
        worker.wait(timeout=60)
        api.wait(timeout=60)
        engine.dispose()
    print(f"{args.seconds} s per load, loopback, one worker committing real Yade evaluations meanwhile")
    print("| load | p50 | p90 | p99 | requests | errors | evaluations committed |")
    print("|---|---|---|---|---|---|---|")
    for row in results:
        print("| " + " | ".join(str(cell) for cell in row) + " |")


if __name__ == "__main__":
    main()
