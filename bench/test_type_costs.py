"""What each lab-test type costs to simulate at each preset, and what the preset's size does to the rock.

    nice -n 19 .venv/bin/python bench/test_type_costs.py                 # tiny, small, medium: about 1.5 CPU-h
    .venv/bin/python bench/test_type_costs.py --report                   # the tables and the plot from the JSON

Table 3.2's microparameters on packing seed 1: triaxials at σ3 = 1 and 10 MPa, an unconfined (UCS) test and a
Brazilian disc, one each per preset. Each runs in a child process of its own, one at a time, so that its Yade
process's peak memory (max RSS) is its own; each is cached on disk as the other benchmarks' runs are
(var/bench-heldout/simulations), so a second call simulates nothing and reports what was measured. Recorded per
run: spheres, bonds, time step, iterations, the packing's build, the Yade process's CPU (less the packing's build
where the run built it), wall time, peak memory, and the macro properties (peak σd, E50, ν, UCS, σt, UCS/σt).

The cost law fitted from them: CPU = c(N) · N · iterations, with c linear in log N, and iterations = k(σ3) · H
(the platen's fixed velocity); the paper preset (never run here) is its extrapolation. Results:
docs/data/test_type_costs.json and the plot docs/test_type_costs.png.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.paper_run import stored_runs  # noqa: E402
from demcal.presets import SAMPLE_PRESETS, BrazilianProtocol  # noqa: E402

RESULTS = ROOT / "docs" / "data" / "test_type_costs.json"
PLOT = ROOT / "docs" / "test_type_costs.png"
CACHE = ROOT / "var" / "bench-heldout" / "simulations"
TESTS = {"unconfined (UCS)": 0.0, "Brazilian disc": None, "triaxial, σ3 = 1 MPa": 1.0, "triaxial, σ3 = 10 MPa": 10.0}
"""The cheapest test of each packing first: it builds the packing, and runs again to measure the test alone."""
PRESETS = ("tiny", "small", "medium")


def measure_one(preset: str, test: str) -> dict:
    """One run, in this (child) process: its diagnostics, its macro properties and its Yade process's memory."""
    from bench.simulation_cache import CachedSimulations
    from demcal.macro import properties_of_test
    from demcal.parameters import complete_microparameters

    pressure, table32 = TESTS[test], complete_microparameters({})
    cache = CachedSimulations(CACHE, SAMPLE_PRESETS[preset], parallel=1)
    path = cache.path(table32, pressure, 1)
    cached = path.exists()
    started = time.monotonic()
    outcome = cache.run(table32, pressure, 1)
    if outcome.failure:
        raise SystemExit(f"{preset} {test}: {outcome.failure}\n{outcome.log_tail}")
    packing_cpu_seconds = None
    if not outcome.diagnostics["packing_cache_hit"]:
        # It built its packing: run it again on the cached packing, and the difference is the build's CPU.
        built = outcome
        path.rename(path.with_suffix(".built"))
        cached, started = False, time.monotonic()
        outcome = cache.run(table32, pressure, 1)
        packing_cpu_seconds = built.diagnostics["cpu_seconds"] - outcome.diagnostics["cpu_seconds"]
    d = outcome.diagnostics
    row = {"preset": preset, "test": test, "confining_pressure_mpa": pressure,
           "height_mm": SAMPLE_PRESETS[preset].brazilian_disc(BrazilianProtocol()).height_mm if pressure is None
           else SAMPLE_PRESETS[preset].height_mm,
           **{key: d.get(key) for key in ("spheres", "bonds_created", "bonds_at_end", "time_step_s",
                                          "confinement_iterations", "loading_iterations", "stop_reason",
                                          "packing_cache_hit", "packing_seconds")},
           "cpu_seconds": d["cpu_seconds"], "packing_cpu_seconds": packing_cpu_seconds,
           "wall_seconds": outcome.duration_s,
           "max_rss_mb": None if cached else resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024,
           "measured_at": time.strftime("%Y-%m-%d") if not cached else None, "bench_wall_s": time.monotonic() - started}
    row["iterations"] = (row["confinement_iterations"] or 0) + row["loading_iterations"]
    if pressure is None:
        row["tensile_strength_mpa"] = outcome.specimen.tensile_strength_mpa
    else:
        macro = properties_of_test(pressure, outcome.curves)
        row.update(peak_deviatoric_stress_mpa=macro.peak_deviatoric_stress_mpa,
                   axial_strain_at_peak=macro.axial_strain_at_peak, youngs_modulus_gpa=macro.youngs_modulus_gpa,
                   poissons_ratio=macro.poissons_ratio)
    return row


def measure(presets: list[str], tests: list[str], previous: list[dict]) -> list[dict]:
    """Every preset's tests in turn, the results written after each (an interrupted run keeps what it measured)."""
    kept = {(r["preset"], r["test"]): r for r in previous}
    rows = [r for r in previous if r["preset"] not in presets or r["test"] not in tests]
    for preset in presets:
        for test in tests:
            child = subprocess.run([sys.executable, __file__, "--one", preset, test], capture_output=True, text=True)
            if child.returncode:
                raise SystemExit(child.stderr[-3000:])
            row = json.loads(child.stdout.splitlines()[-1])
            if row["max_rss_mb"] is None and (preset, test) in kept:  # read back from the cache: keep what was measured
                row.update({k: kept[(preset, test)].get(k) for k in ("max_rss_mb", "measured_at",
                                                                       "packing_cpu_seconds")})
            rows.append(row)
            write(rows)
            print(f"{preset} {test}: {row['spheres']} spheres, {row['iterations']} iterations, "
                  f"{row['cpu_seconds']:.0f} s CPU", file=sys.stderr, flush=True)
    return rows


def paper_rows() -> list[dict]:
    """bench/paper_run.py's tests (docs/data/paper_run.json) as rows of this table. A run that built its packing
    counts the build in its Yade CPU (the same process): its `packing_cpu_seconds` is taken off."""
    rows = []
    for run in stored_runs():
        pressure = run["confining_pressure_mpa"]
        test = next(name for name, p in TESTS.items() if p == pressure)
        packing_cpu_seconds = run["packing_cpu_seconds"] or 0.0
        rows.append({
            "preset": "paper", "test": test, "confining_pressure_mpa": pressure,
            "height_mm": SAMPLE_PRESETS["paper"].height_mm,
            **{key: run[key] for key in ("spheres", "bonds_created", "bonds_at_end", "time_step_s",
                                         "confinement_iterations", "loading_iterations", "stop_reason",
                                         "packing_cache_hit", "packing_seconds", "max_rss_mb")},
            "cpu_seconds": run["cpu_seconds"] - packing_cpu_seconds,
            "packing_cpu_seconds": packing_cpu_seconds if not run["packing_cache_hit"] else None,
            "wall_seconds": run["duration_s"], "measured_at": run.get("measured_at"),
            "iterations": run["confinement_iterations"] + run["loading_iterations"],
            **{key: run[key] for key in ("peak_deviatoric_stress_mpa", "axial_strain_at_peak", "youngs_modulus_gpa",
                                         "poissons_ratio")}})
    return rows


def write(rows: list[dict]) -> None:
    order = list(SAMPLE_PRESETS)
    rows = sorted(rows, key=lambda r: (order.index(r["preset"]), list(TESTS).index(r["test"])))
    RESULTS.write_text(json.dumps({"runs": rows, "cost_law": cost_law(rows), "macro": macro_by_preset(rows),
                                   "machine": f"2 cores ({cpu_model()}), single-threaded Yade 2023.02a"},
                                  indent=1))


def cpu_model() -> str:
    """The processor's name, as the kernel gives it: CPU times are only comparable on the same one."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return "unknown processor"
    return next((line.split(":", 1)[1].strip() for line in lines if line.startswith("model name")), "unknown")


def cost_law(rows: list[dict]) -> dict:
    """c(N) = a + b·ln N (s per sphere-iteration), least squares over every run; iterations per mm of height per
    test; the paper preset's extrapolation."""
    n = np.array([r["spheres"] for r in rows], dtype=float)
    c = np.array([r["cpu_seconds"] / (r["spheres"] * r["iterations"]) for r in rows])
    b, a = np.polyfit(np.log(n), c, 1) if len(set(n)) > 1 else (0.0, float(np.mean(c)))
    law = {"c_intercept_s": float(a), "c_per_ln_spheres_s": float(b), "tests": {}}
    paper = SAMPLE_PRESETS["paper"]
    for test, pressure in TESTS.items():
        mine = [r for r in rows if r["test"] == test]
        if not mine:
            continue
        per_mm = statistics.mean(r["iterations"] / r["height_mm"] for r in mine)
        height = paper.brazilian_disc(BrazilianProtocol()).height_mm if pressure is None else paper.height_mm
        spheres = (paper.brazilian_disc(BrazilianProtocol()) if pressure is None else paper).estimated_spheres()
        iterations = per_mm * height
        per_sphere_iteration = a + b * math.log(spheres)
        law["tests"][test] = {"iterations_per_mm": per_mm, "paper_spheres": spheres, "paper_iterations": iterations,
                              "paper_cpu_seconds": per_sphere_iteration * spheres * iterations}
    built = [r for r in rows if r.get("packing_cpu_seconds")]
    if len(built) >= 2:  # the packing's build: CPU = A·N^p
        p, log_a = np.polyfit(np.log([packed_spheres(r) for r in built]),
                              np.log([r["packing_cpu_seconds"] for r in built]), 1)
        law["packing"] = {"exponent": float(p), "coefficient_s": float(math.exp(log_a)),
                          "paper_prism_cpu_seconds": float(math.exp(log_a) * paper.estimated_spheres() ** p)}
    law["residuals_percent"] = [float(100 * (ci / (a + b * math.log(ni)) - 1)) for ci, ni in zip(c, n, strict=True)]
    return law


def packed_spheres(row: dict) -> int:
    """The spheres of the packing a test's run built: the prism's own, or for a disc the D × t × D box it is cut
    from (its diagnostics count the disc's)."""
    if row["confining_pressure_mpa"] is not None:
        return int(row["spheres"])
    return SAMPLE_PRESETS[row["preset"]].brazilian_disc(BrazilianProtocol()).estimated_spheres()


def macro_by_preset(rows: list[dict]) -> dict:
    out = {}
    for preset in dict.fromkeys(r["preset"] for r in rows):
        mine = {r["test"]: r for r in rows if r["preset"] == preset}
        ucs = mine.get("unconfined (UCS)", {}).get("peak_deviatoric_stress_mpa")
        tensile = mine.get("Brazilian disc", {}).get("tensile_strength_mpa")
        out[preset] = {"ucs_mpa": ucs, "tensile_strength_mpa": tensile,
                       "ucs_to_tensile_ratio": ucs / tensile if ucs and tensile else None}
    return out


def _cell(value: float | None, spec: str) -> str:
    return "–" if value is None else format(value, spec)


def report(document: dict) -> str:
    lines = ["| preset | test | spheres | bonds created → left | time step (µs) | iterations | Yade CPU (s) | wall (s) "
             "| peak RSS (MB) | peak σd or σt (MPa) | E50 (GPa) | ν |", "|" + "---|" * 12]
    for r in document["runs"]:
        strength = r.get("tensile_strength_mpa") or r.get("peak_deviatoric_stress_mpa")
        cells = [r["preset"], r["test"], f"{r['spheres']:,}", f"{r['bonds_created']:,} → {r['bonds_at_end']:,}",
                 f"{1e6 * r['time_step_s']:.3g}", f"{r['iterations']:,}", f"{r['cpu_seconds']:.0f}",
                 f"{r['wall_seconds']:.0f}", _cell(r["max_rss_mb"], ".0f"), f"{strength:.3g}",
                 _cell(r.get("youngs_modulus_gpa"), ".3g"), _cell(r.get("poissons_ratio"), ".2f")]
        lines.append("| " + " | ".join(cells) + " |")
    law = document["cost_law"]
    lines += ["", f"c(N) = {1e6 * law['c_intercept_s']:.2f} + {1e6 * law['c_per_ln_spheres_s']:.2f}·ln N µs per "
              f"sphere-iteration (residuals {', '.join(f'{v:+.0f}' for v in law['residuals_percent'])} %)", "",
              "| test | iterations per mm of height | paper preset: spheres | iterations | Yade CPU, extrapolated |",
              "|---|---|---|---|---|"]
    for test, t in law["tests"].items():
        lines.append(f"| {test} | {t['iterations_per_mm']:.0f} | {t['paper_spheres']:,} | {t['paper_iterations']:,.0f} "
                     f"| {t['paper_cpu_seconds'] / 3600:.1f} h |")
    if "packing" in law:
        packing = law["packing"]
        lines += ["", "Packing builds: " + ", ".join(f"{r['preset']} {r['test']}'s ({packed_spheres(r):,} spheres) "
                                                    f"{r['packing_cpu_seconds']:.0f} s" for r in document["runs"]
                                                    if r.get("packing_cpu_seconds"))
                  + f"; CPU ∝ N^{packing['exponent']:.2f}, the paper prism's about "
                  f"{packing['paper_prism_cpu_seconds'] / 3600:.1f} h"]
    lines += ["", "| preset | UCS (MPa) | σt (MPa) | UCS/σt |", "|---|---|---|---|"]
    for preset, m in document["macro"].items():
        lines.append(f"| {preset} | {_cell(m['ucs_mpa'], '.1f')} | {_cell(m['tensile_strength_mpa'], '.2f')} | "
                     f"{_cell(m['ucs_to_tensile_ratio'], '.1f')} |")
    return "\n".join(lines)


def plot(document: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    law = document["cost_law"]
    figure, axis = plt.subplots(figsize=(7, 4.5))
    for test, t in law["tests"].items():
        mine = [r for r in document["runs"] if r["test"] == test]
        points = axis.loglog([r["spheres"] for r in mine], [r["cpu_seconds"] for r in mine], "o", label=test)
        spheres = np.geomspace(min(r["spheres"] for r in mine), t["paper_spheres"], 50)
        # The law along the presets' geometric growth: N ∝ H³, so H = H_paper·(N/N_paper)^(1/3).
        height = t["paper_iterations"] / t["iterations_per_mm"] * (spheres / t["paper_spheres"]) ** (1 / 3)
        cpu = (law["c_intercept_s"] + law["c_per_ln_spheres_s"] * np.log(spheres)) * spheres \
            * t["iterations_per_mm"] * height
        axis.loglog(spheres, cpu, "--", color=points[0].get_color(), linewidth=1)
        axis.loglog([t["paper_spheres"]], [t["paper_cpu_seconds"]], "x", color=points[0].get_color(), markersize=9)
    axis.axhline(3600, color="grey", linewidth=0.5)
    axis.text(axis.get_xlim()[0] * 1.1, 3600 * 1.15, "1 h", color="grey", fontsize=8)
    axis.set_xlabel("spheres")
    axis.set_ylabel("Yade CPU per test (s, one core)")
    axis.set_title("Measured (o) at tiny, small, medium; the cost law (--) and the paper preset (x)", fontsize=9)
    axis.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(PLOT, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--presets", nargs="+", choices=sorted(SAMPLE_PRESETS), default=list(PRESETS))
    parser.add_argument("--tests", nargs="+", choices=list(TESTS), default=list(TESTS),
                        help="the tests to run at those presets (the paper prism's UCS alone is hours)")
    parser.add_argument("--paper-run", action="store_true",
                        help="add bench/paper_run.py's tests as the paper preset's rows, less their packing's build")
    parser.add_argument("--report", action="store_true", help="the tables and the plot from the stored results")
    parser.add_argument("--one", nargs=2, metavar=("PRESET", "TEST"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(measure_one(*args.one)))
        return
    if not args.report:
        stored = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
        measure(args.presets, args.tests, stored.get("runs", []) if isinstance(stored, dict) else [])
    if args.paper_run:
        paper = paper_rows()
        replaced = {row["test"] for row in paper}
        stored = json.loads(RESULTS.read_text())["runs"]
        kept = [r for r in stored if r["preset"] != "paper" or r["test"] not in replaced]
        write(kept + paper)
    elif args.report:  # in the presets' order, as `write` keeps them
        write(json.loads(RESULTS.read_text())["runs"])
    document = json.loads(RESULTS.read_text())
    plot(document)
    print(report(document))


if __name__ == "__main__":
    main()
