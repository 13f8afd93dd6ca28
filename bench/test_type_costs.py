"""What each test type costs to simulate, at each preset: Table 3.2's microparameters on packing seed 1.

    .venv/bin/python bench/test_type_costs.py --presets tiny small

A triaxial test at σ3 = 5 MPa, an unconfined test and a Brazilian disc, each
once (cached on disk as the other benchmarks' runs, so a second call
simulates nothing). A run that had to build its packing first reports no CPU:
delete its cache file and run again. Prints the table of docs/benchmarks.md and writes
docs/data/test_type_costs.json.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.simulation_cache import CachedSimulations  # noqa: E402
from demcal.parameters import complete_microparameters  # noqa: E402
from demcal.presets import SAMPLE_PRESETS  # noqa: E402

TESTS = {"triaxial, σ3 = 5 MPa": 5.0, "unconfined (UCS)": 0.0, "Brazilian disc": None}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--presets", nargs="+", choices=sorted(SAMPLE_PRESETS), default=["tiny", "small"])
    args = parser.parse_args()
    table32 = complete_microparameters({})
    rows = []
    for preset in args.presets:
        cache = CachedSimulations(ROOT / "var" / "bench-heldout" / "simulations", SAMPLE_PRESETS[preset])
        for name, pressure in TESTS.items():
            outcome = cache.run(table32, pressure, 1)
            if outcome.failure:
                raise SystemExit(f"{preset} {name}: {outcome.failure}")
            d = outcome.diagnostics
            strength = outcome.specimen.tensile_strength_mpa if pressure is None else d["peak_deviatoric_stress_mpa"]
            rows.append({"preset": preset, "test": name, "spheres": d["spheres"], "bonds_created": d["bonds_created"],
                         "bonds_at_end": d["bonds_at_end"], "loading_iterations": d["loading_iterations"],
                         "confinement_iterations": d.get("confinement_iterations", 0),
                         "stop_reason": d["stop_reason"], "strength_mpa": strength,
                         # A run that built its packing (first use of a seed) did more than the test: not reported.
                         "cpu_seconds": d["cpu_seconds"] if d["packing_cache_hit"] else None,
                         "packing_seconds": d["packing_seconds"]})
    (ROOT / "docs" / "data" / "test_type_costs.json").write_text(json.dumps(rows, indent=2))
    print("| preset | test | spheres | bonds created → left | iterations (confinement + loading) | stop | "
          "peak σd or σt (MPa) | Yade CPU (s) |\n|---|---|---|---|---|---|---|---|")
    for r in rows:
        cpu = "—" if r["cpu_seconds"] is None else f"{r['cpu_seconds']:.1f}"
        print(f"| {r['preset']} | {r['test']} | {r['spheres']} | {r['bonds_created']} → {r['bonds_at_end']} | "
              f"{r['confinement_iterations']} + {r['loading_iterations']} | {r['stop_reason']} | "
              f"{r['strength_mpa']:.3g} | {cpu} |")


if __name__ == "__main__":
    main()
