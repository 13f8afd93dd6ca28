"""Early stopping: the Yade CPU of the same calibrations with and without it, and proof that nothing else changes.

    .venv/bin/python bench/early_stopping.py            # 3 truths × 120 GSA evaluations, σ3 = 1 MPa, tiny
    .venv/bin/python bench/early_stopping.py --report   # the table from what is stored, simulating nothing

For each optimizer seed s = seed, seed+1, … a held-out problem (bench/heldout.py:
truth number s, "lab" curves made on lab packing 101, the model on packing 1)
is calibrated twice by `demcal.calibration.calibrate` with real Yade: once with
`early_stopping` and once without. The run with it goes first, evaluation by
evaluation: its simulations stream and are killed once the bound proves the
evaluation rejected; a simulation that runs to its end is cached
(bench/simulation_cache.py), so the run without it, one evaluation behind,
runs for real only what the first one stopped. A simulation is deterministic
(tests/yade_scripts/test_triaxial.py), so the CPU measured for it counts in
both columns; every stopped simulation's CPU is measured where it was killed.

The two runs must propose the same points, accept the same ones and end on the
same best: the table says so per seed, and the command fails otherwise. Each
run's evaluations are appended to var/bench-early-stopping/, so an interrupted
benchmark resumes by replay. Results: docs/data/early_stopping_<preset>_….json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.heldout import FREE_BOUNDS, MODEL_FIRST_PACKING_SEED, THESIS_START, TRUTHS, truth_microparameters  # noqa: E402
from bench.simulation_cache import CachedSimulations  # noqa: E402
from demcal.calibration import CalibrationProblem, StoredEvaluation, calibrate, evaluate_microparameters  # noqa: E402
from demcal.curves import LabTest  # noqa: E402
from demcal.objective import ObjectiveSettings  # noqa: E402
from demcal.optimizer import OptimizerSettings  # noqa: E402
from demcal.presets import SAMPLE_PRESETS  # noqa: E402

LAB_PACKING_SEED = 101


class Lockstep:
    """The run without early stopping may simulate evaluation i only once the run with it has stored it."""

    def __init__(self):
        self.done = 0
        self.finished = False
        self.condition = threading.Condition()

    def advance(self, done: int | None = None, finished: bool = False) -> None:
        with self.condition:
            self.done = self.done + 1 if done is None else done
            self.finished = self.finished or finished
            self.condition.notify_all()

    def wait_for(self, index: int) -> None:
        with self.condition:
            self.condition.wait_for(lambda: self.done > index or self.finished)


def record_row(record) -> dict:
    return {"index": record.index, "parameters": record.parameters, "objective": record.r2,
            "objective_lower_bound": record.r2_lower_bound, "cpu_seconds": record.cpu_seconds,
            "failure": record.failure, "points": [None if o.curves is None else len(o.curves.axial_strain)
                                                 for o in record.outcomes]}


def run_seed(cache: CachedSimulations, truth: str, seed: int, args, print_lock: threading.Lock) -> dict:
    truth_values = truth_microparameters(truth)
    pressures = tuple(args.pressures)
    lab_runs = cache.run_many([(truth_values, p, LAB_PACKING_SEED) for p in pressures])
    lab_tests = [LabTest(p, run.curves) for p, run in zip(pressures, lab_runs, strict=True)]
    objective = ObjectiveSettings(pre_peak_fraction=args.pre_peak_fraction)
    simulator = cache.simulator(MODEL_FIRST_PACKING_SEED)
    truth_on_model = evaluate_microparameters(lab_tests, simulator, truth_values, {}, 0, objective=objective)
    problem = CalibrationProblem(lab_tests, dict(FREE_BOUNDS), dict(THESIS_START), objective=objective,
                                 max_consecutive_failures=args.max_evaluations)
    lockstep = Lockstep()
    runs: dict[bool, dict] = {}

    def one_run(early_stopping: bool) -> None:
        log = ROOT / "var" / "bench-early-stopping" / \
            f"{args.preset}_{truth}_seed{seed}_{'with' if early_stopping else 'without'}_{args.max_evaluations}.jsonl"
        log.parent.mkdir(parents=True, exist_ok=True)
        stored = [json.loads(line) for line in log.read_text().splitlines()] if log.exists() else []
        replay = [StoredEvaluation(tuple(row["parameters"][n] for n in FREE_BOUNDS), row["objective"], None,
                                   row["objective_lower_bound"]) for row in stored]
        if early_stopping:
            lockstep.advance(len(stored))

        def simulate(*call, **options):
            if not early_stopping:
                lockstep.wait_for(len(rows))
            return simulator(*call, **options)

        rows, accepted = list(stored), []

        def on_evaluation(record) -> None:
            rows.append(record_row(record))
            with log.open("a") as f:
                f.write(json.dumps(rows[-1]) + "\n")
            if early_stopping:
                lockstep.advance()
            if len(rows) % 10 == 0:
                with print_lock:
                    print(f"{truth} seed {seed} {'with' if early_stopping else 'without'}: {len(rows)} evaluations",
                          flush=True)

        settings = OptimizerSettings(seed=seed, max_evaluations=args.max_evaluations, target_r2=0.0,
                                     early_stopping=early_stopping)
        try:
            result = calibrate(problem, simulate, settings, on_evaluation, accepted.append, replay=replay)
        finally:
            if early_stopping:
                lockstep.advance(len(rows), finished=True)
        runs[early_stopping] = {"rows": rows, "accepted": [[a.evaluation_index, a.r2] for a in accepted],
                                "best_objective": result.best_r2, "best_x": list(result.best_x),
                                "stop_reason": result.stop_reason}

    with ThreadPoolExecutor(max_workers=2) as pool:
        list(pool.map(one_run, (True, False)))
    with_it, without = runs[True], runs[False]
    identical = {
        "proposals": [r["parameters"] for r in with_it["rows"]] == [r["parameters"] for r in without["rows"]],
        "accepted": with_it["accepted"] == without["accepted"],
        "best": (with_it["best_objective"], with_it["best_x"]) == (without["best_objective"], without["best_x"]),
    }
    stopped = [(w, o) for w, o in zip(with_it["rows"], without["rows"], strict=True)
               if w["objective_lower_bound"] is not None]
    bound_holds = all(w["objective_lower_bound"] <= (o["objective"] if o["objective"] is not None else
                                                     float("inf")) for w, o in stopped)
    cpu_with = sum(r["cpu_seconds"] or 0.0 for r in with_it["rows"])
    cpu_without = sum(r["cpu_seconds"] or 0.0 for r in without["rows"])
    with print_lock:
        print(f"{truth} seed {seed}: CPU {cpu_with:.0f} s with, {cpu_without:.0f} s without; "
              f"{len(stopped)} of {len(with_it['rows'])} stopped; identical {identical}", flush=True)
    return {"truth": truth, "seed": seed, "truth_objective": truth_on_model.r2,
            "evaluations": len(with_it["rows"]), "stopped_early": len(stopped),
            "cpu_seconds_with": cpu_with, "cpu_seconds_without": cpu_without,
            "saving": 1.0 - cpu_with / cpu_without if cpu_without else None,
            "identical": identical, "bounds_below_final_values": bound_holds,
            "bound_over_final_median": statistics.median(w["objective_lower_bound"] / o["objective"]
                                                          for w, o in stopped if o["objective"]) if stopped else None,
            "best_objective": with_it["best_objective"], "runs": {"with": with_it, "without": without}}


def markdown(report: dict) -> str:
    lines = ["| truth | seed | evaluations | stopped early | Yade CPU with | without | saved | same proposals, "
             "accepted points and best | bounds below the final R2 | truth's own R2 | best R2 |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in report["rows"]:
        lines.append(f"| {row['truth']} | {row['seed']} | {row['evaluations']} | {row['stopped_early']} "
                     f"({100 * row['stopped_early'] / row['evaluations']:.0f} %) | {row['cpu_seconds_with']:.0f} s | "
                     f"{row['cpu_seconds_without']:.0f} s | {100 * row['saving']:.0f} % | "
                     f"{'yes' if all(row['identical'].values()) else 'NO ' + str(row['identical'])} | "
                     f"{'yes' if row['bounds_below_final_values'] else 'NO'} | {row['truth_objective']:.4f} | "
                     f"{row['best_objective']:.4f} |")
    with_total = sum(r["cpu_seconds_with"] for r in report["rows"])
    without_total = sum(r["cpu_seconds_without"] for r in report["rows"])
    stopped = sum(r["stopped_early"] for r in report["rows"])
    evaluations = sum(r["evaluations"] for r in report["rows"])
    lines.append(f"| all | | {evaluations} | {stopped} ({100 * stopped / evaluations:.0f} %) | {with_total:.0f} s | "
                 f"{without_total:.0f} s | {100 * (1 - with_total / without_total):.0f} % | | | | |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(SAMPLE_PRESETS), default="tiny")
    parser.add_argument("--max-evaluations", type=int, default=120)
    parser.add_argument("--seed", type=int, default=1, help="the first optimizer seed; one seed per truth")
    parser.add_argument("--pressures", type=float, nargs="+", default=[1.0], help="the lab's σ3, MPa")
    parser.add_argument("--pre-peak-fraction", type=float, default=0.0,
                        help="the objective's variant (0: the thesis's R2)")
    parser.add_argument("--truths", nargs="+", choices=sorted(TRUTHS), default=list(TRUTHS))
    parser.add_argument("--report", action="store_true", help="print the table of the stored results")
    args = parser.parse_args()
    args.pre_peak_fraction = args.pre_peak_fraction or None
    out = ROOT / "docs" / "data" / (f"early_stopping_{args.preset}_gsa_evals{args.max_evaluations}_sigma3-"
                                    f"{'-'.join(f'{p:g}' for p in args.pressures)}_lab{LAB_PACKING_SEED}.json")
    if not args.report:
        cache = CachedSimulations(ROOT / "var" / "bench-heldout" / "simulations", SAMPLE_PRESETS[args.preset])
        lock = threading.Lock()
        problems = [(truth, args.seed + k) for k, truth in enumerate(args.truths)]
        with ThreadPoolExecutor(max_workers=len(problems)) as pool:
            rows = list(pool.map(lambda problem: run_seed(cache, *problem, args, lock), problems))
        out.write_text(json.dumps({"preset": args.preset, "max_evaluations": args.max_evaluations,
                                   "pressures_mpa": args.pressures, "pre_peak_fraction": args.pre_peak_fraction,
                                   "lab_packing_seed": LAB_PACKING_SEED, "rows": rows}, indent=1))
    report = json.loads(out.read_text())
    print(markdown(report))
    if not all(all(r["identical"].values()) and r["bounds_below_final_values"] for r in report["rows"]):
        sys.exit("early stopping changed the search or a bound exceeded its final value")


if __name__ == "__main__":
    main()
