"""How sharp is R2's minimum? One-at-a-time relative perturbations of (φb, t, Em) around Table 3.2.

    .venv/bin/python bench/landscape.py --preset tiny --offsets-percent -5 -2 -1 -0.3 0.3 1 2 5
    .venv/bin/python bench/landscape.py --preset tiny --parameters --repeats 4 --repeat-nudge-relative 1e-6
    .venv/bin/python bench/landscape.py --preset tiny --parameters --repeats 3 --sigma3 5 --platen-velocity-m-s 0.028
    .venv/bin/python bench/landscape.py --preset tiny --parameters --repeats 4 --pre-peak-fraction 0.8

The "experimental" curves are Table 3.2's own simulation (so R2 is exactly 0 at
the truth); each other point moves one microparameter by the given percentage.
The table shows R2 and its two halves (σd–εa and εv–εa, averaged over σ3), which
is what the synthetic benchmark's stop threshold (R2 ≤ 2e-4) must be read
against: if a 1 % error already costs 1e-2, the threshold asks for the exact
truth. `--repeats` adds runs of the whole truth scaled by (1 + k·nudge), as a
sensitivity job's nudged repeats do: a nudge at round-off level shows whether
the floor is chaos rather than sensitivity. Results go to
docs/data/landscape_<preset>[_nudge<nudge>][_prepeak<f>][_v<velocity>].json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

from demcal.calibration import evaluate_microparameters
from demcal.curves import LabTest
from demcal.objective import ObjectiveSettings
from demcal.parameters import complete_microparameters
from demcal.presets import SAMPLE_PRESETS, LoadingProtocol
from demcal.sensitivity import plan
from demcal.settings import get_settings
from demcal.worker.simulator import YadeSimulator

DOCS = Path(__file__).resolve().parent.parent / "docs"
PRESSURES_MPA = (1.0, 5.0, 10.0)
SWEPT = ("phi_b_deg", "t_mpa", "em_gpa")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(SAMPLE_PRESETS), default="tiny")
    parser.add_argument("--offsets-percent", type=float, nargs="+", default=[-5, -2, -1, -0.3, 0.3, 1, 2, 5])
    parser.add_argument("--parameters", nargs="*", choices=SWEPT, default=list(SWEPT))
    parser.add_argument("--repeats", type=int, default=0)
    parser.add_argument("--repeat-nudge-relative", type=float, default=1e-6)
    parser.add_argument("--sigma3", type=float, nargs="+", default=list(PRESSURES_MPA), help="MPa")
    parser.add_argument("--pre-peak-fraction", type=float, help="score with the pre-peak variant of R2")
    parser.add_argument("--platen-velocity-m-s", type=float, default=LoadingProtocol.platen_velocity_m_s,
                        help="slower than the thesis's 0.125 m/s: is the floor a strain-rate artefact?")
    args = parser.parse_args()
    simulator = YadeSimulator.from_settings(SAMPLE_PRESETS[args.preset], get_settings(),
                                            LoadingProtocol(platen_velocity_m_s=args.platen_velocity_m_s))
    truth = complete_microparameters({})

    started = time.monotonic()
    reference = simulator(truth, args.sigma3)
    if any(outcome.failure for outcome in reference):
        raise SystemExit("; ".join(f"σ3 {o.confining_pressure_mpa:g}: {o.failure}" for o in reference if o.failure))
    lab_tests = [LabTest(o.confining_pressure_mpa, o.curves) for o in reference]
    sweeps = {name: [truth[name] * (1 + offset / 100) for offset in args.offsets_percent] for name in args.parameters}
    rows = []

    def record(evaluation) -> None:
        if evaluation.parameters:
            (name, value), = evaluation.parameters.items()
        else:  # a nudged repeat: every microparameter scaled alike
            name, value = "all", evaluation.microparameters["em_gpa"] / truth["em_gpa"]
        offset = 100 * (value - 1 if name == "all" else value / truth[name] - 1)
        row = {"parameter": name, "value": value, "offset_percent": offset, "r2": evaluation.r2,
               "failure": evaluation.failure, "duration_s": evaluation.duration_s}
        if evaluation.scores:
            row["r2_deviatoric_stress"] = statistics.fmean(s.r2_deviatoric_stress for s in evaluation.scores)
            row["r2_volumetric_strain"] = statistics.fmean(s.r2_volumetric_strain for s in evaluation.scores)
            row["r2_per_sigma3"] = {f"{s.confining_pressure_mpa:g}": s.r2 for s in evaluation.scores}
        rows.append(row)
        print(f"{name:10s} {offset:+.2e} %  R2 {row['r2'] if row['r2'] is not None else row['failure']}", flush=True)

    objective = ObjectiveSettings(pre_peak_fraction=args.pre_peak_fraction)
    # The base point is the reference run itself.
    points = plan(truth, sweeps, args.repeats, args.repeat_nudge_relative)[1:]
    for index, point in enumerate(points):
        record(evaluate_microparameters(lab_tests, simulator, point.microparameters, point.varied, index,
                                        objective=objective))

    DOCS.joinpath("data").mkdir(parents=True, exist_ok=True)
    suffix = f"_nudge{args.repeat_nudge_relative:g}" if args.repeats and not sweeps else ""
    if args.pre_peak_fraction is not None:
        suffix += f"_prepeak{args.pre_peak_fraction:g}"
    if args.platen_velocity_m_s != LoadingProtocol.platen_velocity_m_s:
        suffix += f"_v{args.platen_velocity_m_s:g}"
    DOCS.joinpath("data", f"landscape_{args.preset}{suffix}.json").write_text(json.dumps(
        {"preset": args.preset, "sample": SAMPLE_PRESETS[args.preset].to_dict(), "truth": truth,
         "sigma3_mpa": args.sigma3, "platen_velocity_m_s": args.platen_velocity_m_s,
         "pre_peak_fraction": args.pre_peak_fraction,
         "wall_s": time.monotonic() - started, "rows": rows}, indent=1))
    print("\n| parameter | offset % | R2 | σd–εa half | εv–εa half |\n|---|---|---|---|---|")
    for row in rows:
        if row["r2"] is None:
            print(f"| {row['parameter']} | {row['offset_percent']:+.1g} | failed: {row['failure']} | | |")
        else:
            print(f"| {row['parameter']} | {row['offset_percent']:+.1g} | {row['r2']:.2e} | "
                  f"{row['r2_deviatoric_stress']:.2e} | {row['r2_volumetric_strain']:.2e} |")


if __name__ == "__main__":
    main()
