"""What unconfined and Brazilian tests add: the same truths calibrated from triaxials alone and from triaxials +
UCS + Brazilian, on lab data made on a packing the model never uses.

    .venv/bin/python bench/identifiability.py --preset tiny --replicates 1 --max-evaluations 18 \
        --local-evaluations 8 --pressures 1 10
    (the same arguments and --report: the table from what is stored, simulating nothing)

For each truth of bench/heldout.py and each lab packing (seed 101 by default),
the lab makes triaxial tests (σ3 = 1 and 10 MPa by default), an unconfined
test and a Brazilian test, all on its own packing. Two calibrations of (φb, t,
Em) run side by side with the same optimizer, seed and budget: one sees the
triaxials alone, the other every test. Each row gives the best point's errors and
demcal's default interval (`demcal.uncertainty`) per parameter, its width as a
share of the bounds, and whether it covers the truth. Simulations are cached
on disk by content (bench/simulation_cache.py), so an interrupted run resumes.
Results: docs/data/identifiability_<preset>_<method>_m<M>_local<N>_lab<seeds>.json.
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

from bench.heldout import TRUTHS  # noqa: E402
from bench.heldout_benchmark import coverage, run_problem  # noqa: E402
from bench.simulation_cache import CachedSimulations  # noqa: E402
from demcal.presets import SAMPLE_PRESETS  # noqa: E402
from demcal.uncertainty import DEFAULT_FLOOR_MULTIPLE, DEFAULT_R2_METHOD, DEFAULT_RESIDUAL_FLOOR  # noqa: E402

ARMS = {"triaxials alone": False, "triaxials + UCS + Brazilian": True}
PARAMETERS = ("t_mpa", "phi_b_deg", "em_gpa")
BRAZILIAN_WEIGHTS = (0.5, 2.0, 5.0)
"""Weights of the Brazilian term under which the mixed calibrations' evaluations are scored again (the search
itself ran with the default, 0.5)."""


def reweighted(row: dict, brazilian_weight: float) -> dict:
    """The row with each evaluation's objective recomputed from its stored per-test terms."""
    weights = {"triaxial": 1.0, "ucs": 1.0, "brazilian": brazilian_weight}

    def objective(point):
        if point["objective"] is None:
            return None
        return sum(weights[kind] * term for kind, term in point["terms"]) / \
            sum(weights[kind] for kind, _ in point["terms"])
    return {**row, "points": [{**p, "objective": objective(p)} for p in row["points"]]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(SAMPLE_PRESETS), default="tiny")
    parser.add_argument("--replicates", type=int, default=1)
    parser.add_argument("--max-evaluations", type=int, default=18)
    parser.add_argument("--local-evaluations", type=int, default=8)
    parser.add_argument("--seed", type=int, default=419303)
    parser.add_argument("--method", default="gsa")
    parser.add_argument("--pre-peak-fraction", type=float, default=0.8,
                        help="the objective's variant (0 for the thesis's R2)")
    parser.add_argument("--pressures", type=float, nargs="+", default=[1.0, 10.0],
                        help="the triaxial tests' σ3 (MPa); many labs have two or three")
    parser.add_argument("--truths", nargs="+", choices=sorted(TRUTHS), default=list(TRUTHS))
    parser.add_argument("--lab-packing-seeds", type=int, nargs="+", default=[101])
    parser.add_argument("--report", action="store_true", help="print the table of the stored results")
    args = parser.parse_args()
    args.pre_peak_fraction = args.pre_peak_fraction or None
    args.visiting_distribution = "tsallis"
    out = ROOT / "docs" / "data" / (
        f"identifiability_{args.preset}_{args.method}_m{args.replicates}_evals{args.max_evaluations}_local"
        f"{args.local_evaluations}_sigma3-{'-'.join(f'{p:g}' for p in args.pressures)}"
        f"_lab{'-'.join(map(str, args.lab_packing_seeds))}.json")
    if not args.report:
        cache = CachedSimulations(ROOT / "var" / "bench-heldout" / "simulations", SAMPLE_PRESETS[args.preset])
        lock = threading.Lock()
        header = {"preset": args.preset, "max_evaluations": args.max_evaluations,
                  "local_evaluations": args.local_evaluations, "seed": args.seed, "method": args.method,
                  "replicates": args.replicates, "triaxial_pressures_mpa": args.pressures,
                  "pre_peak_fraction": args.pre_peak_fraction, "rows": []}

        def run(problem):
            truth, seed, arm = problem
            row = {"arm": arm, **run_problem(cache, truth, seed, args, lock, ARMS[arm], tuple(args.pressures))}
            with lock:  # every finished calibration is kept at once: a stopped run still reports it
                header["rows"].append(row)
                out.write_text(json.dumps(header, indent=2))

        problems = [(t, s, arm) for t in args.truths for s in args.lab_packing_seeds for arm in ARMS]
        with ThreadPoolExecutor(max_workers=len(problems)) as pool:
            list(pool.map(run, problems))
        header["rows"].sort(key=lambda r: (args.truths.index(r["truth"]), r["lab_packing_seed"],
                                           list(ARMS).index(r["arm"])))
        out.write_text(json.dumps(header, indent=2))
    print(markdown(json.loads(out.read_text())))


def markdown(report: dict) -> str:
    for row in report["rows"]:
        row["coverage"] = coverage(row, DEFAULT_R2_METHOD, DEFAULT_FLOOR_MULTIPLE, DEFAULT_RESIDUAL_FLOOR)
    lines = ["| truth (t MPa, φb °, Em GPa) | lab tests | truth's own objective | best objective | "
             + " | ".join(f"{n}: best (error), interval (width)" for n in PARAMETERS) + " |",
             "|---" * (4 + len(PARAMETERS)) + "|"]
    for r in report["rows"]:
        cov, truth = r["coverage"], r["truth_parameters"]
        cells = []
        for n in PARAMETERS:
            low, high = cov["intervals"][n]
            cells.append(f"{r['best_parameters'][n]:.3g} ({100 * r['relative_errors'][n]:.0f} %), {low:.3g} – "
                         f"{high:.3g} ({100 * cov['share_of_bounds'][n]:.0f} %) {'✓' if cov['covers'][n] else '✗'}")
        lines.append(f"| {r['truth']} ({', '.join(f'{truth[n]:g}' for n in PARAMETERS)}) | {r['arm']} "
                     f"| {r['truth_objective']:.4f} | {r['best_objective']:.4f} | {' | '.join(cells)} |")
    lines += ["", "| lab tests | " + " | ".join(f"{n}: median error, median width, covered" for n in PARAMETERS)
              + " | Yade CPU per evaluation (s): triaxial / UCS / Brazilian |", "|---" * (2 + len(PARAMETERS)) + "|"]
    for arm in ARMS:
        rows = [r for r in report["rows"] if r["arm"] == arm]
        if not rows:
            continue
        cells = [f"{100 * statistics.median(r['relative_errors'][n] for r in rows):.0f} %, "
                 f"{100 * statistics.median(r['coverage']['share_of_bounds'][n] for r in rows):.0f} %, "
                 f"{sum(r['coverage']['covers'][n] for r in rows)}/{len(rows)}" for n in PARAMETERS]
        evaluations = sum(r["evaluations"] + r["local_evaluations"] for r in rows)
        cpu = [sum(r["yade_cpu_s_by_test_type"][kind] for r in rows) / evaluations
               for kind in ("triaxial", "ucs", "brazilian")]
        lines.append(f"| {arm} | {' | '.join(cells)} | {' / '.join(f'{c:.1f}' for c in cpu)} |")
    mixed = [r for r in report["rows"] if ARMS[r["arm"]]]
    lines += ["", "The mixed calibrations' evaluations scored again with other weights of the Brazilian term:", "",
              "| Brazilian weight | " + " | ".join(f"{n}: covered, median width" for n in PARAMETERS) + " |",
              "|---" * (1 + len(PARAMETERS)) + "|"]
    for weight in BRAZILIAN_WEIGHTS:
        results = [coverage(reweighted(r, weight), DEFAULT_R2_METHOD, DEFAULT_FLOOR_MULTIPLE, DEFAULT_RESIDUAL_FLOOR)
                   for r in mixed]
        cells = [f"{sum(c['covers'][n] for c in results)}/{len(results)}, "
                 f"{100 * statistics.median(c['share_of_bounds'][n] for c in results):.0f} %" for n in PARAMETERS]
        lines.append(f"| {weight:g} | {' | '.join(cells)} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
