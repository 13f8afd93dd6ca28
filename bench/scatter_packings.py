"""Why the bayesian design's scatter points run on packings of their own, and how loose φb is at tiny.

    .venv/bin/python bench/scatter_packings.py       # after bench/bayesian_benchmark.py's 9 tiny problems

Three measurements, every simulation cached (var/bench-bayesian/simulations, as bench/bayesian_benchmark.py):

1. **The scatter between packings at the truths.** Each of the benchmark's three truths at σ3 = 1 and 10 MPa on
   packings 1–8: the relative sd of the peak σd over packings 1–3 (what two scatter points on the same 3 packings
   measure, however many points) against all 8.
2. **The posterior of the benchmark's 9 designs** (24 evaluations, q = 6, searched with the scatter points on
   packings 1–3), recomputed with its second scatter point re-run on packings of its own (1, 4, 5) as the method
   now does; the searches' later rounds are kept as they were.
3. **The local bound on each interval (Cramér–Rao).** At the truth, the surrogate's sensitivities of the lab
   values J and the measured noise C give the Fisher information JᵀC⁻¹J: the narrowest 90 % interval these lab
   tests allow there, as a share of the bounds, for both kinds of scatter points; and which lab values carry φb.

Writes docs/data/scatter_packings_tiny.json. Results: docs/benchmarks.md ("The scatter points' own packings").
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.bayesian_benchmark import MODEL_PACKING_SEED, TRUTHS, records_observations, search  # noqa: E402
from bench.simulation_cache import CachedSimulations  # noqa: E402
from demcal.bayes import BayesianSettings  # noqa: E402
from demcal.executor import simulations_of  # noqa: E402
from demcal.macro import properties_of_test  # noqa: E402
from demcal.multifidelity import fit_surrogate  # noqa: E402
from demcal.parameters import complete_microparameters  # noqa: E402
from demcal.posterior import PosteriorDensity, PosteriorSettings, sample_posterior  # noqa: E402
from demcal.presets import SAMPLE_PRESETS  # noqa: E402

BENCHMARK_TRUTHS = ("soft", "dense", "brittle")
LAB_SEEDS = (201, 202, 203)
OWN_PACKINGS = {1: (0, 3, 4)}
"""Evaluation index → packings: the second scatter point as `BayesianSettings.scatter_packings_of` now runs it."""
SCATTER_PACKING_SEEDS = tuple(range(1, 9))


def same_packings(self: BayesianSettings, design_index: int) -> tuple[int, ...]:
    """The scatter points' packings as the benchmark's searches ran them: every one on packings 0 … P − 1."""
    return tuple(range(self.scatter_packings)) if design_index < self.scatter_points else ()


def truth_scatter(cache: CachedSimulations) -> list[dict]:
    rows = []
    for truth in BENCHMARK_TRUTHS:
        values = complete_microparameters(TRUTHS[truth])
        for pressure in (1.0, 10.0):
            runs = cache.run_many([(values, pressure, seed) for seed in SCATTER_PACKING_SEEDS])
            peaks = np.array([properties_of_test(pressure, r.curves).peak_deviatoric_stress_mpa for r in runs])
            rows.append({"truth": truth, "confining_pressure_mpa": pressure, "peaks_mpa": peaks.round(2).tolist(),
                         "relative_sd_packings_1_to_3": float(peaks[:3].std(ddof=1) / peaks[:3].mean()),
                         "relative_sd_all": float(peaks.std(ddof=1) / peaks.mean())})
            print(rows[-1], flush=True)
    return rows


def surrogate_of(cache: CachedSimulations, problem, records, seed: int, packings: dict[int, tuple[int, ...]]):
    """The surrogate of a search's evaluations, those in `packings` re-run on the packings given."""
    simulate = cache.simulator(MODEL_PACKING_SEED)
    pressures = list(dict.fromkeys(t.confining_pressure_mpa for t in problem.lab_tests))
    rerun = [dataclasses.replace(r, outcomes=simulate(complete_microparameters(r.parameters), pressures,
                                                      packings[r.index], simulations_of(problem.simulated_tests)))
             if r.index in packings else r for r in records]
    space, seen = records_observations(problem, rerun, problem.simulated_tests)
    return space, fit_surrogate(list(problem.bounds.values()), space, seen[False], [], seed)


def local_bound(surrogate, space, problem, truth: str) -> dict:
    """The Cramér–Rao 90 % width at the truth per parameter (share of the bounds), and φb's information by lab
    value (shares of the diagonal information)."""
    density = PosteriorDensity(surrogate)
    names = list(problem.bounds)
    widths = np.array([high - low for low, high in problem.bounds.values()])
    jacobian = density.trend_slopes(np.array([TRUTHS[truth][n] for n in names]))[0]
    noise = density.noise_covariance if density.noise_covariance is not None \
        else np.diag(density.noise[density.columns])
    information = jacobian.T @ np.linalg.solve(noise, jacobian)
    shares = 2 * 1.645 * np.sqrt(np.diag(np.linalg.inv(information))) / widths
    phi = jacobian[:, 0] ** 2 / np.diag(noise)
    carried = {space.names[density.features[c]]: float(v / phi.sum()) for c, v in zip(density.columns, phi,
                                                                                       strict=True)}
    return {"width_90": dict(zip(names, shares.tolist(), strict=True)),
            "phi_b_information": dict(sorted(carried.items(), key=lambda kv: -kv[1])[:3])}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.parse_args()
    args = argparse.Namespace(preset="tiny", max_evaluations=24, batch_size=6, pressures=[0.0, 1.0, 10.0],
                              brazilian=True, predict_pressure=5.0, scatter_points=2, lab_data="curves")
    cache = CachedSimulations(ROOT / "var" / "bench-bayesian" / "simulations", SAMPLE_PRESETS["tiny"], parallel=2)
    report: dict = {"truth_scatter": truth_scatter(cache), "problems": []}
    BayesianSettings.scatter_packings_of = same_packings  # type: ignore[method-assign]  # replay as searched
    for truth in BENCHMARK_TRUTHS:
        for seed in LAB_SEEDS:
            problem, records, _ = search(cache, "bayesian", truth, seed, args)
            for scheme, packings in (("same packings", {}), ("own packings", OWN_PACKINGS)):
                space, surrogate = surrogate_of(cache, problem, records, seed, packings)
                posterior = sample_posterior(surrogate, PosteriorSettings(seed=seed), list(problem.bounds))
                row = {"truth": truth, "lab_seed": seed, "scheme": scheme, "intervals": {},
                       "birge_ratio": posterior.birge_ratio if posterior else None,
                       "bands_missed": [b.name for b in posterior.bands if not b.covers_lab] if posterior else None,
                       **local_bound(surrogate, space, problem, truth)}
                for name, levels in (posterior.intervals.items() if posterior else []):
                    value = TRUTHS[truth][name]
                    row["intervals"][name] = {level: {"lower": levels[level].lower, "upper": levels[level].upper,
                                                      "share_of_bounds": levels[level].share_of_bounds,
                                                      "covers": levels[level].lower <= value <= levels[level].upper}
                                              for level in ("50", "90")}
                report["problems"].append(row)
                print(truth, seed, scheme, {n: (v["90"]["covers"], round(v["90"]["share_of_bounds"], 2))
                                            for n, v in row["intervals"].items()},
                      {n: round(v, 2) for n, v in row["width_90"].items()}, flush=True)
    for scheme in ("same packings", "own packings"):
        rows = [r for r in report["problems"] if r["scheme"] == scheme]
        summary = {}
        for name in rows[0]["intervals"]:
            summary[name] = {
                "covers_90": sum(r["intervals"][name]["90"]["covers"] for r in rows),
                "covers_50": sum(r["intervals"][name]["50"]["covers"] for r in rows),
                "median_width_90": float(np.median([r["intervals"][name]["90"]["share_of_bounds"] for r in rows])),
                "median_local_bound_90": float(np.median([r["width_90"][name] for r in rows]))}
        report.setdefault("summary", {})[scheme] = summary
        print(scheme, summary, flush=True)
    (ROOT / "docs" / "data" / "scatter_packings_tiny.json").write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
