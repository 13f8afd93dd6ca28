"""The scatter between packings of one preset, measured once on many packings: the noise prior of a calibration.

    .venv/bin/python bench/packing_scatter.py                  # tiny: 6 truths × 8 packings × 5 tests, ~45 CPU min
    .venv/bin/python bench/packing_scatter.py --preset small --truths tough glassy --pressures 0 1 10   # ~30 CPU min

A calibration measures the scatter between packings at its scatter points: 2 points × 3 packings, 4 degrees of
freedom for each of its ~17 features. Such an estimate is itself scattered (a variance from 4 degrees of freedom
is below half the true one one time in five), and a feature whose scatter it underestimates reads the lab
specimen's own deviation as evidence (docs/benchmarks.md, "Why they miss"). This measures the same scatter on
`--packings` packings at each of the tuning truths (bench/bayesian_benchmark.py's first six, never the drawn
problems'), for the tests a calibration runs (UCS, σ3 = 1, 5 and 10 MPa, the disc):

- per test and compression feature (demcal.surrogate.COMPRESSION_FEATURES) and the disc's tensile strength: one
  specimen's relative sd between packings (the volumetric strain at the peak, which changes sign: its sd in
  percent), pooled over the truths as a mean variance, with its degrees of freedom;
- the worst packing's deviation in sds (the tails: are one packing's features out together?);
- the correlation of one packing's deviations between the features, pooled over the truths.

Writes docs/data/packing_scatter_<preset>.json (every value) and demcal/data/packing_scatter_<preset>.json (the
sample, the sds and the correlation: what `demcal.scatter_prior` reads as the preset's noise prior).
Results: docs/benchmarks.md ("The packing scatter measured once per preset").
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.bayesian_benchmark import TRUTHS  # noqa: E402
from bench.simulation_cache import CachedSimulations  # noqa: E402
from demcal.parameters import complete_microparameters  # noqa: E402
from demcal.presets import SAMPLE_PRESETS  # noqa: E402
from demcal.scatter_prior import MEASURED  # noqa: E402
from demcal.surrogate import COMPRESSION_FEATURES, compression_features  # noqa: E402

TUNING_TRUTHS = ("soft", "dense", "brittle", "tough", "granular", "glassy")
PRESSURES_MPA = (0.0, 1.0, 5.0, 10.0)
SIGNED = {"volumetric_strain_at_peak_percent"}
"""Features that change sign across the parameters: their scatter is absolute, not a share of the value."""


def features_of(cache: CachedSimulations, truth: str, packings: range,
                pressures: tuple[float, ...] = PRESSURES_MPA) -> dict[str, np.ndarray]:
    """Feature name → its value on each packing (NaN where unreadable or failed)."""
    values = complete_microparameters(TRUTHS[truth])
    asked = [(values, p, seed) for p in pressures for seed in packings] + \
        [(values, None, seed) for seed in packings]
    runs = cache.run_many(asked)
    table: dict[str, list[float]] = {}
    for (_, pressure, _), run in zip(asked, runs, strict=True):
        if pressure is None:
            table.setdefault("Brazilian: tensile_strength_mpa", []).append(
                float(run.curves.tensile_strength_mpa) if run.curves is not None else np.nan)
            continue
        row = compression_features(run.curves) if run.curves is not None else np.full(len(COMPRESSION_FEATURES),
                                                                                       np.nan)
        for kind, value in zip(COMPRESSION_FEATURES, row, strict=True):
            table.setdefault(f"σ3 = {pressure:g} MPa: {kind}", []).append(float(value))
    return {name: np.array(v) for name, v in table.items()}


def pooled(per_truth: list[dict[str, np.ndarray]]) -> dict[str, dict]:
    out = {}
    for name in per_truth[0]:
        signed = name.split(": ")[-1] in SIGNED
        squares, dof, worst = 0.0, 0, 0.0
        for table in per_truth:
            v = table[name][np.isfinite(table[name])]
            if len(v) < 2 or (not signed and v.mean() == 0):
                continue
            scaled = v if signed else v / abs(v.mean())
            squares += float(np.sum((scaled - scaled.mean()) ** 2))
            dof += len(v) - 1
            worst = max(worst, float(np.max(np.abs(scaled - scaled.mean())) / max(scaled.std(ddof=1), 1e-300)))
        if dof:
            out[name] = {"sd": (squares / dof) ** 0.5, "relative": not signed, "degrees_of_freedom": dof,
                         "worst_packing_sds": worst}
    return out


def correlation(per_truth: list[dict[str, np.ndarray]], names: list[str]) -> list[list[float]]:
    """names × names: the correlation of one packing's deviations from its truth's mean (shares of the mean, the
    signed features' in percent), pooled over the truths; pairs with fewer than 3 packings read are 0."""
    deviations = []
    for table in per_truth:
        rows = np.array([table[n] for n in names]).T  # packings × names
        mean = np.nanmean(rows, axis=0)
        scale = np.array([1.0 if n.split(": ")[-1] in SIGNED else abs(m) for n, m in zip(names, mean, strict=True)])
        deviations.append((rows - mean) / scale)
    z = np.concatenate(deviations)
    finite = np.isfinite(z)
    z0 = np.where(finite, z, 0.0)
    both = finite.T.astype(float) @ finite.astype(float)
    covariance = (z0.T @ z0) / np.maximum(both, 1.0)
    sd = np.sqrt(np.diag(covariance))
    matrix = np.where(both >= 3, covariance / np.outer(sd, sd), 0.0)
    np.fill_diagonal(matrix, 1.0)
    return matrix.round(4).tolist()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="tiny", choices=sorted(SAMPLE_PRESETS))
    parser.add_argument("--packings", type=int, default=8, help="packing seeds 1 … N at every truth")
    parser.add_argument("--truths", nargs="+", default=list(TUNING_TRUTHS), choices=sorted(TRUTHS))
    parser.add_argument("--pressures", nargs="+", type=float, default=list(PRESSURES_MPA),
                        help="the triaxials' σ3 (MPa); a calibration's σ3 between them is interpolated")
    args = parser.parse_args()
    cache = CachedSimulations(ROOT / "var" / "bench-bayesian" / "simulations", SAMPLE_PRESETS[args.preset])
    per_truth = []
    for truth in args.truths:
        per_truth.append(features_of(cache, truth, range(1, args.packings + 1), tuple(args.pressures)))
        print(truth, "done", flush=True)
    scatter = pooled(per_truth)
    for name, row in scatter.items():
        unit = "" if row["relative"] else " (absolute, %)"
        print(f"{name:55s} sd {row['sd']:.4f}{unit} dof {row['degrees_of_freedom']} "
              f"worst {row['worst_packing_sds']:.1f} sd")
    names = list(scatter)
    report = {"preset": args.preset, "truths": args.truths, "packings": args.packings,
              "pressures_mpa": args.pressures, "scatter": scatter,
              "correlation": {"names": names, "matrix": correlation(per_truth, names)},
              "values": [{"truth": t, **{k: [round(float(x), 5) if np.isfinite(x) else None for x in v]
                                       for k, v in table.items()}}
                         for t, table in zip(args.truths, per_truth, strict=True)]}
    (ROOT / "docs" / "data" / f"packing_scatter_{args.preset}.json").write_text(
        json.dumps(report, indent=1, allow_nan=False))
    geometry = SAMPLE_PRESETS[args.preset].to_dict()
    del geometry["packing_seed"]
    prior = {"preset": args.preset, "geometry": geometry, "measured_by": "bench/packing_scatter.py",
             "truths": args.truths, "packings": args.packings, "pressures_mpa": args.pressures,
             "scatter": {name: {k: row[k] for k in ("sd", "relative", "degrees_of_freedom")}
                         for name, row in scatter.items()},
             "correlation": report["correlation"]}
    (MEASURED / f"packing_scatter_{args.preset}.json").write_text(json.dumps(prior, indent=1, allow_nan=False))


if __name__ == "__main__":
    main()
