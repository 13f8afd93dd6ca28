"""A calibration of real rock: the Lac du Bonnet granite's σd–εa curves (docs/examples/lac_du_bonnet_granite).

    .venv/bin/python bench/granite_calibration.py                       # five σ3, tiny, bayesian: hours of CPU
    .venv/bin/python bench/granite_calibration.py --pressures 10 --max-evaluations 2     # a trial: minutes
    .venv/bin/python bench/granite_calibration.py --report              # the report from what is stored

The five digitised curves (σ3 = 4, 10, 15, 20 and 30 MPa; percent axial strain and σ1 in MPa, no εv) are read as
the API reads an upload (`demcal.labfiles`: the class II snap-back after each peak and p_20.txt's point below the
origin are dropped, and said) and checked by the API's request model (`LabTestIn`, with its plausibility
warnings). R2 scores σd–εa alone for each (docs/reliability.md's weighting: every curve pair weighs the same).

The granite is about three times as strong as Table 3.2's model (σd peaks of about 245 MPa at σ3 = 4 MPa to
460 MPa at 30 MPa, against 74–156 MPa at 1–10 MPa) and stiffer (E ≈ 60–70 GPa from the curves' slopes, against
24.7 GPa), so the bounds are wider than the thesis's: E ≈ Em / 2 for these packings (Table 3.3) gives Em 40–250
GPa; the bond strengths, which set the peaks, t 5–60 MPa and c 50–400 MPa (the thesis's own search of a real rock
went to c 500 and t 500 MPa, docs/method.md); φb 10–60°, the slope of the peaks against σ3. ks/kn, φc (following
φb) and λd keep Table 3.2's values.

Every simulation is cached by content (bench/simulation_cache.py) and the bayesian method is deterministic for its
seed, so an interrupted run resumes where it stopped: run the same command again. What it writes, under --out
(var/granite): simulations/, result.json (every evaluation) and report.md (the best point, the posterior's
credible intervals, the fitted against the lab's peak per σ3 and R2 per test).
"""

from __future__ import annotations

import argparse
import json
import shlex
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.simulation_cache import CachedSimulations  # noqa: E402
from demcal.bayes import BayesianSettings  # noqa: E402
from demcal.calibration import CalibrationProblem, EvaluationRecord, calibrate, evaluate_microparameters  # noqa: E402
from demcal.curves import LabTest, TriaxialCurves  # noqa: E402
from demcal.labfiles import read_lab_file  # noqa: E402
from demcal.macro import macro_properties  # noqa: E402
from demcal.observations import observation, outcome_curves, posterior_uncertainty  # noqa: E402
from demcal.optimizer import OptimizerSettings  # noqa: E402
from demcal.parameters import complete_microparameters  # noqa: E402
from demcal.posterior import evenly_spaced_draws  # noqa: E402
from demcal.presets import SAMPLE_PRESETS, LoadingProtocol  # noqa: E402
from demcal.service import plausibility  # noqa: E402
from demcal.service.schemas import LabTestIn  # noqa: E402
from demcal.surrogate import FeatureSpace  # noqa: E402
from demcal.uncertainty import EvaluatedPoint  # noqa: E402

GRANITE = ROOT / "docs" / "examples" / "lac_du_bonnet_granite"
PRESSURES_MPA = (4.0, 10.0, 15.0, 20.0, 30.0)
COLUMNS = "axial_strain[%],axial_stress[MPa]"
BOUNDS = {"em_gpa": (40.0, 250.0), "t_mpa": (5.0, 60.0), "c_mpa": (50.0, 400.0), "phi_b_deg": (10.0, 60.0)}
METHODS = ("bayesian", "gsa", "tpe")


def granite_tests(pressures: tuple[float, ...], columns: str) -> tuple[list[LabTest], list[str]]:
    """The lab tests at `pressures`, read and checked as an upload is; every warning of the reader and of the
    plausibility checks."""
    tests, warnings = [], []
    for pressure in pressures:
        name = f"p_{pressure:g}.txt"
        lab_file = read_lab_file((GRANITE / name).read_bytes(), name, columns=columns, confining_pressure_mpa=pressure)
        checked = LabTestIn.model_validate({"confining_pressure_mpa": pressure, **lab_file.columns})
        warnings += [f"{name}: {w}" for w in lab_file.warnings]
        warnings += plausibility.compression_warnings(name, checked)
        tests.append(LabTest(pressure, TriaxialCurves.from_lists(checked.axial_strain, checked.deviatoric_stress_mpa,
                                                                 checked.volumetric_strain)))
    return tests, warnings


def run(args) -> dict:
    out = Path(args.out)
    tests, warnings = granite_tests(tuple(args.pressures), args.columns)
    problem = CalibrationProblem(tests, dict(BOUNDS), max_consecutive_failures=1000)
    loading = LoadingProtocol.for_lab_strain(max(float(t.curves.axial_strain[-1]) for t in tests))
    cache = CachedSimulations(out / "simulations", SAMPLE_PRESETS[args.preset], loading, parallel=args.parallel)
    own = BayesianSettings(batch_size=args.batch_size) if args.method == "bayesian" else None
    settings = OptimizerSettings(method=args.method, seed=args.seed, max_evaluations=args.max_evaluations,
                                 target_r2=0.0, early_stopping=False, method_settings=own)
    records: list[EvaluationRecord] = []
    started = time.monotonic()

    def seen(record: EvaluationRecord) -> None:
        records.append(record)
        print(f"evaluation {record.index}: R2 {record.r2} at "
              + ", ".join(f"{n} {v:.4g}" for n, v in record.parameters.items()), flush=True)

    result = calibrate(problem, cache.simulator(args.packing_seed), settings, seen)
    records.sort(key=lambda r: r.index)
    space = FeatureSpace.of(problem.lab_tests)
    observations = [observation(space, tuple(r.parameters.values()), r.r2 is None, *outcome_curves(r.outcomes))
                    for r in records]
    uncertainty = posterior_uncertainty(problem.lab_tests, [], problem.bounds, [o for o in observations if o],
                                        [EvaluatedPoint(r.index, r.parameters, r.r2) for r in records], 1,
                                        seed=args.seed)
    best = min((r for r in records if r.r2 is not None), key=lambda r: r.r2, default=None)
    peaks = []
    if best is not None:
        simulated = {o.confining_pressure_mpa: o.triaxial for o in best.outcomes if o.curves is not None}
        for test, score in zip(tests, best.scores, strict=True):
            curves = simulated.get(test.confining_pressure_mpa)
            peaks.append({"confining_pressure_mpa": test.confining_pressure_mpa,
                          "lab_peak_mpa": float(test.curves.deviatoric_stress_mpa.max()),
                          "fitted_peak_mpa": None if curves is None else float(curves.deviatoric_stress_mpa.max()),
                          "r2": None if score is None else score.r2})
    served = uncertainty.to_dict().get("posterior") or {}
    unseen = [p for p in args.predict if p not in args.pressures]
    predictions = predict_unseen(cache, args, unseen, best, served) if unseen and best is not None else []
    macro = macro_comparison(cache, args, best) if best is not None else None
    return {
        "command": " ".join(shlex.quote(a) for a in [sys.executable, *sys.argv]),
        "settings": {k: v for k, v in vars(args).items() if k != "report"}, "bounds": BOUNDS,
        "loading_max_axial_strain": loading.max_axial_strain, "lab_warnings": warnings,
        "stop_reason": result.stop_reason, "wall_s": time.monotonic() - started,
        "cpu_seconds": sum(r.cpu_seconds or 0.0 for r in records),
        "evaluations": [{"index": r.index, "parameters": r.parameters, "r2": r.r2, "failure": r.failure}
                        for r in records],
        "best": None if best is None else {"index": best.index, "parameters": best.parameters, "r2": best.r2},
        "peaks": peaks, "uncertainty": uncertainty.to_dict(), "predictions": predictions,
        "macro": macro,
    }


def macro_comparison(cache: CachedSimulations, args, best: EvaluationRecord) -> dict:
    """The macro properties of the five lab curves against the model's at the best point: its curves at the five
    σ3 (simulated or cached), and its own UCS test and Brazilian disc, which the granite's files lack, so that
    the model's UCS/σt can be set beside what granite shows."""
    micro = complete_microparameters(best.parameters)
    lab_tests, _ = granite_tests(PRESSURES_MPA, args.columns)
    runs = cache.run_many([(micro, pressure, args.packing_seed) for pressure in (*PRESSURES_MPA, 0.0)]
                          + [(micro, None, args.packing_seed)])
    failures = [f"σ3 = {o.confining_pressure_mpa:g}: {o.failure}" for o in runs if o.failure]
    compression = [LabTest(o.confining_pressure_mpa, o.triaxial) for o in runs[:-1] if o.curves is not None]
    disc = runs[-1]
    tensile = [] if disc.curves is None else [disc.specimen.tensile_strength_mpa]
    confined = [t for t in compression if t.confining_pressure_mpa > 0]
    return {"lab": macro_properties(lab_tests).to_dict(),
            "dem_confined": macro_properties(confined).to_dict(),
            "dem_with_ucs_and_disc": macro_properties(compression, tensile).to_dict(),
            "dem_failures": failures,
            "diagnostics": {f"{o.confining_pressure_mpa:g}" if not o.simulation else "disc": o.diagnostics
                            for o in runs}}


def predict_unseen(cache: CachedSimulations, args, pressures: list[float], best: EvaluationRecord,
                   posterior: dict, draws: int = 8) -> list[dict]:
    """The lab tests at `pressures`, which the fit did not see, simulated at the best point and at `draws` of the
    posterior's samples (as `POST /calibrations/{id}/predictions` chooses them), on the calibration's packing and
    loading. Per test: the lab's peak σd, the best point's and the draws' (mean, sd, range), the 95 % band as the
    service computes it (the draws' variance plus a lab specimen's, `specimen_noise_share` × mean), and the R2 of
    the best point and of each draw."""
    tests, _ = granite_tests(tuple(pressures), args.columns)
    points = [best.parameters] + evenly_spaced_draws(posterior, draws) if posterior.get("samples") else \
        [best.parameters]
    simulator = cache.simulator(args.packing_seed)
    records = [evaluate_microparameters(tests, simulator, complete_microparameters(point), point, k)
               for k, point in enumerate(points)]
    share = (posterior.get("specimen_noise_share") or {}).get("peak_deviatoric_stress_mpa")
    reports = []
    for i, test in enumerate(tests):
        peaks = []
        for record in records:
            curves = {o.confining_pressure_mpa: o.triaxial for o in record.outcomes if o.curves is not None}
            run = curves.get(test.confining_pressure_mpa)
            peaks.append(None if run is None else float(run.deviatoric_stress_mpa.max()))
        drawn = [p for p in peaks[1:] if p is not None]
        lab_peak = float(test.curves.deviatoric_stress_mpa.max())
        mean = statistics.mean(drawn) if drawn else None
        sd = statistics.stdev(drawn) if len(drawn) > 1 else None
        band = None
        if mean is not None and sd is not None and share is not None:
            half = 1.96 * (sd**2 + (share * mean) ** 2) ** 0.5
            band = [mean - half, mean + half]
        reports.append({
            "confining_pressure_mpa": test.confining_pressure_mpa, "lab_peak_mpa": lab_peak,
            "best_peak_mpa": peaks[0], "draws": len(points) - 1, "draw_peaks_mpa": peaks[1:], "mean_mpa": mean,
            "sd_mpa": sd, "range_mpa": [min(drawn), max(drawn)] if drawn else None, "band_mpa": band,
            "lab_within_band": None if band is None else band[0] <= lab_peak <= band[1],
            "best_r2": None if records[0].scores[i] is None else records[0].scores[i].r2,
            "draw_r2": [None if r.scores[i] is None else r.scores[i].r2 for r in records[1:]],
        })
    return reports


def markdown(result: dict) -> str:
    lines = ["# Lac du Bonnet granite: a calibration of σd–εa", "",
             f"Command: `{result['command']}`", "",
             f"Settings: {json.dumps(result['settings'])}; bounds {json.dumps(result['bounds'])}; the simulations "
             f"load to εa = {100 * result['loading_max_axial_strain']:.3g} %.", "",
             f"{len(result['evaluations'])} evaluations ({sum(e['failure'] is not None for e in result['evaluations'])}"
             f" failed), stop: {result['stop_reason']}; {result['cpu_seconds'] / 3600:.2f} CPU hours, "
             f"{result['wall_s'] / 60:.1f} min.", ""]
    best = result["best"]
    if best is None:
        lines.append("No evaluation succeeded.")
        return "\n".join(lines) + "\n"
    lines += [f"Best: evaluation {best['index']}, R2 = {best['r2']:.4g}, "
              + ", ".join(f"{n} = {v:.4g}" for n, v in best["parameters"].items()), "",
              "| σ3 (MPa) | lab peak σd (MPa) | fitted peak σd (MPa) | R2 (σd–εa) |", "|---|---|---|---|"]
    for peak in result["peaks"]:
        fitted = "–" if peak["fitted_peak_mpa"] is None else f"{peak['fitted_peak_mpa']:.1f}"
        r2 = "–" if peak["r2"] is None else f"{peak['r2']:.4g}"
        lines.append(f"| {peak['confining_pressure_mpa']:g} | {peak['lab_peak_mpa']:.1f} | {fitted} | {r2} |")
    posterior = result["uncertainty"].get("posterior")
    lines.append("")
    if posterior:
        lines += ["Posterior credible intervals (surrogate posterior):", "",
                  "| parameter | median | 50 % | 90 % | 95 % |", "|---|---|---|---|---|"]
        for name, levels in posterior["intervals"].items():
            cells = [f"{levels[level]['lower']:.4g}–{levels[level]['upper']:.4g}" for level in ("50", "90", "95")]
            lines.append(f"| {name} | {posterior['median'][name]:.4g} | " + " | ".join(cells) + " |")
    else:
        lines.append(f"No posterior: {result['uncertainty'].get('reason')}")
    if result.get("predictions"):
        lines += ["", "Lab tests the fit did not see, predicted at the best point and at posterior draws:", "",
                  "| σ3 (MPa) | lab peak σd | best point's peak | draws' peaks: mean ± sd (range) | 95 % band | "
                  "lab in band | R2 at the best |", "|---|---|---|---|---|---|---|"]
        for p in result["predictions"]:
            spread = "–" if p["mean_mpa"] is None else \
                f"{p['mean_mpa']:.1f} ± {p['sd_mpa'] or 0:.1f} ({p['range_mpa'][0]:.1f}–{p['range_mpa'][1]:.1f})"
            band = "–" if p["band_mpa"] is None else f"{p['band_mpa'][0]:.1f}–{p['band_mpa'][1]:.1f}"
            best_peak = "–" if p["best_peak_mpa"] is None else f"{p['best_peak_mpa']:.1f}"
            r2 = "–" if p["best_r2"] is None else f"{p['best_r2']:.4g}"
            lines.append(f"| {p['confining_pressure_mpa']:g} | {p['lab_peak_mpa']:.1f} | {best_peak} | {spread} | "
                         f"{band} | {p['lab_within_band']} | {r2} |")
    macro = result.get("macro")
    if macro:
        lab, dem, full = macro["lab"], macro["dem_confined"], macro["dem_with_ucs_and_disc"]

        def number(value, digits=".1f"):
            return "–" if value is None else format(value, digits)

        def envelope(m, key):
            return None if m["mohr_coulomb"] is None else m["mohr_coulomb"][key]

        lines += ["", "Macro properties, lab against the model at the best point (its curves at all five σ3):", "",
                  "| property | lab | DEM (five σ3) | DEM with its own UCS test and disc |", "|---|---|---|---|"]
        for label, key in (("Mohr–Coulomb φ (°)", "friction_angle_deg"), ("C0, the envelope's intercept (MPa)",
                                                                         "ucs_mpa")):
            lines.append(f"| {label} | {number(envelope(lab, key))} | {number(envelope(dem, key))} | "
                         f"{number(envelope(full, key))} |")
        lines.append(f"| E, mean over tests (GPa) | {number(lab['youngs_modulus_gpa'])} | "
                     f"{number(dem['youngs_modulus_gpa'])} | {number(full['youngs_modulus_gpa'])} |")
        lines.append(f"| UCS (MPa) | – (no UCS test) | – | {number(full['ucs_mpa'])} |")
        lines.append(f"| σt, Brazilian (MPa) | – (no disc) | – | {number(full['tensile_strength_mpa'])} |")
        lines.append(f"| UCS/σt | – | – | {number(full['ucs_to_tensile_ratio'])} |")
        lab_peaks = {t["confining_pressure_mpa"]: t["peak_deviatoric_stress_mpa"] for t in lab["tests"]}
        lines += ["", "| σ3 (MPa) | lab peak σd | DEM peak σd | lab E (GPa) | DEM E (GPa) | DEM strain at peak / "
                  "lab's |", "|---|---|---|---|---|---|"]
        lab_by = {t["confining_pressure_mpa"]: t for t in lab["tests"]}
        for t in full["tests"]:
            other = lab_by.get(t["confining_pressure_mpa"])
            ratio = None if other is None or not other["axial_strain_at_peak"] or t["axial_strain_at_peak"] is None \
                else t["axial_strain_at_peak"] / other["axial_strain_at_peak"]
            lines.append(f"| {t['confining_pressure_mpa']:g} | {number(lab_peaks.get(t['confining_pressure_mpa']))}"
                         f" | {number(t['peak_deviatoric_stress_mpa'])} | "
                         f"{number(None if other is None else other['youngs_modulus_gpa'])} | "
                         f"{number(t['youngs_modulus_gpa'])} | {number(ratio, '.2f')} |")
        lines += [f"- the model at the best point failed at {f}" for f in macro["dem_failures"]]
        lines += ["", "The best point's runs:", "", "| run | spheres | time step (s) | loading iterations | bonds "
                  "surviving | stop |", "|---|---|---|---|---|---|"]
        for run, d in macro["diagnostics"].items():
            created = d.get("bonds_created") or 0
            survival = "–" if not created or d.get("bonds_at_end") is None else f"{d['bonds_at_end'] / created:.0%}"
            lines.append(f"| {'disc' if run == 'disc' else f'σ3 = {run} MPa'} | {d.get('spheres', '–')} | "
                         f"{d.get('time_step_s', 0):.3g} | {d.get('loading_iterations', '–')} | {survival} | "
                         f"{d.get('stop_reason', '–')} |")
    lines += ["", "Warnings:", ""] + [f"- {w}" for w in result["lab_warnings"] + result["uncertainty"]["warnings"]]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pressures", nargs="+", type=float, default=list(PRESSURES_MPA), choices=PRESSURES_MPA,
                        help="the σ3 whose files are calibrated against")
    parser.add_argument("--predict", nargs="*", type=float, default=[], choices=PRESSURES_MPA,
                        help="σ3 whose files the fit does not see, predicted after it (at the best point and at 8 "
                        "posterior draws)")
    parser.add_argument("--columns", default=COLUMNS, help="the files' column roles, as the upload's form field")
    parser.add_argument("--preset", choices=sorted(SAMPLE_PRESETS), default="tiny")
    parser.add_argument("--method", choices=METHODS, default="bayesian")
    parser.add_argument("--max-evaluations", type=int, default=90,
                        help="the budget (bayesian default: its 2·D + 2 design and 20 points per parameter)")
    parser.add_argument("--batch-size", type=int, default=2, help="the bayesian method's q, points per round")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--packing-seed", type=int, default=1)
    parser.add_argument("--parallel", type=int, default=2, help="simulations at once")
    parser.add_argument("--out", default=str(ROOT / "var" / "granite"))
    parser.add_argument("--report", action="store_true", help="write the report from the stored result.json")
    args = parser.parse_args()
    out = Path(args.out)
    if args.report:
        result = json.loads((out / "result.json").read_text())
    else:
        result = run(args)
        out.mkdir(parents=True, exist_ok=True)
        (out / "result.json").write_text(json.dumps(result, indent=1))
    (out / "report.md").write_text(markdown(result))
    print(f"ran: {result['command']}")
    print(markdown(result))


if __name__ == "__main__":
    main()
