"""Peers on the same simulator: demcal's GSA and TPE, scipy's dual_annealing and GrainLearning, one budget.

    .venv/bin/python bench/peers.py              # 3 held-out problems × 4 methods × 40 evaluations, σ3 = 1 MPa, tiny
    .venv/bin/python bench/peers.py --report     # the table from what is stored, simulating nothing

GrainLearning 2.0.5 pins numpy<2 but runs on NumPy 2 (its own tests pass); install it beside demcal with
    .venv/bin/pip install --no-deps grainlearning==2.0.5 && .venv/bin/pip install scikit-learn matplotlib

The problems are those of bench/early_stopping.py: truth number s of
bench/heldout.py with optimizer seed s, "lab" curves simulated on lab packing
101, the model on packing 1, free (φb, t, Em) within the thesis's bounds. Each
method gets the same number of simulations and every evaluation it asks for is
scored by demcal's own `demcal.calibration.evaluate` (the thesis's R2), so the
columns differ by the search alone:

- gsa: demcal's GSA with the thesis's settings, from the thesis's x0;
- tpe: demcal's TPE (Optuna's sampler through ask/tell);
- dual_annealing: scipy's own, no local search, from the thesis's x0, seeded;
- grainlearning: GrainLearning's iterative Bayesian filter (SMC with a
  Gaussian-mixture proposal, Halton first iteration) through its callback,
  `--grainlearning-samples` samples per iteration until the budget is spent.

The honest floor is the truth's own R2 on the model's packing: a calibration
that reaches it has found parameters that fit the specimen as well as the
truth does. The table reports the evaluations each run needed to reach it, its
best R2, the best point's errors against the truth, and the Yade CPU it cost.

Every simulation is cached on disk by content (bench/simulation_cache.py) and
every method is deterministic for its seed, so an interrupted benchmark
resumes where it stopped; each finished run is kept in var/bench-peers/.
Results: docs/data/peers_<preset>_evals<N>_sigma3-<σ3>_lab101.json.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Callable

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.heldout import FREE_BOUNDS, MODEL_FIRST_PACKING_SEED, THESIS_START, TRUTHS, truth_microparameters  # noqa: E402
from bench.simulation_cache import CachedSimulations  # noqa: E402
from demcal.calibration import CalibrationProblem, EvaluationRecord, calibrate, evaluate, evaluate_microparameters  # noqa: E402
from demcal.curves import LabTest  # noqa: E402
from demcal.labtests import BrazilianTest  # noqa: E402
from demcal.optimizer import OptimizerSettings, Proposal  # noqa: E402
from demcal.presets import SAMPLE_PRESETS  # noqa: E402

LAB_PACKING_SEED = 101
METHODS = ("gsa", "tpe", "dual_annealing", "grainlearning")
FAILED_OBJECTIVE = 1.0e6
"""What a failed evaluation scores for the external methods (demcal's own optimizers are told it failed)."""
GRID_POINTS = 50
"""GrainLearning's observations: each lab curve on this many axial strains up to the lab's last."""


class BudgetSpent(Exception):
    """Raised inside an external method's objective once it has had its simulations."""


def record_row(record: EvaluationRecord) -> dict:
    return {"index": record.index, "parameters": record.parameters, "objective": record.r2,
            "cpu_seconds": record.cpu_seconds, "failure": record.failure}


def counted(problem: CalibrationProblem, simulator, budget: int, rows: list[dict]) -> Callable:
    """The objective an external method calls: demcal's evaluation, recorded, within the budget."""
    def evaluate_point(x) -> EvaluationRecord:
        if len(rows) >= budget:
            raise BudgetSpent
        record = evaluate(problem, simulator, Proposal(len(rows), tuple(float(v) for v in x)))
        rows.append(record_row(record))
        return record
    return evaluate_point


def run_demcal(method: str, problem: CalibrationProblem, simulator, seed: int, budget: int) -> list[dict]:
    rows: list[dict] = []
    # Without early stopping, every evaluation has its value: the same columns as the methods that cannot stop.
    settings = OptimizerSettings(method=method, seed=seed, max_evaluations=budget, target_r2=0.0,
                                 early_stopping=False)
    calibrate(problem, simulator, settings, lambda record: rows.append(record_row(record)))
    return rows


def run_dual_annealing(problem: CalibrationProblem, simulator, seed: int, budget: int) -> list[dict]:
    from scipy.optimize import dual_annealing

    rows: list[dict] = []
    evaluate_point = counted(problem, simulator, budget, rows)

    def objective(x) -> float:
        record = evaluate_point(x)
        return FAILED_OBJECTIVE if record.r2 is None else record.r2

    try:
        # maxfun may be passed by a few calls within an iteration: BudgetSpent holds the budget exactly.
        dual_annealing(objective, list(problem.bounds.values()), maxfun=budget, seed=seed, no_local_search=True,
                       x0=np.array(problem.start_point()))
    except BudgetSpent:
        pass
    return rows


def on_grid(curves, strains: np.ndarray, scales: tuple[float, float]) -> list[np.ndarray]:
    """σd and εv on the strain grid, each divided by its scale; a curve that stops before the grid's end keeps its
    last value (GrainLearning wants one rectangular array)."""
    return [np.interp(strains, curves.axial_strain, curves.deviatoric_stress_mpa) / scales[0],
            np.interp(strains, curves.axial_strain, curves.volumetric_strain) / scales[1]]


def discs_of(problem: CalibrationProblem) -> list[BrazilianTest]:
    return [t for t in problem.simulated_tests if isinstance(t, BrazilianTest)]


DISC_RAMP = np.linspace(1.0 / GRID_POINTS, 1.0, GRID_POINTS)
"""A disc's row: this ramp scaled by the simulated strength over the lab's, against the ramp itself (GrainLearning
divides each row by its range: a flat row fails)."""


def observables(problem: CalibrationProblem, record: EvaluationRecord, grid: list[np.ndarray],
                scales: list[tuple[float, float]]) -> np.ndarray:
    """Each lab test's simulation on the lab's grid, scaled as the lab's curves are, then each disc's row; a failed
    simulation is all zeros, far from any loaded specimen."""
    by_pressure = {o.confining_pressure_mpa: o.curves for o in record.outcomes
                   if o.failure is None and o.simulation is None}
    strengths = [o.curves.tensile_strength_mpa for o in record.outcomes
                 if o.failure is None and o.simulation == "brazilian"]
    rows: list[np.ndarray] = []
    for test, strains, test_scales in zip(problem.lab_tests, grid, scales, strict=True):
        curves = by_pressure.get(test.confining_pressure_mpa)
        rows += [np.zeros_like(strains)] * 2 if curves is None else on_grid(curves, strains, test_scales)
    for disc in discs_of(problem):
        rows.append(DISC_RAMP * (strengths[0] / disc.tensile_strength_mpa if strengths else 0.0))
    return np.vstack(rows)


def lab_grid(problem: CalibrationProblem) -> tuple[list[np.ndarray], list[tuple[float, float]], np.ndarray]:
    """(each lab test's strain grid, its curves' scales, the lab's rows: σd and εv per test on its grid, then each
    disc's ramp).

    Each curve scaled by its largest absolute value: unscaled, MPa beside strain fractions makes the likelihood's
    covariance fail as not positive definite, and a curve scaled by its maximum alone (a dilating εv crosses 0)
    weighs ~150× too much."""
    grid = [np.linspace(test.curves.axial_strain[-1] / GRID_POINTS, test.curves.axial_strain[-1], GRID_POINTS)
            for test in problem.lab_tests]
    scales = [(float(np.max(np.abs(test.curves.deviatoric_stress_mpa))),
               float(np.max(np.abs(test.curves.volumetric_strain)))) for test in problem.lab_tests]
    rows = [row for test, strains, test_scales in zip(problem.lab_tests, grid, scales, strict=True)
            for row in on_grid(test.curves, strains, test_scales)]
    return grid, scales, np.vstack(rows + [DISC_RAMP] * len(discs_of(problem)))


def grainlearning_calibration(problem: CalibrationProblem, lab: np.ndarray, ctrl_data: np.ndarray,
                              samples_per_iteration: int, budget: int, seed: int, callback: Callable):
    """GrainLearning's BayesianCalibration of the problem's free parameters against `lab` (`lab_grid`'s rows):
    iterations until the budget is spent (BudgetSpent in `callback`), no error tolerance, which stops this problem
    after its first iteration."""
    from grainlearning import BayesianCalibration

    return BayesianCalibration.from_dict({
        "num_iter": math.ceil(budget / samples_per_iteration) + 1,
        "callback": callback,
        "system": {"param_names": problem.names,
                   "param_min": [low for low, _ in problem.bounds.values()],
                   "param_max": [high for _, high in problem.bounds.values()],
                   "num_samples": samples_per_iteration, "obs_data": lab,
                   "obs_names": [f"{name}@{test.confining_pressure_mpa:g}MPa" for test in problem.lab_tests
                                 for name in ("deviatoric_stress", "volumetric_strain")]
                   + [f"tensile_strength_{k}" for k in range(len(discs_of(problem)))],
                   "ctrl_data": ctrl_data, "ctrl_name": "axial_strain", "sim_name": "demcal"},
        "inference": {"Bayes_filter": {"ess_target": 0.3},
                      "sampling": {"max_num_components": 2, "n_init": 1, "random_state": seed,
                                   "slice_sampling": True}},
        "save_fig": -1,
    })


def run_grainlearning(problem: CalibrationProblem, simulator, seed: int, budget: int,
                      samples_per_iteration: int) -> list[dict]:
    rows: list[dict] = []
    evaluate_point = counted(problem, simulator, budget, rows)
    grid, scales, lab = lab_grid(problem)

    def callback(calibration) -> None:
        data = [observables(problem, evaluate_point(x), grid, scales) for x in calibration.system.param_data]
        calibration.system.set_sim_data(data)

    calibration = grainlearning_calibration(problem, lab, grid[0], samples_per_iteration, budget, seed, callback)
    try:
        calibration.run()
    except BudgetSpent:
        pass
    return rows


def summarise(rows: list[dict], floor: float, truth: dict[str, float], budget: int) -> dict:
    best, best_row, reached = math.inf, None, None
    for number, row in enumerate(rows, start=1):
        if row["objective"] is not None and row["objective"] < best:
            best, best_row = row["objective"], row
        if reached is None and best <= floor:
            reached = number
    errors = {name: abs(best_row["parameters"][name] - truth[name]) / truth[name] for name in FREE_BOUNDS} \
        if best_row else {}
    return {"evaluations": len(rows), "evaluations_to_floor": reached, "best_objective": best,
            "best_parameters": best_row["parameters"] if best_row else None, "relative_errors": errors,
            "failed": sum(row["objective"] is None for row in rows),
            "cpu_seconds": sum(row["cpu_seconds"] or 0.0 for row in rows), "budget": budget}


def run_one(cache: CachedSimulations, method: str, truth: str, seed: int, args, lock: threading.Lock) -> dict:
    kept = ROOT / "var" / "bench-peers" / f"{args.preset}_{method}_{truth}_seed{seed}_{args.max_evaluations}.json"
    if kept.exists():
        return json.loads(kept.read_text())
    truth_values = truth_microparameters(truth)
    pressures = tuple(args.pressures)
    lab_runs = cache.run_many([(truth_values, p, LAB_PACKING_SEED) for p in pressures])
    lab_tests = [LabTest(p, run.curves) for p, run in zip(pressures, lab_runs, strict=True)]
    simulator = cache.simulator(MODEL_FIRST_PACKING_SEED)
    floor = evaluate_microparameters(lab_tests, simulator, truth_values, {}, 0).r2
    problem = CalibrationProblem(lab_tests, dict(FREE_BOUNDS), dict(THESIS_START),
                                 max_consecutive_failures=args.max_evaluations)
    budget = args.max_evaluations
    if method == "dual_annealing":
        rows = run_dual_annealing(problem, simulator, seed, budget)
    elif method == "grainlearning":
        rows = run_grainlearning(problem, simulator, seed, budget, args.grainlearning_samples)
    else:
        rows = run_demcal(method, problem, simulator, seed, budget)
    result = {"method": method, "truth": truth, "seed": seed, "floor": floor,
              **summarise(rows, floor, TRUTHS[truth], budget), "rows": rows}
    kept.parent.mkdir(parents=True, exist_ok=True)
    kept.write_text(json.dumps(result))
    with lock:
        print(f"{method} {truth} seed {seed}: best {result['best_objective']:.4f} (floor {floor:.4f}), "
              f"floor reached at {result['evaluations_to_floor']}", flush=True)
    return result


def median_to_floor(runs: list[dict]) -> float:
    """Over seeds; a run that never reached the floor counts as budget + 1 (so a median is a lower bound)."""
    return statistics.median(r["evaluations_to_floor"] or r["budget"] + 1 for r in runs)


def markdown(report: dict) -> str:
    budget = report["max_evaluations"]
    lines = ["| method | truth (seed) | evaluations to the floor | best R2 | floor (truth's own R2) | "
             "φb error | t error | Em error | Yade CPU |", "|---|---|---|---|---|---|---|---|---|"]
    by_method: dict[str, list[dict]] = {}
    for run in report["runs"]:
        by_method.setdefault(run["method"], []).append(run)
    for method, runs in by_method.items():
        for run in runs:
            errors = run["relative_errors"]
            lines.append(f"| {method} | {run['truth']} ({run['seed']}) | "
                         f"{run['evaluations_to_floor'] or f'> {budget}'} | {run['best_objective']:.4f} | "
                         f"{run['floor']:.4f} | " + " | ".join(f"{100 * errors[n]:.0f} %" for n in FREE_BOUNDS) +
                         f" | {run['cpu_seconds'] / 60:.0f} min |")
    lines += ["", "| method | median evaluations to the floor | ratio to GSA | median best R2 | "
              "median φb, t, Em errors |", "|---|---|---|---|---|"]
    gsa = median_to_floor(by_method["gsa"]) if "gsa" in by_method else None
    for method, runs in by_method.items():
        median = median_to_floor(runs)
        reached_all = all(r["evaluations_to_floor"] for r in runs)
        errors = ", ".join(f"{100 * statistics.median(r['relative_errors'][n] for r in runs):.0f} %"
                           for n in FREE_BOUNDS)
        lines.append(f"| {method} | {median:g}{'' if reached_all else ' (a run did not reach it)'} | "
                     f"{median / gsa:.2f} | {statistics.median(r['best_objective'] for r in runs):.4f} | "
                     f"{errors} |" if gsa else "")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(SAMPLE_PRESETS), default="tiny")
    parser.add_argument("--max-evaluations", type=int, default=40, help="every method's budget of simulations")
    parser.add_argument("--seed", type=int, default=1, help="the first seed; one seed per truth")
    parser.add_argument("--pressures", type=float, nargs="+", default=[1.0], help="the lab's σ3, MPa")
    parser.add_argument("--truths", nargs="+", choices=sorted(TRUTHS), default=list(TRUTHS))
    parser.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS))
    parser.add_argument("--grainlearning-samples", type=int, default=10, help="GrainLearning's samples per iteration")
    parser.add_argument("--parallel", type=int, default=2, help="runs side by side (each simulates one at a time)")
    parser.add_argument("--report", action="store_true", help="print the table of the stored results")
    args = parser.parse_args()
    out = ROOT / "docs" / "data" / (f"peers_{args.preset}_evals{args.max_evaluations}_sigma3-"
                                    f"{'-'.join(f'{p:g}' for p in args.pressures)}_lab{LAB_PACKING_SEED}.json")
    if not args.report:
        cache = CachedSimulations(ROOT / "var" / "bench-heldout" / "simulations", SAMPLE_PRESETS[args.preset],
                                  parallel=args.parallel)
        lock = threading.Lock()
        jobs = [(method, truth, args.seed + k) for method in args.methods for k, truth in enumerate(args.truths)]
        with ThreadPoolExecutor(max_workers=args.parallel) as pool:
            runs = list(pool.map(lambda job: run_one(cache, *job, args, lock), jobs))
        out.write_text(json.dumps({"preset": args.preset, "max_evaluations": args.max_evaluations,
                                   "pressures_mpa": args.pressures, "lab_packing_seed": LAB_PACKING_SEED,
                                   "grainlearning_samples_per_iteration": args.grainlearning_samples,
                                   "runs": runs}, indent=1))
    print(markdown(json.loads(out.read_text())))


if __name__ == "__main__":
    main()
