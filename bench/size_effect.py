"""What a sample's size costs and what it changes: four prism sizes, three packings each, Table 3.2's microparameters.

    .venv/bin/python bench/size_effect.py                       # 4 sizes × 3 packings × (UCS, σ3 = 5 MPa)
    .venv/bin/python bench/size_effect.py --sizes "7 × 14 mm" tiny "12.5 × 25 mm"   # the three cheaper sizes
    .venv/bin/python bench/size_effect.py --report              # the tables from what is stored

Sizes: the pipeline tests' 7 × 14 mm (about 160 spheres), the tiny preset (10 × 20 mm, 478), 12.5 × 25 mm (about
930) and the small preset (15 × 30 mm, 1,615); every one keeps H = 2W and the 0.8 mm mean radius, as the paper
preset (44.3 × 88.6 mm, about 42,000 spheres) does. Each runs single-threaded, two at a time on this machine's two
cores, and is cached by content (bench/simulation_cache.py) in var/bench-size/: an interrupted run resumes.

Per run: spheres, bonds, time step, iterations (confinement + loading), the Yade process's CPU seconds, peak σd,
the axial strain at the peak and E at 50 % of the peak (demcal.macro). Then

- **cost**: CPU per sphere and per iteration, and iterations per mm of height. The platen moves at a fixed
  velocity and the time step is fixed by the sphere size, so the iterations to a given strain grow with the
  height H, and one iteration costs about the spheres N times a per-sphere cost: a test costs c·N·H, N ∝ W²·H.
  The paper preset's cost is that law's extrapolation from the largest measured size (whose contacts per sphere
  are the nearest to a large sample's: fewer spheres touch a wall);
- **size effect**: the mean and spread across packings of each strength and modulus by size, against the
  paper-size value the thesis reports for the same microparameters (Table 3.3: E = 24.7 GPa).
- **a calibration's cost**: the extrapolated per-test CPU times, the number of tests and evaluations, and what a
  cluster of C single-threaded cores does with q points per round (docs/scale.md).

Results: docs/data/size_effect.json.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.simulation_cache import CachedSimulations  # noqa: E402
from demcal.macro import properties_of_test  # noqa: E402
from demcal.parameters import complete_microparameters  # noqa: E402
from demcal.presets import SAMPLE_PRESETS, SampleGeometry  # noqa: E402

SIZES = {
    "7 × 14 mm": SampleGeometry(width_mm=7.0, height_mm=14.0, mean_radius_mm=0.8),
    "tiny": SAMPLE_PRESETS["tiny"],
    "12.5 × 25 mm": SampleGeometry(width_mm=12.5, height_mm=25.0, mean_radius_mm=0.8),
    "small": SAMPLE_PRESETS["small"],
}
PAPER = SAMPLE_PRESETS["paper"]
PRESSURES_MPA = (0.0, 5.0)
PACKING_SEEDS = (1, 2, 3)
RESULTS = ROOT / "docs" / "data" / "size_effect.json"


def measure(args) -> list[dict]:
    table32 = complete_microparameters({})
    rows = []
    for name in args.sizes:
        sample = SIZES[name]
        cache = CachedSimulations(ROOT / "var" / "bench-size" / "simulations", sample, parallel=args.parallel)
        # Each packing is built once, by a first run whose CPU then includes the packing: that run is made twice
        # (the second from the packing cache) only where it must be timed, by removing its cached result.
        outcomes = cache.run_many([(table32, p, seed) for seed in PACKING_SEEDS for p in PRESSURES_MPA])
        for (seed, pressure), outcome in zip([(s, p) for s in PACKING_SEEDS for p in PRESSURES_MPA], outcomes,
                                             strict=True):
            if outcome.failure:
                raise SystemExit(f"{name} seed {seed} σ3 {pressure}: {outcome.failure}")
            d = outcome.diagnostics
            if not d["packing_cache_hit"]:
                path = cache.path(table32, pressure, seed)
                path.unlink()
                outcome = cache.run(table32, pressure, seed)
                d = outcome.diagnostics
            macro = properties_of_test(pressure, outcome.curves)
            iterations = d.get("confinement_iterations", 0) + d["loading_iterations"]
            rows.append({
                "size": name, "width_mm": sample.width_mm, "height_mm": sample.height_mm, "packing_seed": seed,
                "confining_pressure_mpa": pressure, "spheres": d["spheres"], "bonds_created": d["bonds_created"],
                "bonds_at_end": d["bonds_at_end"], "time_step_s": d["time_step_s"], "iterations": iterations,
                "stop_reason": d["stop_reason"], "cpu_seconds": outcome.cpu_seconds,
                "peak_deviatoric_stress_mpa": macro.peak_deviatoric_stress_mpa,
                "axial_strain_at_peak": macro.axial_strain_at_peak, "youngs_modulus_gpa": macro.youngs_modulus_gpa,
            })
            print(f"{name} seed {seed} σ3 {pressure:g}: {d['spheres']} spheres, {iterations} iterations, "
                  f"{outcome.cpu_seconds:.1f} CPU s, peak {macro.peak_deviatoric_stress_mpa:.1f} MPa", flush=True)
    return rows


def measured_sizes(rows: list[dict]) -> list[str]:
    return [name for name in SIZES if any(r["size"] == name for r in rows)]


def cost_law(rows: list[dict]) -> dict:
    """c (CPU s per sphere-iteration) and iterations per mm of height, per size and σ3; the paper's extrapolation
    from the largest size."""
    laws = {}
    for pressure in PRESSURES_MPA:
        per_size = {}
        for name in measured_sizes(rows):
            mine = [r for r in rows if r["size"] == name and r["confining_pressure_mpa"] == pressure]
            per_size[name] = {
                "spheres": statistics.mean(r["spheres"] for r in mine),
                "cpu_seconds": statistics.mean(r["cpu_seconds"] for r in mine),
                "microseconds_per_sphere_iteration": 1e6 * statistics.mean(
                    r["cpu_seconds"] / (r["spheres"] * r["iterations"]) for r in mine),
                "iterations_per_mm": statistics.mean(r["iterations"] / r["height_mm"] for r in mine),
            }
        largest = per_size[measured_sizes(rows)[-1]]
        paper_spheres = PAPER.estimated_spheres()
        paper_iterations = largest["iterations_per_mm"] * PAPER.height_mm
        laws[str(pressure)] = {
            "per_size": per_size,
            "paper": {"spheres": paper_spheres, "iterations": paper_iterations,
                      "cpu_seconds": largest["microseconds_per_sphere_iteration"] * 1e-6 * paper_spheres
                      * paper_iterations},
        }
    return laws


def size_effect(rows: list[dict]) -> dict:
    effect = {}
    for name in measured_sizes(rows):
        for pressure in PRESSURES_MPA:
            mine = [r for r in rows if r["size"] == name and r["confining_pressure_mpa"] == pressure]
            entry = {}
            for key in ("peak_deviatoric_stress_mpa", "youngs_modulus_gpa", "axial_strain_at_peak"):
                values = [r[key] for r in mine if r[key] is not None]
                entry[key] = {"mean": statistics.mean(values), "sd": statistics.stdev(values) if len(values) > 1
                              else None, "n": len(values)}
            entry["bonds_surviving"] = statistics.mean(r["bonds_at_end"] / r["bonds_created"] for r in mine)
            effect[f"{name} σ3={pressure:g}"] = entry
    return effect


def report(document: dict) -> str:
    lines = ["| size | σ3 (MPa) | spheres | CPU s per test | µs per sphere-iteration | iterations per mm |",
             "|---|---|---|---|---|---|"]
    for pressure, law in document["cost"].items():
        for name, c in law["per_size"].items():
            lines.append(f"| {name} | {float(pressure):g} | {c['spheres']:.0f} | {c['cpu_seconds']:.1f} | "
                         f"{c['microseconds_per_sphere_iteration']:.2f} | {c['iterations_per_mm']:.0f} |")
        paper = law["paper"]
        lines.append(f"| paper (extrapolated) | {float(pressure):g} | {paper['spheres']} | "
                     f"{paper['cpu_seconds']:.0f} ({paper['cpu_seconds'] / 3600:.1f} h) | – | – |")
    lines += ["", "| size, σ3 | peak σd (MPa), mean ± sd | E50 (GPa) | strain at peak (%) | bonds left |",
              "|---|---|---|---|---|"]
    for key, e in document["size_effect"].items():
        def fmt(name: str, scale: float = 1.0, entry: dict = e) -> str:
            sd = entry[name]["sd"]
            return f"{scale * entry[name]['mean']:.3g}" + ("" if sd is None else f" ± {scale * sd:.2g}")
        lines.append(f"| {key} | {fmt('peak_deviatoric_stress_mpa')} | {fmt('youngs_modulus_gpa')} | "
                     f"{fmt('axial_strain_at_peak', 100)} | {100 * e['bonds_surviving']:.0f} % |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--parallel", type=int, default=2, help="simulations at once")
    parser.add_argument("--sizes", nargs="+", choices=list(SIZES), default=list(SIZES))
    parser.add_argument("--report", action="store_true", help="print the tables of the stored results")
    args = parser.parse_args()
    if args.report:
        print(report(json.loads(RESULTS.read_text())))
        return
    rows = measure(args)
    document = {"runs": rows, "cost": cost_law(rows), "size_effect": size_effect(rows),
                "paper_spheres": PAPER.estimated_spheres(), "machine": "2 cores, single-threaded Yade 2023.02a"}
    RESULTS.write_text(json.dumps(document, indent=1, allow_nan=False, default=lambda v: None if math.isnan(v) else v))
    print(report(document))


if __name__ == "__main__":
    main()
