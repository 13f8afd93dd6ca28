"""A calibration at the small preset (1,615 spheres) over HTTP, on a loopback Dask cluster of two workers.

    nice -n 19 .venv/bin/python bench/small_dask_calibration.py            # about 1.5 h on 2 cores; resumable
    .venv/bin/python bench/small_dask_calibration.py --report              # the table from what is stored

The whole product on its main path, at the largest sample these 2-core machines calibrate: the lab tests are made
by Yade at a truth that no default was tuned on (bench/bayesian_benchmark.py's "dense"), each test on its own
packing (301, 311, …), as a lab's specimens are; they are sent to a real `demcal-api` as JSON, and a real
`demcal-worker` runs the bayesian method with every simulation a task of a Dask scheduler with two
single-threaded `dask worker` processes on loopback. The workers share one packing cache directory (what
docs/deployment.md asks of a cluster), so each packing is built once. The calibration fits UCS, triaxials at
σ3 = 1 and 10 MPa and a Brazilian disc's strength; then `POST /calibrations/{id}/predictions` predicts a
triaxial at σ3 = 5 MPa that the fit did not see, on the same cluster.

Resumable: the database, the lab tests and the job's id live under --out (var/bench-small-dask); a second run
starts the cluster, the API and the worker again, and the worker resumes the calibration by replay. The honest
floor (the truth's own R2 on the model's packing) is simulated in this process at the end, cached by content.
Results: docs/data/small_dask_calibration.json.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.bayesian_benchmark import SPECIMEN_SEED_STEP, TRUTHS  # noqa: E402
from bench.heldout import FREE_BOUNDS, THESIS_START  # noqa: E402
from bench.simulation_cache import CachedSimulations  # noqa: E402
from demcal.calibration import evaluate_microparameters  # noqa: E402
from demcal.curves import LabTest, TriaxialCurves  # noqa: E402
from demcal.labtests import BrazilianTest  # noqa: E402
from demcal.parameters import complete_microparameters  # noqa: E402
from demcal.presets import SAMPLE_PRESETS, LoadingProtocol  # noqa: E402
from devtools.processes import (  # noqa: E402
    create_api_key,
    free_port,
    service_environment,
    start,
    start_scheduler,
    start_worker,
    wait_until_healthy,
)

RESULTS = ROOT / "docs" / "data" / "small_dask_calibration.json"
TRUTH = "dense"
LAB_SEED = 301
PRESSURES_MPA = (0.0, 1.0, 10.0)
UNSEEN_PRESSURE_MPA = 5.0


def lab_tests(cache: CachedSimulations) -> dict:
    """The lab's tests at the truth, each on its own packing, as the API takes them; the unseen test apart."""
    truth = complete_microparameters(TRUTHS[TRUTH])
    pressures = [*PRESSURES_MPA, UNSEEN_PRESSURE_MPA]
    runs = cache.run_many([(truth, p, LAB_SEED + SPECIMEN_SEED_STEP * k) for k, p in enumerate(pressures)]
                          + [(truth, None, LAB_SEED + SPECIMEN_SEED_STEP * len(pressures))])
    failed = [r.failure for r in runs if r.failure]
    if failed:
        raise SystemExit(f"a lab test failed: {failed}")
    tests = [{"confining_pressure_mpa": p, **run.curves.to_lists()} for p, run in zip(pressures, runs, strict=False)]
    return {"tests": tests[:-1], "unseen": tests[-1:],
            "brazilian_tests": [{"tensile_strength_mpa": runs[-1].curves.tensile_strength_mpa}],
            "lab_diagnostics": [run.diagnostics for run in runs]}


def request(lab: dict, args) -> dict:
    return {
        "name": f"small, {TRUTH}, lab packings {LAB_SEED}+, Dask × 2",
        "tests": lab["tests"], "brazilian_tests": lab["brazilian_tests"],
        "parameters": {name: {"lower": low, "upper": high, "start": THESIS_START[name]}
                       for name, (low, high) in FREE_BOUNDS.items()},
        "optimizer": {"method": "bayesian", "batch_size": args.batch_size, "initial_points": args.initial_points,
                      "max_evaluations": args.max_evaluations, "scatter_points": args.scatter_points,
                      "seed": 0},
        "sample": {"preset": "small"},
    }


class Cluster:
    """A scheduler, two single-threaded Dask workers sharing one packing cache, the API and a demcal worker."""

    def __init__(self, out: Path):
        self.out, self.processes = out, []

    def __enter__(self) -> "Cluster":
        self.address, scheduler = start_scheduler(self.out)
        self.processes.append(scheduler)
        self.processes += [start_worker(self.address, self.out, name, self.out / "shared-packings",
                                        DEMCAL_SIMULATION_TIMEOUT_S="7200") for name in ("a", "b")]
        self.environment = service_environment(self.out, self.out / "shared-packings",
                                               DEMCAL_DASK_SCHEDULER=self.address)
        key_file = self.out / "api_key"
        if not key_file.exists():
            key_file.write_text(create_api_key(self.environment, "bench"))
        self.api_key = key_file.read_text().strip()
        api_port = free_port()
        self.url = f"http://127.0.0.1:{api_port}"
        self.processes.append(start("demcal.service", self.environment, self.out / "api.log", "--port", str(api_port)))
        self.processes.append(start("demcal.worker", self.environment, self.out / "worker.log"))
        wait_until_healthy(self.url)
        return self

    def __exit__(self, *exc) -> None:
        for process in reversed(self.processes):
            process.terminate()
        for process in self.processes:
            try:
                process.wait(timeout=60)
            except subprocess.TimeoutExpired:
                process.kill()


def wait_for(client: httpx.Client, location: str, what: str) -> dict:
    """The job at `location` once it has ended (a sensitivity job's answer holds its summary under "job")."""
    last = None
    while True:
        answer = client.get(location).json()
        job = answer.get("job", answer)
        if job["status"] not in ("queued", "running"):
            return answer
        progress = (job["status"], job.get("evaluations_done"), job.get("best_r2"))
        if progress != last:
            print(f"{time.strftime('%H:%M:%S')} {what}: {progress}", flush=True)
            last = progress
        time.sleep(10.0)


def honest_floor(cache: CachedSimulations, lab: dict) -> float | None:
    """The truth's own R2 against these lab tests on the model's packing (seed 1), simulated as the calibration
    simulates (its strain limit follows the lab's longest curve)."""
    tests = [LabTest(t["confining_pressure_mpa"], TriaxialCurves.from_lists(
        t["axial_strain"], t["deviatoric_stress_mpa"], t["volumetric_strain"])) for t in lab["tests"]]
    discs = [BrazilianTest(d["tensile_strength_mpa"]) for d in lab["brazilian_tests"]]
    loading = LoadingProtocol.for_lab_strain(max(float(t.curves.axial_strain[-1]) for t in tests))
    floor_cache = CachedSimulations(cache.directory, SAMPLE_PRESETS["small"], loading, parallel=2)
    return evaluate_microparameters(tests, floor_cache.simulator(1), complete_microparameters(TRUTHS[TRUTH]), {}, 0,
                                    simulated_tests=discs).r2


def run(args) -> dict:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cache = CachedSimulations(out / "simulations", SAMPLE_PRESETS["small"], parallel=2)
    lab_file = out / "lab.json"
    if not lab_file.exists():
        lab_file.write_text(json.dumps(lab_tests(cache)))
    lab = json.loads(lab_file.read_text())
    state_file = out / "state.json"
    state = json.loads(state_file.read_text()) if state_file.exists() else {}
    started = time.monotonic()
    with Cluster(out) as cluster, httpx.Client(base_url=cluster.url, timeout=60.0,
                                               headers={"X-API-Key": cluster.api_key}) as client:
        if "calibration" not in state:
            response = client.post("/calibrations", json=request(lab, args))
            response.raise_for_status()
            state["calibration"] = response.headers["location"]
            state["submission"] = response.json()
            state_file.write_text(json.dumps(state))
        calibration = wait_for(client, state["calibration"], "calibration")
        if calibration["status"] == "succeeded" and "prediction" not in state:
            response = client.post(f"{state['calibration']}/predictions",
                                   json={"tests": lab["unseen"], "draws": args.draws})
            response.raise_for_status()
            state["prediction"] = response.headers["location"]
            state_file.write_text(json.dumps(state))
        prediction = wait_for(client, state["prediction"], "prediction") if "prediction" in state else None
        evaluations = client.get(f"{state['calibration']}/evaluations").json()["items"]
        best = client.get(f"{state['calibration']}/best").json()
    state.setdefault("wall_s", []).append(time.monotonic() - started)
    state_file.write_text(json.dumps(state))
    return {"truth": TRUTHS[TRUTH], "bounds": FREE_BOUNDS, "settings": request(lab, args)["optimizer"],
            "floor_r2": honest_floor(cache, lab), "calibration": calibration,
            "prediction": prediction["prediction"] if prediction else None,
            "prediction_job": {k: prediction["job"][k] for k in ("status", "elapsed_s", "simulation_cpu_seconds")}
            if prediction else None,
            "evaluations": [_scalars_of(e) for e in evaluations], "best_evaluation": best["evaluation_index"],
            "lab_diagnostics": [_scalars(d) for d in lab["lab_diagnostics"]]}


def _scalars(mapping: dict) -> dict:
    return {k: v for k, v in mapping.items() if not isinstance(v, (list, dict))}


def _scalars_of(evaluation: dict) -> dict:
    """An evaluation without its curves: what the report reads."""
    return {**_scalars(evaluation), "parameters": evaluation["parameters"],
            "optimizer_fields": evaluation["optimizer_fields"],
            "tests": [{**_scalars(t), "diagnostics": _scalars(t["diagnostics"])} for t in evaluation["tests"]]}


def report(document: dict) -> str:
    """The calibration's figures: wall, CPU, rounds to the floor, the intervals against the truth, the prediction."""
    calibration, truth = document["calibration"], document["truth"]
    intervals = calibration["uncertainty"]["posterior"]["intervals"]
    to_floor = next((e for e in sorted(document["evaluations"], key=lambda e: e["index"])
                     if e["r2"] is not None and e["r2"] <= document["floor_r2"]), None)
    lines = [f"{calibration['status']} ({calibration['status_reason']}): {calibration['evaluations_done']} evaluations "
             f"in {calibration['elapsed_s'] / 3600:.2f} h, {calibration['simulation_cpu_seconds'] / 3600:.2f} CPU-h of "
             f"simulation; best R2 {calibration['best_r2']:.3f}, the truth's own {document['floor_r2']:.3f}"
             + (f", reached at evaluation {to_floor['index'] + 1} (round {to_floor['optimizer_fields']['round'] + 1:g})"
                if to_floor else ""), "", "| parameter | truth | best | 50 % interval | 90 % interval |",
             "|---|---|---|---|---|"]
    for name, value in truth.items():
        cells = []
        for level in ("50", "90"):
            i = intervals[name][level]
            covers = "covers" if i["lower"] <= value <= i["upper"] else "**misses**"
            cells.append(f"{i['lower']:.3g}–{i['upper']:.3g} ({100 * i['share_of_bounds']:.0f} %), {covers}")
        lines.append(f"| {name} | {value:g} | {calibration['best_parameters'][name]:.3g} | {' | '.join(cells)} |")
    for test in (document["prediction"] or {}).get("tests", []):
        peaks, band = test["simulated_peaks_mpa"], test["band_mpa"]
        lines += ["", f"Unseen σ3 = {test['confining_pressure_mpa']:g} MPa: lab peak "
                  f"{test['lab_peak_deviatoric_stress_mpa']:.1f} MPa, draws {min(peaks):.1f}–{max(peaks):.1f}, 95 % "
                  f"band {band[0]:.1f}–{band[1]:.1f}: lab {'inside' if test['lab_within_band'] else 'outside'}"]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default=str(ROOT / "var" / "bench-small-dask"))
    parser.add_argument("--max-evaluations", type=int, default=16)
    parser.add_argument("--batch-size", type=int, default=4)
    parser.add_argument("--initial-points", type=int, default=8)
    parser.add_argument("--scatter-points", type=int, default=1)
    parser.add_argument("--draws", type=int, default=4)
    parser.add_argument("--report", action="store_true")
    args = parser.parse_args()
    if not args.report:
        RESULTS.write_text(json.dumps(run(args), indent=1))
    print(report(json.loads(RESULTS.read_text())))


if __name__ == "__main__":
    main()
