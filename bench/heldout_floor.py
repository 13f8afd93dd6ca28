"""The honest floor: how well the truth itself fits a held-out specimen, against the number of replicates M.

    .venv/bin/python bench/heldout_floor.py --preset tiny --model-packings 8
    .venv/bin/python bench/heldout_floor.py --preset small --model-packings 2 --truths table32

For each truth (bench/heldout.py) and each lab packing, the "lab" curves are the
truth simulated on that packing; the model is the same truth simulated on the
model's packings 1 … N. The truth's own objective against the specimen is the
lowest value an honest calibration can expect: a best point scoring below it
fits the specimen's accidents. With M replicates the model's response is
scored two ways, over disjoint groups of M packings:

- `mean_curve`: the lab curve against the pointwise mean of the M replicate curves;
- `mean_r2`: the mean over the M replicates of each one's R2.

Both the thesis's R2 and the pre-peak variant (f = 0.8) are reported, with the
Yade CPU one evaluation costs at each M. Simulations are cached under
var/bench-heldout/simulations (resumable); results go to
docs/data/heldout_floor_<preset>.json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.heldout import LAB_PACKING_SEEDS, PRESSURES_MPA, TRUTHS, truth_microparameters  # noqa: E402
from bench.simulation_cache import CachedSimulations  # noqa: E402
from demcal.curves import mean_curves  # noqa: E402
from demcal.objective import ObjectiveSettings, score_test  # noqa: E402
from demcal.presets import SAMPLE_PRESETS  # noqa: E402

OBJECTIVES = {"thesis_r2": ObjectiveSettings(), "pre_peak_0.8": ObjectiveSettings(pre_peak_fraction=0.8)}


def objective(lab: dict, model: dict, seeds: list[int], settings: ObjectiveSettings, scoring: str) -> float:
    """lab[σ3] = curves; model[(σ3, seed)] = curves."""
    if scoring == "mean_curve":
        return statistics.fmean(score_test(lab[p], mean_curves([model[(p, s)] for s in seeds]), p, settings).r2
                                for p in lab)
    return statistics.fmean(statistics.fmean(score_test(lab[p], model[(p, s)], p, settings).r2 for p in lab)
                            for s in seeds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(SAMPLE_PRESETS), default="tiny")
    parser.add_argument("--model-packings", type=int, default=8)
    parser.add_argument("--lab-packing-seeds", type=int, nargs="+", default=list(LAB_PACKING_SEEDS))
    parser.add_argument("--truths", nargs="+", choices=sorted(TRUTHS), default=list(TRUTHS))
    args = parser.parse_args()
    cache = CachedSimulations(ROOT / "var" / "bench-heldout" / "simulations", SAMPLE_PRESETS[args.preset])
    model_seeds = list(range(1, args.model_packings + 1))
    keys = [(t, p, s) for t in args.truths for s in [*args.lab_packing_seeds, *model_seeds] for p in PRESSURES_MPA]
    started = time.monotonic()
    outcomes = cache.run_many([(truth_microparameters(t), p, s) for t, p, s in keys])
    failed = [f"{t} σ3 {p:g} seed {s}: {o.failure}" for (t, p, s), o in zip(keys, outcomes, strict=True) if o.failure]
    if failed:
        raise SystemExit("; ".join(failed))
    curves = dict(zip(keys, outcomes, strict=True))
    cpu_per_test = statistics.fmean(o.diagnostics["cpu_seconds"] for o in outcomes)
    replicate_counts = [m for m in (1, 2, 4, 8) if m <= args.model_packings]
    rows = []
    for truth in args.truths:
        for lab_seed in args.lab_packing_seeds:
            lab = {p: curves[(truth, p, lab_seed)].curves for p in PRESSURES_MPA}
            model = {(p, s): curves[(truth, p, s)].curves for p in PRESSURES_MPA for s in model_seeds}
            for name, settings in OBJECTIVES.items():
                singles = [objective(lab, model, [s], settings, "mean_curve") for s in model_seeds]
                for m in replicate_counts:
                    groups = [model_seeds[i:i + m] for i in range(0, len(model_seeds) - m + 1, m)]
                    for scoring in ("mean_curve", "mean_r2"):
                        values = [objective(lab, model, g, settings, scoring) for g in groups]
                        rows.append({"truth": truth, "lab_packing_seed": lab_seed, "objective": name,
                                     "replicates": m, "scoring": scoring, "groups": len(groups),
                                     "truth_objective_median": statistics.median(values),
                                     "truth_objective_min": min(values), "truth_objective_max": max(values),
                                     "single_replicate_std": statistics.stdev(singles) if len(singles) > 1 else None})
    # What replicates alone can measure: one model packing scored against another, as if it were the specimen.
    pairwise = []
    for truth in args.truths:
        model = {(p, s): curves[(truth, p, s)].curves for p in PRESSURES_MPA for s in model_seeds}
        for name, settings in OBJECTIVES.items():
            values = [statistics.fmean(score_test(model[(p, a)], model[(p, b)], p, settings).r2 for p in PRESSURES_MPA)
                      for a in model_seeds for b in model_seeds if a != b]
            pairwise.append({"truth": truth, "objective": name, "model_pairs_median": statistics.median(values),
                             "model_pairs_min": min(values), "model_pairs_max": max(values)})
    report = {"preset": args.preset, "model_packing_pairs": pairwise, "model_packing_seeds": model_seeds,
              "lab_packing_seeds": args.lab_packing_seeds, "pressures_mpa": list(PRESSURES_MPA),
              "yade_cpu_s_per_test": cpu_per_test,
              "yade_cpu_s_per_evaluation": {m: cpu_per_test * len(PRESSURES_MPA) * m for m in replicate_counts},
              "seconds_this_run": time.monotonic() - started, "rows": rows}
    out = ROOT / "docs" / "data" / f"heldout_floor_{args.preset}.json"
    out.write_text(json.dumps(report, indent=2))
    print(markdown(report))


def markdown(report: dict) -> str:
    lines = ["| objective | scoring | M | truth's own objective, median over truths × lab packings (range) "
             "| Yade CPU s / evaluation |", "|---|---|---|---|---|"]
    keys = sorted({(r["objective"], r["scoring"], r["replicates"]) for r in report["rows"]})
    for objective_name, scoring, m in keys:
        selected = [r["truth_objective_median"] for r in report["rows"]
                    if (r["objective"], r["scoring"], r["replicates"]) == (objective_name, scoring, m)]
        lows = [r["truth_objective_min"] for r in report["rows"]
                if (r["objective"], r["scoring"], r["replicates"]) == (objective_name, scoring, m)]
        highs = [r["truth_objective_max"] for r in report["rows"]
                 if (r["objective"], r["scoring"], r["replicates"]) == (objective_name, scoring, m)]
        cost = report["yade_cpu_s_per_evaluation"][m] if m in report["yade_cpu_s_per_evaluation"] else \
            report["yade_cpu_s_per_evaluation"][str(m)]
        lines.append(f"| {objective_name} | {scoring} | {m} | {statistics.median(selected):.4f} "
                     f"({min(lows):.4f} – {max(highs):.4f}) | {cost:.0f} |")
    lines += ["", "| truth | objective | one model packing against another: median (range) | the truth against "
              "the lab specimens at M = 1: median |", "|---|---|---|---|"]
    for pair in report.get("model_packing_pairs", []):
        held_out = [r["truth_objective_median"] for r in report["rows"] if r["truth"] == pair["truth"]
                    and r["objective"] == pair["objective"] and r["replicates"] == 1 and r["scoring"] == "mean_curve"]
        lines.append(f"| {pair['truth']} | {pair['objective']} | {pair['model_pairs_median']:.4f} "
                     f"({pair['model_pairs_min']:.4f} – {pair['model_pairs_max']:.4f}) "
                     f"| {statistics.median(held_out):.4f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
