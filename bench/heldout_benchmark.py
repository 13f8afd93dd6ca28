"""Held-out-specimen calibrations: does the reported interval cover the truth?

    .venv/bin/python bench/heldout_benchmark.py --preset tiny --replicates 2 --max-evaluations 36 \
        --local-evaluations 12 --visiting-distribution student_t_legacy
    (the same arguments and --report: the tables from what is stored, simulating nothing)

For each truth of bench/heldout.py and each lab packing (seeds 101, 102: never
the model's), the "lab" curves are the truth simulated on that packing at
σ3 = 1, 5, 10 MPa. demcal's calibration loop (`demcal.calibration.calibrate`,
the one the worker runs, with real Yade) then calibrates (φb, t, Em) from the
thesis's x0 within its bounds, on the model's packings 1 … M, and
`demcal.uncertainty` computes the interval per parameter from the evaluations.
Every row states the truth's own objective on the model's packings (the floor
an honest calibration can reach), the best point and its errors, and for each
floor multiple z whether the interval covers the truth and how wide it is.

The calibrations run side by side within the process budget. `--local-evaluations N` adds
the local exploration after the search (`uncertainty.local_evaluations`). Every simulation
is cached on disk by content (bench/simulation_cache.py) and the search is
deterministic for its seed, so an interrupted run resumes where it stopped when
the same command is run again. Results:
docs/data/heldout_benchmark_<preset>_<method>_m<M>_local<N>_<sampler>_lab<seeds>.json.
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

from bench.heldout import (  # noqa: E402
    FREE_BOUNDS,
    LAB_PACKING_SEEDS,
    MODEL_FIRST_PACKING_SEED,
    PRESSURES_MPA,
    THESIS_START,
    TRUTHS,
    truth_microparameters,
)
from bench.simulation_cache import CachedSimulations  # noqa: E402
from demcal.annealing import AnnealingSettings  # noqa: E402
from demcal.calibration import CalibrationProblem, calibrate, evaluate_microparameters  # noqa: E402
from demcal.curves import LabTest, LabTestType, compression_test_type  # noqa: E402
from demcal.labtests import BrazilianTest  # noqa: E402
from demcal.objective import ObjectiveSettings  # noqa: E402
from demcal.optimizer import OptimizerSettings  # noqa: E402
from demcal.presets import SAMPLE_PRESETS  # noqa: E402
from demcal.uncertainty import (  # noqa: E402
    DEFAULT_FLOOR_MULTIPLE,
    DEFAULT_R2_METHOD,
    DEFAULT_RESIDUAL_FLOOR,
    METHODS,
    EvaluatedPoint,
    estimate_uncertainty,
)

FLOOR_MULTIPLES = (0.5, 1.0, 2.0, 3.0)
UCS_PRESSURE_MPA = 0.0


def yade_cpu_by_test_type(records) -> dict[str, float]:
    """Yade CPU seconds of the evaluations, per test type."""
    totals = {str(t): 0.0 for t in LabTestType}
    for record in records:
        for o in record.outcomes:
            kind = LabTestType.BRAZILIAN if o.simulation else compression_test_type(o.confining_pressure_mpa)
            totals[kind] += o.diagnostics.get("cpu_seconds", 0.0)
    return totals


def run_problem(cache: CachedSimulations, truth: str, lab_seed: int, args, lock: threading.Lock,
                with_ucs_and_brazilian: bool = False,
                triaxial_pressures_mpa: tuple[float, ...] = PRESSURES_MPA) -> dict:
    """One held-out calibration: triaxial lab tests at `triaxial_pressures_mpa`, and with `with_ucs_and_brazilian`
    an unconfined test and a Brazilian strength made on the same lab packing."""
    objective = ObjectiveSettings(pre_peak_fraction=args.pre_peak_fraction)
    truth_values = truth_microparameters(truth)
    pressures = ((UCS_PRESSURE_MPA,) if with_ucs_and_brazilian else ()) + tuple(triaxial_pressures_mpa)
    lab_runs = cache.run_many([(truth_values, p, lab_seed) for p in pressures]
                              + ([(truth_values, None, lab_seed)] if with_ucs_and_brazilian else []))
    lab_tests = [LabTest(p, run.curves) for p, run in zip(pressures, lab_runs, strict=True)]
    brazilian_tests = [BrazilianTest(lab_runs[-1].curves.tensile_strength_mpa)] if with_ucs_and_brazilian else []
    simulator = cache.simulator(MODEL_FIRST_PACKING_SEED)
    truth_on_model = evaluate_microparameters(lab_tests, simulator, truth_values, {}, 0, objective=objective,
                                              replicates=args.replicates, simulated_tests=brazilian_tests)
    problem = CalibrationProblem(lab_tests, dict(FREE_BOUNDS), dict(THESIS_START), objective=objective,
                                 replicates=args.replicates, local_evaluations=args.local_evaluations,
                                 simulated_tests=brazilian_tests)
    records = []
    own = AnnealingSettings(visiting_distribution=args.visiting_distribution) if args.method == "gsa" else None
    settings = OptimizerSettings(method=args.method, seed=args.seed, max_evaluations=args.max_evaluations,
                                 method_settings=own)
    result = calibrate(problem, simulator, settings, records.append)
    best = min((r for r in records if r.r2 is not None), key=lambda r: r.r2)
    truth_free = {name: truth_values[name] for name in FREE_BOUNDS}
    with lock:
        print(f"{truth} lab {lab_seed}{' + UCS + Brazilian' if with_ucs_and_brazilian else ''}: {len(records)} "
              f"evaluations, best {best.r2:.4g}, truth {truth_on_model.r2:.4g}", flush=True)
    return {
        "truth": truth, "truth_parameters": truth_free, "lab_packing_seed": lab_seed,
        "lab_tests": [str(t.test_type) for t in lab_tests] + ["brazilian"] * len(brazilian_tests),
        "lab_ucs_mpa": float(lab_tests[0].curves.deviatoric_stress_mpa.max()) if with_ucs_and_brazilian else None,
        "lab_tensile_strength_mpa": brazilian_tests[0].tensile_strength_mpa if brazilian_tests else None,
        "replicates": args.replicates, "evaluations": result.evaluations,
        "local_evaluations": len(records) - result.evaluations, "stop_reason": result.stop_reason,
        "truth_objective": truth_on_model.r2, "truth_replicate_noise": truth_on_model.replicate_noise,
        "best_objective": best.r2, "best_evaluation": best.index, "best_parameters": best.parameters,
        "relative_errors": {n: abs(best.parameters[n] - v) / v for n, v in truth_free.items()},
        "yade_cpu_s": sum(o.diagnostics.get("cpu_seconds", 0.0) for r in records for o in r.outcomes),
        "yade_cpu_s_by_test_type": yade_cpu_by_test_type(records),
        "lab_noise": problem.lab_noise,
        "points": [{"index": r.index, "parameters": r.parameters, "objective": r.r2,
                    "replicate_noise": r.replicate_noise,
                    "terms": None if r.r2 is None else
                    [[str(s.test_type), s.r2] for s in [*r.scores, *r.simulated_scores]]} for r in records],
    }


def coverage(row: dict, method: str, floor_multiple: float, residual_floor: bool) -> dict:
    """The interval demcal reports for this row's evaluations, and whether it covers the truth."""
    points = [EvaluatedPoint(p["index"], p["parameters"], p["objective"], p["replicate_noise"]) for p in row["points"]]
    uncertainty = estimate_uncertainty(points, dict(FREE_BOUNDS), row["replicates"], row["lab_noise"],
                                       floor_multiple, method, residual_floor)
    truth = row["truth_parameters"]
    return {
        "expected_floor": uncertainty.expected_floor, "indistinguishable": len(uncertainty.indistinguishable),
        "intervals": {n: [i.lower, i.upper] for n, i in uncertainty.intervals.items()},
        "covers": {n: i.lower <= truth[n] <= i.upper for n, i in uncertainty.intervals.items()},
        "share_of_bounds": {n: i.share_of_bounds for n, i in uncertainty.intervals.items()},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(SAMPLE_PRESETS), default="tiny")
    parser.add_argument("--replicates", type=int, default=2)
    parser.add_argument("--max-evaluations", type=int, default=36)
    parser.add_argument("--seed", type=int, default=419303)
    parser.add_argument("--method", default="gsa", help="the optimizer (demcal.optimizers)")
    parser.add_argument("--visiting-distribution", default="tsallis", choices=["tsallis", "student_t_legacy"],
                        help="GSA's sampler; student_t_legacy replays runs made before it followed scipy's")
    parser.add_argument("--local-evaluations", type=int, default=0,
                        help="evaluations around the best after the search (uncertainty.local_evaluations)")
    parser.add_argument("--pre-peak-fraction", type=float, default=0.8,
                        help="the objective's variant (0 for the thesis's R2)")
    parser.add_argument("--truths", nargs="+", choices=sorted(TRUTHS), default=list(TRUTHS))
    parser.add_argument("--lab-packing-seeds", type=int, nargs="+", default=list(LAB_PACKING_SEEDS))
    parser.add_argument("--report", action="store_true", help="print the tables of the stored results")
    args = parser.parse_args()
    args.pre_peak_fraction = args.pre_peak_fraction or None
    name = (f"heldout_benchmark_{args.preset}_{args.method}_m{args.replicates}_local{args.local_evaluations}"
            f"_{args.visiting_distribution}_lab{'-'.join(map(str, args.lab_packing_seeds))}.json")
    out = ROOT / "docs" / "data" / name
    if not args.report:
        cache = CachedSimulations(ROOT / "var" / "bench-heldout" / "simulations", SAMPLE_PRESETS[args.preset])
        lock = threading.Lock()
        problems = [(t, s) for t in args.truths for s in args.lab_packing_seeds]
        # Side by side, so that every problem has rows whenever the run is stopped; the cache's pool is the budget.
        with ThreadPoolExecutor(max_workers=len(problems)) as pool:
            rows = list(pool.map(lambda problem: run_problem(cache, *problem, args, lock), problems))
        out.write_text(json.dumps({"preset": args.preset, "max_evaluations": args.max_evaluations,
                                   "seed": args.seed, "method": args.method,
                                   "visiting_distribution": args.visiting_distribution,
                                   "local_evaluations": args.local_evaluations,
                                   "pre_peak_fraction": args.pre_peak_fraction, "rows": rows}, indent=2))
    print(markdown(json.loads(out.read_text())))


def markdown(report: dict) -> str:
    names = list(FREE_BOUNDS)
    for row in report["rows"]:
        row["coverage"] = coverage(row, DEFAULT_R2_METHOD, DEFAULT_FLOOR_MULTIPLE, DEFAULT_RESIDUAL_FLOOR)
    lines = ["| truth | lab packing | M | truth's own objective | expected floor | evaluations (+ local) "
             "| best objective | " + " | ".join(f"{n} best (err)" for n in names) + " | "
             + " | ".join(f"{n} interval" for n in names) + " |", "|---" * (7 + 2 * len(names)) + "|"]
    for r in report["rows"]:
        cov = r["coverage"]
        best = [f"{r['best_parameters'][n]:.3g} ({100 * r['relative_errors'][n]:.0f} %)" for n in names]
        intervals = [f"{lo:.3g} – {hi:.3g} {'✓' if cov['covers'][n] else '✗'}" for n, (lo, hi) in
                     ((n, cov["intervals"][n]) for n in names)]
        lines.append(f"| {r['truth']} ({', '.join(f'{v:g}' for v in r['truth_parameters'].values())}) "
                     f"| {r['lab_packing_seed']} | {r['replicates']} | {r['truth_objective']:.4f} "
                     f"| {cov['expected_floor']:.4f} | {r['evaluations']} (+ {r.get('local_evaluations', 0)}) "
                     f"| {r['best_objective']:.4f} | {' | '.join(best)} | {' | '.join(intervals)} |")
    lines += ["", "| method | floor | z | " + " | ".join(f"{n}: covered, median width (share of bounds)"
                                                       for n in names) + " |", "|---" * (3 + len(names)) + "|"]
    for method in METHODS:
        for residual_floor in (False, True):
            for z in FLOOR_MULTIPLES:
                results = [coverage(r, method, z, residual_floor) for r in report["rows"]]
                cells = [f"{sum(c['covers'][n] for c in results)}/{len(results)}, "
                         f"{100 * statistics.median(c['share_of_bounds'][n] for c in results):.0f} %" for n in names]
                floor = "replicates or the best fit's own" if residual_floor else "replicates"
                lines.append(f"| {method} | {floor} | {z:g} | {' | '.join(cells)} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
