"""The posterior of the bayesian benchmark's own designs, recomputed with other features or without the disc.

    .venv/bin/python bench/posterior_variants.py --lab-seeds 202      # after bench/bayesian_benchmark.py's runs

For each problem of bench/bayesian_benchmark.py (24 evaluations, q = 6, scatter points 2; its simulations cached in
var/bench-bayesian/), the search is replayed from the cache (no new simulation where the benchmark ran) and its
evaluations' posterior is computed four ways: with the compression features as they are or with a post-peak one
added (the axial strain from the peak to where σd first falls below 95 % of it), and with or without the Brazilian
disc's strength (`--variants`: also a Student t likelihood in place of the Gaussian). The design stays the
benchmark's: what changes is only what the posterior reads off it. Prints a line per variant (90 % and 50 %
coverage and width per parameter, the bands that miss their lab value); writes
docs/data/posterior_variants_tiny_lab<seeds>.json. Results: docs/benchmarks.md ("What the φb bias is not").
"""

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import demcal.posterior as posterior_module  # noqa: E402
import demcal.surrogate as surrogate_module  # noqa: E402
from bench.bayesian_benchmark import TRUTHS, records_posterior, search  # noqa: E402
from bench.simulation_cache import CachedSimulations  # noqa: E402
from demcal.presets import SAMPLE_PRESETS  # noqa: E402

BASE_FEATURES = surrogate_module.COMPRESSION_FEATURES
base_features = surrogate_module.compression_features
POST_PEAK_LEVEL = 0.95


def post_peak_strain_percent(curves) -> float:
    """Axial strain from the peak to where σd first falls below POST_PEAK_LEVEL of it after the peak, in %."""
    stress, axial = curves.deviatoric_stress_mpa, curves.axial_strain
    if len(stress) < 2 or not np.all(np.isfinite(stress)):
        return math.nan
    k = int(np.argmax(stress))
    level = POST_PEAK_LEVEL * stress[k]
    below = np.nonzero(stress[k:] < level)[0]
    if not len(below):
        return math.nan
    j = k + int(below[0])
    s0, s1, e0, e1 = stress[j - 1], stress[j], axial[j - 1], axial[j]
    strain = e0 + (level - s0) / (s1 - s0) * (e1 - e0) if s1 != s0 else e1
    return 100.0 * float(strain - axial[k])


def with_post_peak(curves) -> np.ndarray:
    return np.append(base_features(curves), post_peak_strain_percent(curves))


def use(post_peak: bool) -> None:
    names = BASE_FEATURES + (("post_peak_strain_percent",) if post_peak else ())
    surrogate_module.COMPRESSION_FEATURES = names
    posterior_module.COMPRESSION_FEATURES = names
    surrogate_module.compression_features = with_post_peak if post_peak else base_features


STUDENT_DOF = 4.0
"""The pooled packing scatter's degrees of freedom (2 scatter points × 3 packings)."""
gaussian_density = posterior_module.PosteriorDensity.__call__


def student_t_density(self, x: np.ndarray) -> np.ndarray:
    """log p(θ | lab) with a multivariate Student t of STUDENT_DOF degrees of freedom in place of the Gaussian."""
    chi_square, log_determinant = self._chi_square_and_log_determinant(x)
    success = 1.0 - self.surrogate.failure_probability(x)
    values = len(self.lab_values)
    return -0.5 * (STUDENT_DOF + values) * np.log1p(chi_square / STUDENT_DOF) - 0.5 * log_determinant \
        + np.log(np.maximum(success, 1e-12))


VARIANTS = {  # name: (post-peak feature, the disc's strength, Student t likelihood)
    "as benchmarked": (False, True, False),
    "without the disc": (False, False, False),
    "post-peak feature": (True, True, False),
    "post-peak feature, without the disc": (True, False, False),
    "Student t": (False, True, True),
}


def variant(problem, records, lab_seed, post_peak: bool, disc: bool, student_t: bool = False) -> dict:
    use(post_peak)
    posterior_module.PosteriorDensity.__call__ = student_t_density if student_t else gaussian_density
    uncertainty = records_posterior(problem, records, lab_seed, None if disc else [])
    use(False)
    posterior_module.PosteriorDensity.__call__ = gaussian_density
    return uncertainty.posterior or {"intervals": {}}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--lab-seeds", nargs="+", type=int, default=[201])
    parser.add_argument("--truths", nargs="+", default=list(TRUTHS)[:3])
    parser.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=list(VARIANTS)[:4])
    cli = parser.parse_args()
    args = argparse.Namespace(preset="tiny", max_evaluations=24, batch_size=6, pressures=[0.0, 1.0, 10.0],
                              brazilian=True, predict_pressure=5.0, scatter_points=2, lab_data="curves", parallel=2)
    cache = CachedSimulations(ROOT / "var" / "bench-bayesian" / "simulations", SAMPLE_PRESETS["tiny"], parallel=2)
    out = []
    for truth in cli.truths:
        for seed in cli.lab_seeds:
            problem, records, _ = search(cache, "bayesian", truth, seed, args)
            for name in cli.variants:
                post_peak, disc, student_t = VARIANTS[name]
                posterior = variant(problem, records, seed, post_peak, disc, student_t)
                row = {"truth": truth, "lab_seed": seed, "variant": name, "post_peak": post_peak, "disc": disc,
                       "student_t": student_t, "intervals": {}}
                for parameter, levels in posterior["intervals"].items():
                    value = TRUTHS[truth][parameter]
                    row["intervals"][parameter] = {
                        level: [levels[level]["lower"], levels[level]["upper"], levels[level]["share_of_bounds"],
                                levels[level]["lower"] <= value <= levels[level]["upper"]]
                        for level in ("50", "90")}
                row["median"] = posterior.get("median")
                row["bands"] = [(b["name"], b["covers_lab"]) for b in posterior.get("bands", [])]
                out.append(row)
                cells = " ".join(f"{n}: 90 {'Y' if v['90'][3] else 'n'} {100 * v['90'][2]:.0f}% "
                                 f"50 {'Y' if v['50'][3] else 'n'} {100 * v['50'][2]:.0f}%"
                                 for n, v in row["intervals"].items())
                missed = [n for n, c in row["bands"] if not c]
                print(f"{truth} {seed} {name} | {cells} | bands missed {missed}", flush=True)
    suffix = "" if cli.variants == list(VARIANTS)[:4] else "_" + "-".join(v.replace(" ", "").replace(",", "")
                                                                          for v in cli.variants)
    name = f"posterior_variants_tiny_lab{'-'.join(map(str, cli.lab_seeds))}{suffix}.json"
    (ROOT / "docs" / "data" / name).write_text(json.dumps(out))


if __name__ == "__main__":
    main()
