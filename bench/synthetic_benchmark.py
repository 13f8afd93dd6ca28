"""The thesis's synthetic benchmark (Table 4.1), through the real service.

    .venv/bin/python bench/synthetic_benchmark.py --preset tiny --seeds 419303 1 2 --max-evaluations 120

1. "Experimental" curves: Yade with Table 3.2's microparameters at σ3 = 1, 5, 10 MPa.
2. An API and a worker process on the benchmark's own SQLite file
   (var/bench-<preset>/demcal.db); one calibration of (φb, t, Em) per seed from
   the thesis's x0 = (31.4°, 9.0 MPa, 38.9 GPa) within φb 10–50°, t 1–15 MPa,
   Em 5–120 GPa, qv 2.2, qa −5, T0 10, stop at R2 ≤ 2e-4 or the evaluation cap.
3. Rows for docs/benchmarks.md: evaluations until R2 ≤ 2e-4 and ≤ 1e-3, wall and
   Yade CPU time, recovered parameters and their relative errors.

`--pre-peak-fraction 0.8` runs the same calibrations scored with demcal's
pre-peak variant of R2 (curves up to 80 % of the lab's peak strain, plus the
peak stress). `--report` prints the rows as they stand, from the same arguments, without
running anything. Resumable: everything lives in that SQLite file. Run the same command again
after an interruption; calibrations already submitted are not submitted again,
and the worker resumes an interrupted one by replaying its stored evaluations.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from demcal.parameters import complete_microparameters  # noqa: E402
from demcal.statuses import FINISHED_JOB_STATUSES  # noqa: E402
from demcal.storage.database import (  # noqa: E402
    create_database_engine,
    create_session_factory,
    upgrade_database,
)
from demcal.storage.keys import create_key  # noqa: E402
from demcal.worker.synthetic import read_curves_csv  # noqa: E402
from devtools.processes import start, wait_until_healthy  # noqa: E402

TRUTH = complete_microparameters({})
FREE = {"phi_b_deg": (10.0, 50.0, 31.4), "t_mpa": (1.0, 15.0, 9.0), "em_gpa": (5.0, 120.0, 38.9)}
PRESSURES = (1.0, 5.0, 10.0)


def lab_tests(preset: str, directory: Path, environment: dict) -> list[dict]:
    csv_dir = directory / "lab"
    if not all((csv_dir / f"synthetic_{preset}_{p:g}MPa.csv").exists() for p in PRESSURES):
        subprocess.run([sys.executable, "-m", "demcal.worker.synthetic", "--preset", preset, "--sigma3",
                        *map(str, PRESSURES), "--out", str(csv_dir)], env=environment, check=True, cwd=ROOT)
    return [read_curves_csv(csv_dir / f"synthetic_{preset}_{p:g}MPa.csv", p) for p in PRESSURES]


def row(client: httpx.Client, calibration: dict, first_evaluations: int | None = None) -> dict:
    """The benchmark's row for a calibration; with `first_evaluations`, as if it had stopped after that many."""
    evaluations, after = [], -1
    while True:
        page = client.get(f"/calibrations/{calibration['id']}/evaluations",
                          params={"after": after, "limit": 500}).json()
        evaluations += page["items"]
        if page["next_after"] is None:
            break
        after = page["next_after"]
    truncated = first_evaluations is not None and len(evaluations) > first_evaluations
    evaluations = evaluations[:first_evaluations]
    scored = [e for e in evaluations if e["r2"] is not None]
    best_evaluation = min(scored, key=lambda e: e["r2"]) if scored else None

    def first_at_or_below(threshold):
        hits = [e["index"] + 1 for e in evaluations if e["r2"] is not None and e["r2"] <= threshold]
        return hits[0] if hits else None

    best = best_evaluation["parameters"] if best_evaluation else {}
    return {
        "calibration_id": calibration["id"],
        "status": calibration["status"],
        "status_reason": f"first {first_evaluations} evaluations" if truncated else calibration["status_reason"],
        "evaluations": len(evaluations),
        "evaluations_to_2e-4": first_at_or_below(2e-4),
        "evaluations_to_1e-3": first_at_or_below(1e-3),
        "evaluations_to_1e-2": first_at_or_below(1e-2),  # the noise floor of these samples (bench/landscape.py)
        "wall_seconds": None if truncated else calibration["elapsed_s"],
        "yade_cpu_seconds": sum(t["diagnostics"].get("cpu_seconds", 0.0) for e in evaluations for t in e["tests"]),
        "best_r2": best_evaluation["r2"] if best_evaluation else None,
        "best_parameters": best,
        "relative_errors": {name: abs(best[name] - TRUTH[name]) / TRUTH[name] for name in best},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="tiny")
    parser.add_argument("--seeds", type=int, nargs="+", default=[419303, 1, 2])
    parser.add_argument("--max-evaluations", type=int, default=120)
    parser.add_argument("--pre-peak-fraction", type=float,
                        help="score with demcal's pre-peak variant of R2 (objective.pre_peak_fraction)")
    parser.add_argument("--port", type=int, default=8765)
    parser.add_argument("--report", action="store_true",
                        help="print the rows of the calibrations already submitted, starting no worker")
    parser.add_argument("--first-evaluations", type=int,
                        help="with --report: rows as if each calibration had stopped after this many evaluations")
    args = parser.parse_args()
    directory = ROOT / "var" / f"bench-{args.preset}"
    directory.mkdir(parents=True, exist_ok=True)
    database_url = f"sqlite:///{directory / 'demcal.db'}"
    create_database_engine(database_url).dispose()
    upgrade_database(database_url)
    environment = {**os.environ, "DEMCAL_DATABASE_URL": database_url, "DEMCAL_WORK_DIR": str(directory / "work"),
                   "DEMCAL_PACKING_CACHE_DIR": str(ROOT / "var" / "packings"), "DEMCAL_LEASE_S": "20"}
    key_file = directory / "api-key"
    if not key_file.exists():
        with create_session_factory(create_database_engine(database_url)).begin() as session:
            key_file.write_text(create_key(session, "benchmark"))
    tests = lab_tests(args.preset, directory, environment)

    url = f"http://127.0.0.1:{args.port}"
    api = start("demcal.service", environment, directory / "api.log", "--port", str(args.port))
    worker = None if args.report else start("demcal.worker", environment, directory / "worker.log")
    try:
        wait_until_healthy(url)
        with httpx.Client(base_url=url, headers={"X-API-Key": key_file.read_text()}, timeout=60.0) as client:
            listed = client.get("/calibrations", params={"page_size": 100}).json()["items"]
            existing = {c["name"]: c["id"] for c in listed}
            ids = []
            for seed in args.seeds:
                name = f"bench {args.preset} seed {seed} max {args.max_evaluations}"
                if args.pre_peak_fraction is not None:
                    name += f" pre-peak {args.pre_peak_fraction:g}"
                if name not in existing and args.report:
                    raise SystemExit(f"no calibration named {name!r} in {database_url}")
                if name not in existing:
                    existing[name] = client.post("/calibrations", json={
                        "name": name, "tests": tests,
                        "parameters": {n: {"lower": lo, "upper": hi, "start": x0} for n, (lo, hi, x0) in FREE.items()},
                        "optimizer": {"seed": seed, "max_evaluations": args.max_evaluations},
                        "objective": {"pre_peak_fraction": args.pre_peak_fraction},
                        "sample": {"preset": args.preset},
                    }).raise_for_status().json()["id"]
                ids.append(existing[name])
            while True:
                calibrations = [client.get(f"/calibrations/{i}").json() for i in ids]
                rows = [row(client, c, args.first_evaluations) | {"seed": seed}
                        for c, seed in zip(calibrations, args.seeds, strict=True)]
                if not args.report:
                    (directory / "results.json").write_text(json.dumps(rows, indent=2))
                print(" | ".join(f"#{c['id']} {c['status']} {c['evaluations_done']} best {c['best_r2']}"
                                 for c in calibrations), flush=True)
                if args.report or all(c["status"] in FINISHED_JOB_STATUSES for c in calibrations):
                    break
                time.sleep(30)
    finally:
        for process in filter(None, (worker, api)):
            process.send_signal(signal.SIGTERM)
            process.wait(timeout=60)
    print(markdown(rows))


def markdown(rows: list[dict]) -> str:
    def number(value, pattern):
        return "—" if value is None else format(value, pattern)

    lines = ["| seed | status | evaluations | to R2 ≤ 1e-2 | to R2 ≤ 1e-3 | to R2 ≤ 2e-4 | best R2·1e5 | φb ° (err) "
             "| t MPa (err) | Em GPa (err) | wall h | Yade CPU h |", "|---" * 12 + "|"]
    for r in rows:
        p, e = r["best_parameters"], r["relative_errors"]
        cells = [f"{p[n]:.2f} ({100 * e[n]:.1f} %)" if n in p else "—" for n in ("phi_b_deg", "t_mpa", "em_gpa")]
        lines.append(f"| {r['seed']} | {r['status_reason'] or r['status']} | {r['evaluations']} "
                     f"| {number(r['evaluations_to_1e-2'], 'd')} "
                     f"| {number(r['evaluations_to_1e-3'], 'd')} "
                     f"| {number(r['evaluations_to_2e-4'], 'd')} "
                     f"| {number(r['best_r2'] and r['best_r2'] * 1e5, '.2f')} "
                     f"| {' | '.join(cells)} | {number(r['wall_seconds'] and r['wall_seconds'] / 3600, '.2f')} "
                     f"| {r['yade_cpu_seconds'] / 3600:.2f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
