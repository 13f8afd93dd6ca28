"""Simulations per hour: the same job on the local executor and on a local Dask cluster of 1 and 2 workers.

    .venv/bin/python bench/throughput.py            # 2 runs × 3 evaluations × σ3 = 1, 5 MPa × 1 packing, tiny

The job is what a calibration's worker asks for: independent runs side by side,
each evaluation one simulator call with a simulation per test and replicate.
Every evaluation has its own microparameters (a small nudge of Table 3.2), so no
simulation of the job is the same as another; every executor runs the same job
(the same simulations: Yade caches nothing but the packing). It runs on

- the local executor (`worker.simulator.YadeSimulator`, the default) with 1 and
  2 simulations at once;
- a Dask cluster on loopback (real `dask scheduler` and `dask worker
  --nthreads 1` processes, `worker.dask_simulator.DaskSimulator`) of 1 and 2
  workers.

The packing is built once, before any timing, in one cache that every executor
reads (as the workers of one machine would), so the figures are simulation
throughput. Efficiency is the throughput over (workers × one worker's
throughput). This machine has 2 cores: 2 is the most either executor can use,
and the demcal worker, the scheduler and the OS share them. Results:
docs/data/throughput_<preset>.json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from demcal.parameters import complete_microparameters  # noqa: E402
from demcal.presets import SAMPLE_PRESETS  # noqa: E402
from demcal.worker.simulator import YadeSimulator  # noqa: E402
from devtools.processes import free_port  # noqa: E402

DASK = str(Path(sys.executable).with_name("dask"))


def job_points(runs: int, evaluations: int) -> list[list[dict[str, float]]]:
    """Per run, its evaluations' microparameters: Table 3.2 with Em nudged, different for every evaluation."""
    return [[complete_microparameters({"em_gpa": 38.9 * (1 + 1e-3 * (1 + run * evaluations + k))})
             for k in range(evaluations)] for run in range(runs)]


def run_job(simulator, points: list[list[dict]], pressures: list[float], replicates: int) -> dict:
    """The runs side by side, each calling the simulator once per evaluation; wall time and outcomes."""
    def one_run(run_points: list[dict]) -> list:
        return [outcome for microparameters in run_points
                for outcome in simulator(microparameters, pressures, replicates)]

    started = time.monotonic()
    with ThreadPoolExecutor(max_workers=len(points)) as pool:
        outcomes = [o for run in pool.map(one_run, points) for o in run]
    wall_s = time.monotonic() - started
    failed = [o.failure for o in outcomes if o.failure]
    if failed:
        raise RuntimeError(f"{len(failed)} simulations failed: {failed[0]}")
    return {"simulations": len(outcomes), "wall_s": wall_s,
            "simulations_per_hour": 3600.0 * len(outcomes) / wall_s,
            "cpu_seconds": sum(o.cpu_seconds or 0.0 for o in outcomes)}


class DaskCluster:
    """A scheduler and n single-threaded workers on loopback, sharing the machine's packing cache."""

    def __init__(self, workers: int, directory: Path, packing_cache: Path):
        import distributed

        port = free_port()
        self.address = f"tcp://127.0.0.1:{port}"
        self.processes = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                            "--no-dashboard"], stdout=subprocess.DEVNULL,
                                           stderr=subprocess.DEVNULL)]
        for k in range(workers):
            self.processes.append(subprocess.Popen(
                [DASK, "worker", self.address, "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1",
                 "--name", f"worker-{k}"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                env={**os.environ, "DEMCAL_WORK_DIR": str(directory / f"worker-{k}"),
                     "DEMCAL_PACKING_CACHE_DIR": str(packing_cache)}))
        self.client = distributed.Client(self.address, timeout=30, set_as_default=False)
        self.client.wait_for_workers(workers, timeout=120)

    def close(self) -> None:
        self.client.close()
        for process in reversed(self.processes):
            process.terminate()
            process.wait(timeout=60)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(SAMPLE_PRESETS), default="tiny")
    parser.add_argument("--runs", type=int, default=2, help="independent runs side by side")
    parser.add_argument("--evaluations", type=int, default=3, help="evaluations per run")
    parser.add_argument("--pressures", type=float, nargs="+", default=[1.0, 5.0], help="the tests' σ3, MPa")
    parser.add_argument("--replicates", type=int, default=1)
    args = parser.parse_args()
    from demcal.worker.dask_simulator import DaskSimulator

    sample = SAMPLE_PRESETS[args.preset]
    rows = []
    with tempfile.TemporaryDirectory(prefix="demcal-throughput-") as temporary:
        directory = Path(temporary)
        packings = directory / "packings"
        warm = YadeSimulator(sample, work_dir=directory / "warm", packing_cache_dir=packings)
        warm(complete_microparameters({}), args.pressures[:1], args.replicates)  # builds the packing(s)
        executors = [("local", 1), ("local", 2), ("dask", 1), ("dask", 2)]
        points = job_points(args.runs, args.evaluations)
        for executor, width in executors:
            if executor == "local":
                simulator = YadeSimulator(sample, work_dir=directory / f"local-{width}", packing_cache_dir=packings,
                                          max_parallel=width)
                row = run_job(simulator, points, args.pressures, args.replicates)
            else:
                cluster = DaskCluster(width, directory / f"dask-{width}", packings)
                try:
                    simulator = DaskSimulator(sample, warm.protocol, cluster.address, client=cluster.client)
                    row = run_job(simulator, points, args.pressures, args.replicates)
                finally:
                    cluster.close()
            rows.append({"executor": executor, "workers": width, **row})
            print(f"{executor} × {width}: {row['simulations']} simulations in {row['wall_s']:.0f} s, "
                  f"{row['simulations_per_hour']:.0f} per hour", flush=True)
    for row in rows:
        one = next(r for r in rows if r["executor"] == row["executor"] and r["workers"] == 1)
        row["efficiency"] = row["simulations_per_hour"] / (row["workers"] * one["simulations_per_hour"])
    out = ROOT / "docs" / "data" / f"throughput_{args.preset}.json"
    out.write_text(json.dumps({"preset": args.preset, "runs": args.runs, "evaluations_per_run": args.evaluations,
                               "pressures_mpa": args.pressures, "replicates": args.replicates,
                               "cores": os.cpu_count(), "rows": rows}, indent=1))
    print("| executor | workers (simulations at once) | simulations | wall | simulations per hour | efficiency | "
          "Yade CPU per simulation |\n|---|---|---|---|---|---|---|")
    for row in rows:
        print(f"| {row['executor']} | {row['workers']} | {row['simulations']} | {row['wall_s']:.0f} s | "
              f"{row['simulations_per_hour']:.0f} | {100 * row['efficiency']:.0f} % | "
              f"{row['cpu_seconds'] / row['simulations']:.1f} s |")


if __name__ == "__main__":
    main()
