"""Would a floor on the noise scale make the intervals cover? The posterior of kept designs with κ ≥ κ0.

    .venv/bin/python bench/noise_floor.py --floor 1.72 --problems hard:301 weak:302 --pressures 0 1 10 10

bench/truth_residuals.py measures the likelihood's χ² at the truth: with the measured noise it should average the
number of lab values, and at tiny it does not (docs/benchmarks.md). This recomputes each problem's posterior from
its search (replayed from the cache: nothing simulated) with the Birge ratio held at least at `--floor`, the noise
variance's scale, and reports coverage and width as bench/bayesian_benchmark.py does. The searches themselves ran
without the floor: this measures the posterior alone. Writes docs/data/noise_floor_<floor>_<tests>.json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.bayesian_benchmark import (  # noqa: E402
    LEVELS,
    TRUTHS,
    add_problem_arguments,
    kept_searches,
    records_posterior,
    tests_label,
)
from bench.simulation_cache import CachedSimulations  # noqa: E402
from demcal.posterior import PosteriorDensity  # noqa: E402
from demcal.presets import SAMPLE_PRESETS  # noqa: E402
from demcal.surrogate import FeatureSpace  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--floor", type=float, required=True, help="the least noise scale κ0")
    parser.add_argument("--correlation", choices=("measured", "none"), default="measured",
                        help="none: the packing scatter independent between features (no cross-feature correlation)")
    add_problem_arguments(parser)
    args = parser.parse_args()
    cache = CachedSimulations(ROOT / "var" / "bench-bayesian" / "simulations", SAMPLE_PRESETS[args.preset])
    searched = kept_searches(cache, args)
    # Only now: the searches must replay as they ran, without the floor.
    measured = PosteriorDensity.calibrate_noise_scale

    def with_floor(self, x):
        self.birge_ratio = max(args.floor, measured(self, x))
        return self.birge_ratio

    PosteriorDensity.calibrate_noise_scale = with_floor  # type: ignore[method-assign]
    if args.correlation == "none":
        FeatureSpace._packing_correlation = lambda self, rows, relative: np.eye(len(self.names))  # type: ignore[method-assign]
    rows = []
    for truth, seed, (problem, records, _) in searched:
        posterior = records_posterior(problem, records, seed).posterior
        row = {"truth": truth, "lab_seed": seed, "birge_ratio": posterior["birge_ratio"], "coverage": {}, "width": {}}
        for name, levels in posterior["intervals"].items():
            value = TRUTHS[truth][name]
            row["coverage"][name] = {level: levels[level]["lower"] <= value <= levels[level]["upper"]
                                     for level in LEVELS}
            row["width"][name] = {level: levels[level]["share_of_bounds"] for level in LEVELS}
            row.setdefault("interval_90", {})[name] = [levels["90"]["lower"], levels["90"]["upper"], value]
        rows.append(row)
        print(truth, seed, {n: (c["90"], round(row["width"][n]["90"], 2)) for n, c in row["coverage"].items()},
              flush=True)
    names = list(rows[0]["coverage"])
    summary = {name: {"covers_90": sum(r["coverage"][name]["90"] for r in rows),
                      "covers_50": sum(r["coverage"][name]["50"] for r in rows),
                      "median_width_90": statistics.median(r["width"][name]["90"] for r in rows)} for name in names}
    print(f"κ ≥ {args.floor:g}, {args.correlation} correlation, over {len(rows)}:", summary)
    prior = "_posterior-prior" if args.posterior_prior else ""
    out = ROOT / "docs" / "data" / f"noise_floor_{args.floor:g}_{args.correlation}{prior}{tests_label(args)}.json"
    out.write_text(json.dumps({"floor": args.floor, "correlation": args.correlation, "runs": rows,
                               "summary": summary}, indent=1))


if __name__ == "__main__":
    main()
