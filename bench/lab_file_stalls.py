"""/health while one client sends hostile lab files to /lab-files/preview: does one upload stall the API?

    .venv/bin/python bench/lab_file_stalls.py                  # this checkout
    .venv/bin/python bench/lab_file_stalls.py --root /tmp/old  # another checkout (`git archive REV | tar -x`)

A real API process (SQLite) serves the checkout's code. For each hostile preview — a 5 MiB CSV of 185,000 rows,
a file name of 4,000 digits, a header cell of 6,000 opening brackets (the two patterns that were quadratic and
worse) — a second client polls /health every 20 ms until the preview is answered. Prints the preview's status
and time, /health's p50, p99 and max, and the API's peak resident memory (VmHWM) at the end. Then --submissions
clients submit a calibration at once, each with three of the largest files a submission accepts; /health and the
API's resident memory are watched until 5 s after the last answer. Results: docs/lab_tests.md.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--root", type=Path, default=ROOT, help="the checkout whose API is measured")
parser.add_argument("--submissions", type=int, default=6,
                    help="then this many calibrations submitted at once, each with three of the largest lab files "
                    "a submission accepts (0: none)")
args = parser.parse_args()
sys.path.insert(0, str(args.root))

import httpx

from demcal.storage.database import create_database_engine, create_session_factory
from demcal.storage.keys import create_key
from devtools.processes import UNLIMITED_RATES, free_port, service_environment, start, wait_until_healthy

BIG_CSV = ("axial_strain,deviatoric_stress_mpa,volumetric_strain\n"
           + "\n".join(f"{i * 1e-7:.10g},{3e-3 * i:.10g},{4e-8 * i:.10g}" for i in range(1, 185_000))).encode()
SMALL_CSV = b"axial_strain,q (MPa),ev\n0.001,1,0.001\n0.002,2,0.002\n"
HOSTILE = [
    ("5 MiB CSV", ("big_5MPa.csv", BIG_CSV)),
    ("a file name of 4,000 digits", ("1" * 4000 + ".csv", SMALL_CSV)),
    ("a header cell of 6,000 '('", ("a.csv", b"axial strain " + b"(" * 6000 + b",q (MPa)\n1,2\n")),
]

# The largest file a submission accepts: under 5 MiB and 20,000 points, each number written out to 80-85 digits
# (what a careless export does): 4.96 MiB, as large as the limits allow for the points it holds.
ROWS = 19_999
LARGEST_ACCEPTED = ("axial_strain,deviatoric_stress_mpa,volumetric_strain\n" + "\n".join(
    f"{i * 2e-7:.85f},{3e-3 * i + 1e-9:.80f},{4e-8 * i:.85f}" for i in range(1, ROWS + 1))).encode()
JOB = {"parameters": {"em_gpa": {"lower": 5, "upper": 120}, "phi_b_deg": {"lower": 10, "upper": 50}},
       "optimizer": {"max_evaluations": 2}, "sample": {"preset": "tiny"}}


def memory_mib(pid: int, field: str = "VmRSS") -> float:
    """A process's memory from /proc: VmRSS (resident now) or VmHWM (resident at the most so far)."""
    return next(int(line.split()[1]) for line in open(f"/proc/{pid}/status") if line.startswith(field)) / 1024


def submissions_at_once(url: str, key: str, api_pid: int, count: int) -> None:
    """`count` clients submit at once, each three LARGEST_ACCEPTED files at σ3 = 1, 2, 3 MPa; /health is polled
    and the API's resident memory sampled throughout, then 5 s after the last answer."""
    import json

    before = memory_mib(api_pid)
    statuses, done, samples = [], threading.Event(), [before]

    def submit(k: int) -> None:
        files = [("tests", (f"specimen{k}_{p}MPa.csv", LARGEST_ACCEPTED, "text/csv")) for p in (1, 2, 3)]
        with httpx.Client(base_url=url, headers={"X-API-Key": key}, timeout=600) as client:
            response = client.post("/calibrations", files=files,
                                   data={"job": json.dumps({**JOB, "name": f"large-{k}"}),
                                         "confining_pressures_mpa": "1,2,3"})
            statuses.append(response.status_code)

    def sample() -> None:
        while not done.is_set():
            samples.append(memory_mib(api_pid))
            time.sleep(0.05)

    started = time.perf_counter()
    threads = [threading.Thread(target=submit, args=(k,)) for k in range(count)]
    sampler = threading.Thread(target=sample)
    sampler.start()
    for thread in threads:
        thread.start()
    latencies = []
    with httpx.Client(base_url=url, timeout=300) as client:
        while any(thread.is_alive() for thread in threads):
            polled = time.perf_counter()
            client.get("/health")
            latencies.append(time.perf_counter() - polled)
            time.sleep(0.02)
    elapsed = time.perf_counter() - started
    time.sleep(5.0)
    done.set()
    sampler.join()
    after = memory_mib(api_pid)
    latencies.sort()
    p99 = latencies[min(len(latencies) - 1, int(0.99 * len(latencies)))] if latencies else float("nan")
    print(f"{count} submissions at once, 3 files of {len(LARGEST_ACCEPTED) / 2**20:.2f} MiB ({ROWS} rows) each: "
          f"answers {sorted(statuses)} in {elapsed:.1f} s; /health n={len(latencies)} p99 {1000 * p99:.0f} ms, "
          f"max {1000 * latencies[-1]:.0f} ms; API resident {before:.0f} MB before, {max(samples):.0f} MB at the "
          f"most (+{(max(samples) - before) / count:.0f} MB a submission), {after:.0f} MB 5 s after")


def health_while(url: str, key: str, name: str, content: bytes) -> tuple[str, list[float]]:
    latencies: list[float] = []
    answered = threading.Event()
    outcome = []

    def send() -> None:
        with httpx.Client(base_url=url, headers={"X-API-Key": key}, timeout=300) as client:
            started = time.perf_counter()
            response = client.post("/lab-files/preview", files=[("tests", (name, content, "text/plain"))])
            outcome.append(f"{response.status_code} in {time.perf_counter() - started:.1f} s")
        answered.set()

    sender = threading.Thread(target=send)
    sender.start()
    with httpx.Client(base_url=url, timeout=300) as client:
        while not latencies or not answered.is_set():  # at least one poll, however fast the answer
            started = time.perf_counter()
            client.get("/health")
            latencies.append(time.perf_counter() - started)
            time.sleep(0.02)
    sender.join()
    return outcome[0], sorted(latencies)


def main() -> None:
    directory = Path(tempfile.mkdtemp(prefix="lab_file_stalls_"))
    environment = service_environment(directory, directory / "packings", PYTHONPATH=str(args.root),
                                      **UNLIMITED_RATES)
    engine = create_database_engine(environment["DEMCAL_DATABASE_URL"])
    with create_session_factory(engine).begin() as session:
        key = create_key(session, "lab-a")
    engine.dispose()
    port = free_port()
    os.chdir(args.root)  # `python -m` puts the working directory first on the API's path, before PYTHONPATH
    api = start("demcal.service", environment, directory / "api.log", "--port", str(port))
    try:
        url = f"http://127.0.0.1:{port}"
        wait_until_healthy(url, 120.0)
        for label, (name, content) in HOSTILE:
            outcome, latencies = health_while(url, key, name, content)
            p99 = latencies[min(len(latencies) - 1, int(0.99 * len(latencies)))]
            print(f"{label}: preview {outcome}; /health n={len(latencies)} p50 "
                  f"{1000 * latencies[len(latencies) // 2]:.0f} ms, p99 {1000 * p99:.0f} ms, "
                  f"max {1000 * latencies[-1]:.0f} ms")
        print(f"API peak resident memory: {memory_mib(api.pid, 'VmHWM'):.0f} MB")
        if args.submissions:
            submissions_at_once(url, key, api.pid, args.submissions)
    finally:
        api.terminate()
        api.wait(timeout=30)


if __name__ == "__main__":
    main()
