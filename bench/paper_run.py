"""One measured paper-size test: the thesis's 44.3 × 88.6 mm prism at Table 3.2's microparameters.

    DEMCAL_SIMULATION_TIMEOUT_S=21600 .venv/bin/python bench/paper_run.py      # σ3 = 0 (UCS): hours of one core
    DEMCAL_SIMULATION_TIMEOUT_S=21600 .venv/bin/python bench/paper_run.py --pressure 1     # a triaxial
    .venv/bin/python bench/paper_run.py --report                               # the tables from what is stored

bench/size_effect.py measures four sizes up to small and extrapolates the paper preset's cost with the law
c·N·H (docs/scale.md). This runs the paper preset once, on one core, to check that extrapolation: spheres, bonds,
time step, iterations, the packing build, the Yade process's CPU, wall time and peak memory (max RSS), and the
macro properties beside the thesis's Table 3.3 (E = 24.7 GPa at paper size). The run is cached by content
(bench/simulation_cache.py, var/bench-paper/), so --report and a second run read it back; an interrupted run
goes on from its last checkpoint (every 2e8 sphere-iterations, about 10 minutes: the packing build and the test
alike), so the run may span several sessions: run the same command again. CPU and wall time are the Yade run's
own, its earlier attempts included as far as their last save. Results: docs/data/paper_run.json, one run per σ3
(a run replaces the stored one at its σ3 only).

The packing's build is 1–2 CPU-hours of the run (by the machine), and a session's machine does not outlive it: once
built, the packing is kept in the repository (docs/data/packings/, gzipped JSON, 1.5 MB), and a later run on a fresh
machine puts it back in the packing cache instead of building it again. It is the cache's own file, so the run
reads exactly the spheres a build would give (the build is deterministic for its seed).
"""

from __future__ import annotations

import argparse
import gzip
import json
import resource
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.simulation_cache import CachedSimulations  # noqa: E402
from demcal.macro import properties_of_test  # noqa: E402
from demcal.parameters import complete_microparameters  # noqa: E402
from demcal.presets import SAMPLE_PRESETS  # noqa: E402
from demcal.settings import Settings  # noqa: E402

RESULTS = ROOT / "docs" / "data" / "paper_run.json"
SIZE_EFFECT = ROOT / "docs" / "data" / "size_effect.json"
KEPT_PACKINGS = ROOT / "docs" / "data" / "packings"


def is_paper_packing(document: dict, seed: int) -> bool:
    geometry, paper = document.get("geometry", {}), SAMPLE_PRESETS["paper"]
    return geometry.get("packing_seed") == seed and abs(geometry.get("width_m", 0) - paper.width_mm / 1e3) < 1e-9 \
        and abs(geometry.get("height_m", 0) - paper.height_mm / 1e3) < 1e-9


def kept_packing(seed: int) -> Path:
    return KEPT_PACKINGS / f"paper_seed{seed}.json.gz"


def restore_packing(cache_dir: Path, seed: int) -> None:
    """Put the kept packing back in the cache, under the name the Yade script derives (the kept file's own)."""
    kept = kept_packing(seed)
    if not kept.exists():
        return
    with gzip.open(kept, "rt") as f:
        document = json.load(f)
    name = document.pop("cache_file")
    target = cache_dir / name
    if not target.exists():
        cache_dir.mkdir(parents=True, exist_ok=True)
        target.write_text(json.dumps(document))
        print(f"packing restored from {kept} to {target}", flush=True)


def keep_packing_when_built(cache_dir: Path, seed: int, done: threading.Event) -> None:
    """Poll the cache until the paper packing appears (the run builds it, then loads its test), and keep it."""
    while not done.wait(60):
        if kept_packing(seed).exists():
            return
        for path in sorted(cache_dir.glob("packing-*.json")):
            try:
                document = json.loads(path.read_text())
            except (OSError, ValueError):
                continue  # being written (it is written atomically, so this is another file) or unreadable
            if is_paper_packing(document, seed):
                KEPT_PACKINGS.mkdir(parents=True, exist_ok=True)
                partial = kept_packing(seed).with_suffix(".partial")
                with gzip.open(partial, "wt", compresslevel=9) as f:
                    json.dump({"cache_file": path.name, **document}, f)
                partial.replace(kept_packing(seed))
                print(f"packing kept in {kept_packing(seed)}", flush=True)
                return


def measure(pressure: float, seed: int) -> dict:
    cache = CachedSimulations(ROOT / "var" / "bench-paper" / "simulations", SAMPLE_PRESETS["paper"], parallel=1)
    started = time.monotonic()
    outcome = cache.run(complete_microparameters({}), pressure, seed)
    wall_s = time.monotonic() - started
    if outcome.failure:
        raise SystemExit(f"paper σ3 {pressure:g}: {outcome.failure}\n{outcome.log_tail}")
    d = outcome.diagnostics
    macro = properties_of_test(pressure, outcome.curves)
    extrapolated = json.loads(SIZE_EFFECT.read_text())["cost"].get(str(float(pressure)), {}).get("paper")
    fresh = wall_s > 60  # simulated here, not read back from the simulation cache (a second at most)
    return {
        "preset": "paper", "confining_pressure_mpa": pressure, "packing_seed": seed,
        "spheres": d["spheres"], "bonds_created": d["bonds_created"], "bonds_at_end": d["bonds_at_end"],
        "time_step_s": d["time_step_s"], "confinement_iterations": d.get("confinement_iterations", 0),
        "loading_iterations": d["loading_iterations"], "stop_reason": d["stop_reason"],
        "packing_cache_hit": d["packing_cache_hit"], "packing_seconds": d["packing_seconds"],
        "packing_cpu_seconds": d.get("packing_cpu_seconds"),
        # The script's own: every attempt's, as far as its last save (what it did after one is done again).
        "cpu_seconds": d["cpu_seconds"], "duration_s": d["wall_seconds"],
        "checkpoint_saves": d.get("checkpoint_saves"), "resumed_at_iteration": d.get("resumed_at_iteration"),
        # Only the attempt that simulated last (not one read back from the cache) measured the Yade child's memory.
        "max_rss_mb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024 if fresh else None,
        "peak_deviatoric_stress_mpa": macro.peak_deviatoric_stress_mpa,
        "axial_strain_at_peak": macro.axial_strain_at_peak, "youngs_modulus_gpa": macro.youngs_modulus_gpa,
        "poissons_ratio": macro.poissons_ratio,
        "extrapolated": extrapolated,
    }


def report(run: dict) -> str:
    iterations = run["confinement_iterations"] + run["loading_iterations"]
    lines = [f"σ3 = {run['confining_pressure_mpa']:g} MPa", "",
             "| what | measured | extrapolated (bench/size_effect.py) |", "|---|---|---|",
             f"| spheres | {run['spheres']} | {run['extrapolated']['spheres'] if run['extrapolated'] else '–'} |"]
    if run["extrapolated"]:
        lines += [f"| iterations | {iterations} | {run['extrapolated']['iterations']:.0f} |",
                  f"| Yade CPU, its packing's build included where built (h) | {run['cpu_seconds'] / 3600:.2f} | "
                  f"{run['extrapolated']['cpu_seconds'] / 3600:.2f} (packing cached) |"]
    rss = "–" if run["max_rss_mb"] is None else f"{run['max_rss_mb']:.0f}"
    build = "read from the cache" if run["packing_cache_hit"] else f"{run['packing_seconds']:.0f} s wall"
    lines += [f"| packing build | {build} | – |",
              f"| wall time (h) | {run['duration_s'] / 3600:.2f} | – |",
              f"| peak memory of the Yade process (MB) | {rss} | – |",
              f"| time step (s) | {run['time_step_s']:.3g} | – |",
              f"| bonds at the end / created | {run['bonds_at_end']} / {run['bonds_created']} | – |",
              f"| stop | {run['stop_reason']} | – |",
              f"| peak σd (MPa) | {run['peak_deviatoric_stress_mpa']:.1f} | – |",
              f"| E50 (GPa); thesis Table 3.3: 24.7 | {run['youngs_modulus_gpa']:.1f} | – |"]
    return "\n".join(lines)


def stored_runs() -> list[dict]:
    """The measured paper runs, one per σ3 (bench/test_type_costs.py and bench/cluster_replay.py read them here)."""
    return json.loads(RESULTS.read_text())["runs"] if RESULTS.exists() else []


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pressure", type=float, default=0.0, help="σ3 in MPa (0: the UCS test, the cheapest)")
    parser.add_argument("--seed", type=int, default=1, help="packing seed")
    parser.add_argument("--report", action="store_true", help="print the table of the stored result")
    args = parser.parse_args()
    runs = stored_runs()
    if args.report:
        print("\n\n".join(report(run) for run in runs))
        return
    cache_dir = Settings().packing_cache_dir
    restore_packing(cache_dir, args.seed)
    done = threading.Event()
    threading.Thread(target=keep_packing_when_built, args=(cache_dir, args.seed, done), daemon=True).start()
    run = measure(args.pressure, args.seed)
    done.set()
    runs = [r for r in runs if r["confining_pressure_mpa"] != run["confining_pressure_mpa"]] + [run]
    runs.sort(key=lambda r: r["confining_pressure_mpa"])
    RESULTS.write_text(json.dumps({"runs": runs}, indent=1, allow_nan=False))
    print(report(run))


if __name__ == "__main__":
    main()
