"""The soak (issue 24, item 5): calibrations that go on while their workers, a Dask worker and the database are
killed, each of which must end exactly as an uninterrupted run of the same request.

    .venv/bin/python bench/soak.py                      # the hour: every backend × executor, a kill every 120 s
    .venv/bin/python bench/soak.py --duration-s 240 --kill-every-s 60 --backends sqlite --executors local

Each cell (a backend × an executor) gets an equal share of --duration-s. In a cell, real processes: the API
(`demcal.service`), two workers (`demcal.worker`, one simulation at a time, a 6 s lease), on Dask a scheduler and
two single-threaded `dask worker`s on loopback; on PostgreSQL a server of its own (devtools/postgres.py). A round of
CALIBRATIONS (GSA and bayesian, real Yade on the pipeline tests' 164-sphere sample, one lab test at σ3 = 1 MPa made
by Yade with Table 3.2) is submitted over HTTP; when it has finished, the next, until the cell's time is up (the
last round is let finish). Meanwhile, every --kill-every-s, a kill -9 of a worker (the one simulating, if any; it is
started again at once, as a supervisor would), on Dask alternately of a Dask worker (started again 5 s later); on
PostgreSQL, one restart of the server in the middle of the cell (--db-down-s without a server). A poller asks
`/health` and `GET /calibrations/{id}` of every calibration in flight each second.

What it measures, per cell (the goal is 0 for all but kills and requests):
- kills survived, by kind, and workers that exited without being killed;
- requests served, and failures by status: any answer but 2xx, or no answer, except a 503 between the database
  going down and 10 s after it is back;
- mismatches: finished calibrations whose history (per run and run index, each evaluation's parameters and R2; the
  accepted points; status, reason, best R2 and parameters, evaluations done) differs from the uninterrupted
  reference of its request (simulated once into --out/references.json, by the same code without kills);
- evaluations simulated twice: every Yade run seen under the cell's folder (/proc, sampled every 0.2 s) is either
  stored (one per evaluation: one σ3, one packing) or was killed by the soak (it ran under the process killed);
  any other ran for nothing and its evaluation was, or will be, simulated again. On Dask, a killed demcal worker's
  run is the cluster's and runs on, unread: up to one such run per kill is counted apart, as abandoned, not as
  simulated twice. Plus an evaluation that the workers' logs report stored twice;
- orphaned Yade processes: a killed process's Yade still alive 10 s after the kill, or any left at the cell's end.

Restartable: the lab curve, the packing and the references stay in --out and are reused; a run interrupted leaves
its finished cells in --out/<stamp>/cells.json, and `--resume <stamp>` runs only the cells missing there. Results:
docs/data/soak_<date>.json (soak_<date>_trial<N>s.json under an hour), and a markdown summary on stdout.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from datetime import date, datetime
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from sqlalchemy import select  # noqa: E402

from demcal.parameters import complete_microparameters  # noqa: E402
from demcal.storage.database import create_database_engine, create_session_factory, upgrade_database  # noqa: E402
from demcal.storage.models import AcceptedPoint, Evaluation, Job  # noqa: E402
from demcal.worker.simulator import YadeSimulator  # noqa: E402
from devtools.processes import (  # noqa: E402
    UNLIMITED_RATES,
    create_api_key,
    free_port,
    service_environment,
    start,
    wait_until_healthy,
)
from tests.samples import PIPELINE_SAMPLE, PIPELINE_SAMPLE_REQUEST  # noqa: E402

DASK = str(Path(sys.executable).with_name("dask"))
PARAMETERS = {"em_gpa": {"lower": 5, "upper": 120, "start": 38.9}, "phi_b_deg": {"lower": 10, "upper": 50}}
CALIBRATIONS = {
    "gsa-seed-1": {"max_evaluations": 4, "seed": 1},
    "gsa-seed-2": {"max_evaluations": 4, "seed": 2},
    "bayesian-q2": {"method": "bayesian", "batch_size": 2, "initial_points": 2, "scatter_points": 0,
                    "max_evaluations": 4, "seed": 3},
}
SIMULATIONS_PER_EVALUATION = 1  # one lab test, one packing
OUTAGE_GRACE_S, ORPHAN_WAIT_S, LAST_ROUND_LIMIT_S = 10.0, 10.0, 900.0
EVALUATION_LINE = re.compile(r"calibration (\d+): evaluation \d+ \(run (\d+) #(\d+)\)")


def request_body(name: str, lab_test: dict) -> dict:
    return {"name": name, "tests": [lab_test], "parameters": PARAMETERS, "optimizer": CALIBRATIONS[name],
            "sample": PIPELINE_SAMPLE_REQUEST}


def lab_test(out: Path) -> dict:
    """σ3 = 1 MPa by Yade at Table 3.2, cached in --out (its packing too, for every process of the soak)."""
    path = out / "lab_1MPa.json"
    if not path.exists():
        simulator = YadeSimulator(PIPELINE_SAMPLE, work_dir=out / "work", packing_cache_dir=out / "packings")
        (outcome,) = simulator(complete_microparameters({}), [1.0])
        assert outcome.failure is None, outcome.log_tail
        path.write_text(json.dumps({"confining_pressure_mpa": 1.0, **outcome.curves.to_lists()}))
    return json.loads(path.read_text())


def history(sessions, calibration_id: int) -> dict:
    """What must not depend on kills: by run and run index (a bayesian round's points finish in any order)."""
    with sessions() as session:
        evaluations = session.scalars(select(Evaluation).where(Evaluation.job_id == calibration_id)).all()
        accepted = session.scalars(select(AcceptedPoint).where(AcceptedPoint.job_id == calibration_id)).all()
        job = session.get(Job, calibration_id)
        key = {e.index: [e.run, e.run_index] for e in evaluations}
        found = {
            "evaluations": sorted([e.run, e.run_index, e.parameters, e.r2] for e in evaluations),
            "accepted": sorted([a.run, a.index, key.get(a.evaluation_index), a.parameters, a.r2] for a in accepted),
            "final": [job.status, job.status_reason, job.best_r2, job.best_parameters, job.evaluations_done],
        }
    return json.loads(json.dumps(found))


def proc_stat(pid: int) -> tuple[int, int] | None:
    """(parent pid, start time) of a live process."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return int(fields[1]), int(fields[19])


def descends_from(pid: int, ancestor: int) -> bool:
    while pid > 1:
        if pid == ancestor:
            return True
        stat = proc_stat(pid)
        if stat is None:
            return False
        pid = stat[0]
    return False


class YadeWatch(threading.Thread):
    """Every Yade run under `directory`, as (pid, start time), sampled every 0.2 s (a run lasts seconds)."""

    def __init__(self, directory: Path):
        super().__init__(daemon=True)
        self.directory, self.seen, self.alive, self.done = directory, set(), {}, threading.Event()

    def live(self) -> dict[tuple[int, int], int]:
        found = {}
        for entry in Path("/proc").iterdir():
            if entry.name.isdigit():
                try:
                    command = (entry / "cmdline").read_bytes().decode(errors="replace")
                except OSError:
                    continue
                stat = proc_stat(int(entry.name)) if "triaxial.py" in command and str(self.directory) in command \
                    else None
                if stat is not None:
                    found[(int(entry.name), stat[1])] = int(entry.name)
        return found

    def run(self) -> None:
        while not self.done.wait(0.2):
            self.alive = self.live()
            self.seen |= set(self.alive)


class Poller(threading.Thread):
    """/health and each calibration in flight, once a second; answers counted by status."""

    def __init__(self, url: str, api_key: str, ids: set[int]):
        super().__init__(daemon=True)
        self.url, self.headers, self.ids, self.done = url, {"X-API-Key": api_key}, ids, threading.Event()
        self.answers: list[tuple[float, str, str]] = []  # (time, path, status or error)

    def run(self) -> None:
        with httpx.Client(base_url=self.url, headers=self.headers, timeout=30.0) as client:
            while not self.done.wait(1.0):
                for path in ["/health", *(f"/calibrations/{i}" for i in sorted(self.ids))]:
                    try:
                        self.answers.append((time.time(), path, str(client.get(path).status_code)))
                    except httpx.HTTPError as error:
                        self.answers.append((time.time(), path, type(error).__name__))


def dask_process(log: Path, *arguments: str, **environment: str) -> subprocess.Popen:
    with open(log, "ab") as handle:
        return subprocess.Popen([DASK, *arguments], stdout=handle, stderr=subprocess.STDOUT,
                                env={**os.environ, **environment})


class Cell:
    """One backend × executor: its database, API, workers and cluster, and what happened to them."""

    def __init__(self, directory: Path, out: Path, backend: str, executor: str, postgres, workers: int = 2):
        self.directory, self.backend, self.executor, self.postgres = directory, backend, executor, postgres
        directory.mkdir(parents=True)
        self.kills, self.unexpected_exits, self.orphans, self.mismatches = Counter(), [], [], []
        self.killed_yade: set = set()
        self.abandoned_at_most = 0
        self.outages: list[tuple[float, float]] = []
        self._pending_orphan_checks: list[tuple[float, set]] = []
        self._logs = 0
        overrides = {"DEMCAL_LEASE_S": "6", "DEMCAL_MAX_PARALLEL_SIMULATIONS": "1", **UNLIMITED_RATES}
        self.dask: dict[str, subprocess.Popen | float] = {}
        self.out = out
        if executor == "dask":
            port = free_port()
            self.scheduler_address = f"tcp://127.0.0.1:{port}"
            self.scheduler = dask_process(directory / "scheduler.log", "scheduler", "--host", "127.0.0.1", "--port",
                                          str(port), "--no-dashboard")
            overrides["DEMCAL_DASK_SCHEDULER"] = self.scheduler_address
            for name in ("a", "b"):
                self.dask[name] = self._start_dask_worker(name)
        url = None
        if backend == "postgresql":
            url = postgres.create_database(f"soak_{directory.name.replace('-', '_')}")
            upgrade_database(url)
        self.environment = service_environment(directory, out / "packings", url, **overrides)
        self.engine = create_database_engine(self.environment["DEMCAL_DATABASE_URL"])
        self.sessions = create_session_factory(self.engine)
        self.api_key = create_api_key(self.environment, "soak")
        port = free_port()
        self.url = f"http://127.0.0.1:{port}"
        self.api = start("demcal.service", self.environment, directory / "api.log", "--port", str(port))
        self.workers = [self._start_worker() for _ in range(workers)]
        wait_until_healthy(self.url)
        self.yade = YadeWatch(directory)
        self.yade.start()

    def _start_worker(self) -> subprocess.Popen:
        self._logs += 1
        return start("demcal.worker", self.environment, self.directory / f"worker-{self._logs}.log")

    def _start_dask_worker(self, name: str) -> subprocess.Popen:
        return dask_process(self.directory / f"dask-{name}.log", "worker", self.scheduler_address, "--nthreads", "1",
                            "--no-nanny", "--no-dashboard", "--host", "127.0.0.1", "--name", name,
                            DEMCAL_WORK_DIR=str(self.directory / f"dask-{name}" / "work"),
                            DEMCAL_PACKING_CACHE_DIR=str(self.out / "packings"))

    def _kill(self, process: subprocess.Popen, kind: str) -> None:
        """kill -9; the Yade runs it was the ancestor of are counted as killed by the soak and checked for orphans.
        A demcal worker's runs on Dask are the cluster's, not its children: they run on, and the one the victim
        was waiting for (at most one: one simulation at a time) ends unread and is simulated again by the worker
        that reclaims the evaluation. Such kills are counted apart (`cluster_runs_abandoned_at_most`)."""
        live = self.yade.live()
        victims = {key for key, pid in live.items() if descends_from(pid, process.pid)}
        if kind == "worker" and self.executor == "dask" and live:
            self.abandoned_at_most += 1
        process.kill()
        process.wait()
        self.kills[kind] += 1
        self.killed_yade |= victims
        self._pending_orphan_checks.append((time.monotonic() + ORPHAN_WAIT_S, victims))

    def kill_worker(self) -> None:
        live = list(self.yade.live().values())
        busy = [w for w in self.workers if any(descends_from(pid, w.pid) for pid in live)]
        victim = (busy or self.workers)[0]
        self._kill(victim, "worker")
        self.workers[self.workers.index(victim)] = self._start_worker()

    def kill_dask_worker(self) -> None:
        live = list(self.yade.live().values())
        running = {n: p for n, p in self.dask.items() if isinstance(p, subprocess.Popen)}
        busy = [n for n, p in running.items() if any(descends_from(pid, p.pid) for pid in live)]
        name = (busy or sorted(running))[0]
        self._kill(running[name], "dask worker")
        self.dask[name] = time.monotonic() + 5.0  # started again then

    def restart_database(self, down_s: float) -> None:
        went_down = time.time()
        self.postgres.restart(down_s)
        self.outages.append((went_down, time.time() + OUTAGE_GRACE_S))
        self.kills["postgresql restart"] += 1

    def supervise(self) -> None:
        """Workers that died unasked are counted and started again; Dask workers due are started; orphans."""
        for i, worker in enumerate(self.workers):
            if worker.poll() is not None:
                self.unexpected_exits.append(f"worker exited {worker.returncode} at {datetime.now():%H:%M:%S}")
                self.workers[i] = self._start_worker()
        for name, due in list(self.dask.items()):
            if isinstance(due, float) and time.monotonic() >= due:
                self.dask[name] = self._start_dask_worker(name)
        now = time.monotonic()
        for check in [c for c in self._pending_orphan_checks if c[0] <= now]:
            self._pending_orphan_checks.remove(check)
            self.orphans += sorted(set(self.yade.live()) & check[1])

    def stop(self) -> None:
        processes = [*self.workers, self.api, *(p for p in self.dask.values() if isinstance(p, subprocess.Popen))]
        processes += [self.scheduler] if self.executor == "dask" else []
        for process in processes:
            process.send_signal(signal.SIGTERM)
        for process in processes:
            try:
                process.wait(timeout=60)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        time.sleep(ORPHAN_WAIT_S)
        self.orphans += sorted(self.yade.live())
        self.yade.done.set()
        self.engine.dispose()

    def stored_twice(self) -> int:
        lines = Counter(match.groups() for log in self.directory.glob("worker-*.log")
                        for match in EVALUATION_LINE.finditer(log.read_text(errors="replace")))
        return sum(count - 1 for count in lines.values())

    def stored_simulations(self) -> int:
        with self.sessions() as session:
            return len(session.scalars(select(Evaluation.id)).all()) * SIMULATIONS_PER_EVALUATION


def submit_round(client: httpx.Client, lab: dict) -> dict[int, str]:
    ids = {}
    for name in CALIBRATIONS:
        response = client.post("/calibrations", json=request_body(name, lab))
        assert response.status_code == 202, response.text
        ids[response.json()["id"]] = name
    return ids


def run_cell(cell: Cell, lab: dict, seconds: float, kill_every_s: float | None, db_down_s: float,
             references: dict | None) -> dict:
    """Rounds of CALIBRATIONS for `seconds` under kills (none when kill_every_s is None); their histories."""
    started = time.monotonic()
    deadline = started + seconds
    kinds = ["worker", "dask worker"] if cell.executor == "dask" else ["worker"]
    next_kill = started + (kill_every_s or float("inf"))
    restart_at = started + seconds / 2 if cell.backend == "postgresql" and kill_every_s else float("inf")
    active: dict[int, str] = {}
    histories, names, finished = {}, {}, 0
    poller = Poller(cell.url, cell.api_key, set())
    poller.start()
    with httpx.Client(base_url=cell.url, headers={"X-API-Key": cell.api_key}, timeout=30.0) as client:
        while True:
            now = time.monotonic()
            if not active:
                if names and now >= deadline:
                    break
                active = submit_round(client, lab)
                names |= active
                poller.ids = poller.ids | set(active)  # a new set: the poller's thread iterates the old one
            if now >= next_kill and now < deadline:
                if kinds[sum(cell.kills[k] for k in kinds) % len(kinds)] == "worker":
                    cell.kill_worker()
                else:
                    cell.kill_dask_worker()
                next_kill += kill_every_s
            if now >= restart_at:
                restart_at = float("inf")
                cell.restart_database(db_down_s)
            cell.supervise()
            for calibration_id, name in list(active.items()):
                with cell.sessions() as session:
                    status = session.get(Job, calibration_id).status
                if status in ("queued", "running"):
                    continue
                del active[calibration_id]
                poller.ids = poller.ids - {calibration_id}
                finished += 1
                found = histories[calibration_id] = history(cell.sessions, calibration_id)
                if references is not None and found != references[name]:
                    cell.mismatches.append({"calibration": calibration_id, "request": name, "found": found,
                                            "reference": references[name]})
            if time.monotonic() > deadline + LAST_ROUND_LIMIT_S:
                break
            time.sleep(1.0)
    poller.done.set()
    poller.join()
    cell.stop()
    return {"seconds": round(time.monotonic() - started), "submitted": len(names), "finished": finished,
            "unfinished": sorted(active), "histories": histories, "names": names, "answers": poller.answers}


def references(out: Path, lab: dict) -> dict:
    """Each request's uninterrupted history: simulated once (SQLite, local, no kill), kept in --out."""
    path = out / "references.json"
    key = hashlib.sha256(json.dumps([request_body(n, lab) for n in CALIBRATIONS], sort_keys=True).encode()
                         ).hexdigest()[:16]
    cached = json.loads(path.read_text()) if path.exists() else {}
    if cached.get("key") != key:
        cell = Cell(out / f"reference-{key}-{datetime.now():%H%M%S}", out, "sqlite", "local", None)
        result = run_cell(cell, lab, 0.0, None, 0.0, None)
        assert not result["unfinished"], result["unfinished"]
        cached = {"key": key, "histories": {result["names"][i]: h for i, h in result["histories"].items()}}
        path.write_text(json.dumps(cached, indent=1))
    return cached["histories"]


def cell_figures(cell: Cell, result: dict) -> dict:
    failures, examples, served = Counter(), [], 0
    for at, path, answer in result["answers"]:
        served += answer.isdigit()
        in_outage = any(start <= at <= end for start, end in cell.outages)
        if not answer.startswith("2") and not (answer == "503" and in_outage):
            failures[answer] += 1
            examples.append(f"{datetime.fromtimestamp(at):%H:%M:%S} {path} {answer}")
    expected_503 = sum(1 for _, _, answer in result["answers"] if answer == "503") - failures["503"]
    started = len(cell.yade.seen)
    stored = cell.stored_simulations()
    killed = len(cell.killed_yade & cell.yade.seen)
    unstored = started - stored - killed
    return {
        "backend": cell.backend, "executor": cell.executor, "seconds": result["seconds"],
        "calibrations_submitted": result["submitted"], "calibrations_finished": result["finished"],
        "calibrations_unfinished": result["unfinished"], "kills": dict(cell.kills),
        "unexpected_worker_exits": cell.unexpected_exits, "requests_served": served,
        "answers_503_during_outage": expected_503, "failures_by_status": dict(failures), "failures": examples[:50],
        "outages": [[f"{datetime.fromtimestamp(t):%H:%M:%S}" for t in outage] for outage in cell.outages],
        "yade_runs": {"started": started, "stored": stored, "killed_by_soak": killed},
        # Runs neither stored nor killed: on the local executor each is an evaluation simulated twice; on Dask
        # up to cluster_runs_abandoned_at_most of them are the runs of killed demcal workers, which Dask finished.
        "runs_not_stored_nor_killed": unstored, "cluster_runs_abandoned_at_most": cell.abandoned_at_most,
        "simulated_twice": max(0, unstored - cell.abandoned_at_most) + cell.stored_twice(),
        "orphaned_yade": len(cell.orphans), "mismatches": cell.mismatches,
        "statuses": dict(Counter(h["final"][0] for h in result["histories"].values())),
    }


def markdown(cells: list[dict]) -> str:
    rows = ["| cell | s | calibrations finished | kills survived | unexpected exits | requests served | "
            "503 in outage | failures | Yade runs: started, stored, killed, abandoned on Dask (at most) | "
            "simulated twice | orphans | mismatches |", "|" + "---|" * 12]
    for c in cells:
        kills = ", ".join(f"{n} {k}" for k, n in c["kills"].items()) or "none"
        runs = c["yade_runs"]
        failures = ", ".join(f"{n}× {k}" for k, n in c["failures_by_status"].items()) or "0"
        rows.append(f"| {c['backend']} + {c['executor']} | {c['seconds']} | {c['calibrations_finished']}/"
                    f"{c['calibrations_submitted']} | {kills} | {len(c['unexpected_worker_exits'])} | "
                    f"{c['requests_served']} | {c['answers_503_during_outage']} | {failures} | "
                    f"{runs['started']}, {runs['stored']}, {runs['killed_by_soak']}, "
                    f"{c['cluster_runs_abandoned_at_most']} | "
                    f"{c['simulated_twice']} | {c['orphaned_yade']} | {len(c['mismatches'])} |")
    return "\n".join(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration-s", type=float, default=3600.0, help="all cells together")
    parser.add_argument("--kill-every-s", type=float, default=120.0)
    parser.add_argument("--db-down-s", type=float, default=5.0, help="PostgreSQL's restart: seconds down")
    parser.add_argument("--backends", nargs="+", choices=("sqlite", "postgresql"), default=["sqlite", "postgresql"])
    parser.add_argument("--executors", nargs="+", choices=("local", "dask"), default=["local", "dask"])
    parser.add_argument("--out", type=Path, default=ROOT / "var" / "soak")
    parser.add_argument("--resume", metavar="STAMP", help="a run folder under --out: run only its missing cells")
    args = parser.parse_args()
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    run_dir = out / (args.resume or f"{datetime.now():%Y%m%d-%H%M%S}")
    run_dir.mkdir(exist_ok=True)
    done_path = run_dir / "cells.json"
    done = json.loads(done_path.read_text()) if done_path.exists() else []
    lab = lab_test(out)
    reference = references(out, lab)
    todo = [(b, e) for b in args.backends for e in args.executors
            if not any(c["backend"] == b and c["executor"] == e for c in done)]
    postgres = None
    if "postgresql" in [b for b, _ in todo]:
        from devtools.postgres import PostgresServer
        postgres = PostgresServer()
    try:
        for backend, executor in todo:
            cell = Cell(run_dir / f"{backend}-{executor}", out, backend, executor, postgres)
            result = run_cell(cell, lab, args.duration_s / len(args.backends) / len(args.executors),
                              args.kill_every_s, args.db_down_s, reference)
            done.append(cell_figures(cell, result))
            done_path.write_text(json.dumps(done, indent=1))
    finally:
        if postgres is not None:
            postgres.stop()
    label = "" if args.duration_s >= 3600 else f"_trial{args.duration_s:.0f}s"
    report = {"date": f"{date.today()}", "duration_s": args.duration_s, "kill_every_s": args.kill_every_s,
              "db_down_s": args.db_down_s, "cpus": os.cpu_count(), "calibrations": CALIBRATIONS, "cells": done}
    (ROOT / "docs" / "data" / f"soak_{date.today():%Y%m%d}{label}.json").write_text(json.dumps(report, indent=1))
    print(markdown(done))


if __name__ == "__main__":
    main()
