"""Table 3.2's microparameters at σ3 = 1, 5, 10 MPa: do the curves look like rock?

    .venv/bin/python bench/table32_curves.py --preset small

Runs the three triaxial tests as one objective evaluation would (in parallel,
DEMCAL_MAX_PARALLEL_SIMULATIONS processes), then writes
docs/data/table32_<preset>.json (curves and diagnostics),
docs/table32_<preset>.png (σd–εa and εv–εa) and prints a Markdown table:
peak σd, strain at peak, stop reason, bond survival, time step, iterations,
seconds per test and for the whole evaluation, and the physics checks
(strength rising with σ3, softening after the peak, compaction then dilation).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from demcal.parameters import complete_microparameters  # noqa: E402
from demcal.presets import SAMPLE_PRESETS  # noqa: E402
from demcal.settings import get_settings  # noqa: E402
from demcal.worker.simulator import YadeSimulator  # noqa: E402

DOCS = Path(__file__).resolve().parent.parent / "docs"
PRESSURES_MPA = (1.0, 5.0, 10.0)


def physics_checks(tests: list[dict]) -> dict[str, bool]:
    peaks = [t["diagnostics"]["peak_deviatoric_stress_mpa"] for t in tests]
    softening = all(t["curves"]["deviatoric_stress_mpa"][-1] < 0.95 * max(t["curves"]["deviatoric_stress_mpa"])
                    for t in tests)
    dilation = []
    for t in tests:
        volumetric = np.array(t["curves"]["volumetric_strain"])
        top = int(np.argmax(volumetric))
        dilation.append(volumetric[top] > 0 and volumetric[-1] < volumetric[top])
    return {
        "peak rises with σ3": all(a < b for a, b in zip(peaks, peaks[1:], strict=False)),
        "softening after the peak": softening,
        "compaction then dilation": all(dilation),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(SAMPLE_PRESETS), default="small")
    args = parser.parse_args()
    settings = get_settings()
    simulator = YadeSimulator.from_settings(SAMPLE_PRESETS[args.preset], settings)
    microparameters = complete_microparameters({})
    started = time.monotonic()
    outcomes = simulator(microparameters, PRESSURES_MPA)
    evaluation_s = time.monotonic() - started
    failures = [f"σ3 {o.confining_pressure_mpa:g}: {o.failure}\n{o.log_tail}" for o in outcomes if o.failure]
    if failures:
        raise SystemExit("\n".join(failures))
    tests = [{"confining_pressure_mpa": o.confining_pressure_mpa, "duration_s": o.duration_s,
              "diagnostics": o.diagnostics, "curves": o.curves.to_lists()} for o in outcomes]
    checks = physics_checks(tests)
    (DOCS / "data").mkdir(parents=True, exist_ok=True)
    (DOCS / "data" / f"table32_{args.preset}.json").write_text(json.dumps({
        "preset": args.preset, "sample": SAMPLE_PRESETS[args.preset].to_dict(), "microparameters": microparameters,
        "evaluation_seconds": evaluation_s, "parallel_processes": settings.max_parallel_simulations,
        "checks": checks, "tests": tests}, indent=1))

    figure, (stress_axis, volume_axis) = plt.subplots(1, 2, figsize=(11, 4.2))
    for test in tests:
        curves = test["curves"]
        strain_percent = 100 * np.array(curves["axial_strain"])
        label = f"σ3 = {test['confining_pressure_mpa']:g} MPa"
        stress_axis.plot(strain_percent, curves["deviatoric_stress_mpa"], label=label)
        volume_axis.plot(strain_percent, 100 * np.array(curves["volumetric_strain"]), label=label)
    stress_axis.set(xlabel="axial strain εa (%)", ylabel="deviatoric stress σ1 − σ3 (MPa)")
    volume_axis.set(xlabel="axial strain εa (%)", ylabel="volumetric strain εv (%, compaction +)")
    volume_axis.axhline(0.0, color="grey", linewidth=0.5)
    for axis in (stress_axis, volume_axis):
        axis.grid(alpha=0.3)
        axis.legend()
    diagnostics = tests[0]["diagnostics"]
    figure.suptitle(f"Yade JCFpm triaxial tests, Table 3.2 microparameters, '{args.preset}' preset "
                    f"({diagnostics['spheres']} spheres)")
    figure.tight_layout()
    figure.savefig(DOCS / f"table32_{args.preset}.png", dpi=110)

    print(f"preset {args.preset}: {diagnostics['spheres']} spheres, one evaluation (3 tests, "
          f"{settings.max_parallel_simulations} processes) took {evaluation_s:.1f} s")
    print("| σ3 MPa | peak σd MPa | εa at peak % | stop | bonds created | intact at loading | intact at end "
          "| dt s | confinement it. | loading it. | s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for test in tests:
        d = test["diagnostics"]
        print(f"| {test['confining_pressure_mpa']:g} | {d['peak_deviatoric_stress_mpa']:.1f} | "
              f"{100 * d['axial_strain_at_peak']:.3f} | {d['stop_reason']} | {d['bonds_created']} | "
              f"{d['bonds_at_loading_start'] / d['bonds_created']:.1%} | "
              f"{d['bonds_at_end'] / d['bonds_created']:.1%} | "
              f"{d['time_step_s']:.3g} | {d['confinement_iterations']} | {d['loading_iterations']} | "
              f"{test['duration_s']:.1f} |")
    for check, passed in checks.items():
        print(f"- {check}: {'yes' if passed else 'NO'}")


if __name__ == "__main__":
    main()
