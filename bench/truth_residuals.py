"""Where a posterior missed the truth: each lab value's distance from the model at the truth, in its noise.

    .venv/bin/python bench/truth_residuals.py --problems hard:301 weak:302 --pressures 0 1 10 10   # as benchmarked

For each problem of bench/bayesian_benchmark.py (its search replayed from the simulation cache, nothing simulated
but the model at the truth, which the benchmark's floor ran already):
- the likelihood's χ² (its correlated noise, Birge ratio 1) at the truth and at the posterior's median, beside the
  number of lab values: a truth far above the median, and above the number of values, is one the data reject;
- per lab value, z = (lab − the model at the truth) / its noise sd, for the surrogate's trend and for the model's
  own simulation at the truth (packing 1, no surrogate error): the values that pull the posterior away from it.

A lab value whose z is large on both says that this lab's specimen lies far from the model's packing at the truth:
the draw, not the surrogate. One that is large only on the trend is the surrogate's error. Writes
docs/data/truth_residuals_<preset>_evals<N><tests>.json.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.bayesian_benchmark import (  # noqa: E402
    MODEL_PACKING_SEED,
    TRUTHS,
    add_problem_arguments,
    kept_searches,
    tests_label,
)
from bench.scatter_packings import surrogate_of  # noqa: E402
from bench.simulation_cache import CachedSimulations  # noqa: E402
from demcal.executor import simulations_of  # noqa: E402
from demcal.observations import observation, outcome_curves  # noqa: E402
from demcal.parameters import complete_microparameters  # noqa: E402
from demcal.posterior import PosteriorDensity, PosteriorSettings, sample_posterior  # noqa: E402
from demcal.presets import SAMPLE_PRESETS  # noqa: E402


def residuals_at_truth(cache: CachedSimulations, truth: str, lab_seed: int, searched) -> dict:
    problem, records, _ = searched
    space, surrogate = surrogate_of(cache, problem, records, lab_seed, {})
    density = PosteriorDensity(surrogate)
    posterior = sample_posterior(surrogate, PosteriorSettings(seed=lab_seed), list(problem.bounds))
    names = list(problem.bounds)
    at_truth = np.array([TRUTHS[truth][n] for n in names])
    median = np.array([posterior.median[n] for n in names])
    pressures = list(dict.fromkeys(t.confining_pressure_mpa for t in problem.lab_tests))
    outcomes = cache.simulator(MODEL_PACKING_SEED)(complete_microparameters(TRUTHS[truth]), pressures, 1,
                                                   simulations_of(problem.simulated_tests))
    simulated = observation(space, tuple(at_truth), False, *outcome_curves(outcomes)).features
    trend_residual = density._residuals(at_truth[None, :])[0][0]  # lab − the surrogate's trend at the truth
    sd = np.sqrt(density.noise[density.columns])
    values = []
    for i, column in enumerate(density.columns):
        feature = density.features[column]
        values.append({"name": space.names[feature], "specimen": int(density.specimens[i]),
                       "lab": float(density.lab_values[i]),
                       "z_trend": float(trend_residual[i] / sd[i]),
                       "z_simulated": float((density.lab_values[i] - simulated[feature]) / sd[i])})
    return {"truth": truth, "lab_seed": lab_seed, "lab_values": len(density.lab_values),
            "chi_square_at_truth": float(density.chi_square(at_truth[None, :])[0]),
            "chi_square_at_median": float(density.chi_square(median[None, :])[0]),
            "median": dict(zip(names, median.tolist(), strict=True)),
            "values": sorted(values, key=lambda v: -abs(v["z_simulated"]))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_problem_arguments(parser)
    args = parser.parse_args()
    cache = CachedSimulations(ROOT / "var" / "bench-bayesian" / "simulations", SAMPLE_PRESETS[args.preset])
    searched = kept_searches(cache, args)
    rows = []
    for truth, seed, run in searched:
        rows.append(residuals_at_truth(cache, truth, seed, run))
        row = rows[-1]
        print(f"{truth} {seed}: χ² at the truth {row['chi_square_at_truth']:.1f}, at the median "
              f"{row['chi_square_at_median']:.1f} ({row['lab_values']} values); largest |z|: "
              + "; ".join(f"{v['name']} (specimen {v['specimen']}) {v['z_simulated']:+.1f} simulated, "
                          f"{v['z_trend']:+.1f} trend" for v in row["values"][:3]), flush=True)
    prior = "_posterior-prior" if args.posterior_prior else ""
    out = ROOT / "docs" / "data" / \
        f"truth_residuals_{args.preset}_evals{args.max_evaluations}{tests_label(args)}{prior}.json"
    out.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
