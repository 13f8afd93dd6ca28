"""demcal command line: submit CSV files, follow a calibration.

  demcal submit lab/*_5MPa.csv --free em:5:120:38.9 --free phi_b:10:50 --preset tiny
  demcal status 3
  demcal watch 3
  demcal submit lab/*.csv --free em:5:120 --free phi_b:10:50 --preset tiny --replicates 2
  demcal submit lab/*.csv --brazilian 4.4 --brazilian 4.9 --free t:1:13 --free em:5:120 --preset tiny
  demcal submit p_4.txt p_10.txt --columns 'axial_strain[%],axial_stress[MPa]' --sigma3 4,10 --free em:40:250 \
      --preset tiny    # headerless files; what the reader dropped (a post-peak snap-back) is printed
  demcal submit --strengths envelope.csv --moduli 0:60:0.25 --free em:40:250 --free t:5:60 --preset tiny
      # peak strengths (a CSV of σ3, σ1 at the peak) and moduli (σ3:E[:ν[:σd-from-to]]), with or without curves
  demcal results 3 --out report/     # also prints each test's term and each parameter's interval
  demcal noise-floor 3 --wait

Parameter names may drop their unit suffix (em = em_gpa, phi_b = phi_b_deg).
σ3 comes from the file names (`..._5MPa.csv`) unless --sigma3 gives it; a
σ3 of 0 is an unconfined (UCS) test. --brazilian gives one Brazilian test's
tensile strength in MPa (repeat it per specimen). --strengths reads a CSV whose
header names σ3 and the peak σ1 (confining_pressure_mpa,peak_axial_stress_mpa, or
sigma3,sigma1_peak); --moduli gives one moduli test, e.g. 5:62:0.24:40-120 for E =
62 GPa and ν = 0.24 at σ3 = 5 MPa, read over σd 40–120 MPa (without a range: 40–60 %
of the peak).
`noise-floor` runs the best point again, nudged by (1 + k·1e-6) on repeat k, as
a sensitivity job: the spread of R2 it reports is the floor under which two
fits cannot be told apart.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import httpx

from demcal.optimizers import DEFAULT_METHOD, OPTIMIZERS
from demcal.parameters import MICROPARAMETERS
from demcal.statuses import FINISHED_JOB_STATUSES

_SHORT_NAMES = {name.rsplit("_", 1)[0] if name.endswith(("_gpa", "_mpa", "_deg")) else name: name
                for name in MICROPARAMETERS}
_FINISHED = FINISHED_JOB_STATUSES
RESULT_FILES = [
    ("export", "calibration.json"),
    ("evaluations.csv", "evaluations.csv"),
    ("accepted.csv", "accepted.csv"),
    ("best/curves.csv", "best_curves.csv"),
    ("intervals.csv", "intervals.csv"),
    ("plots/r2.png", "r2_history.png"),
    ("plots/r2.svg", "r2_history.svg"),
    ("plots/curves.png", "curves.png"),
    ("plots/curves.svg", "curves.svg"),
    ("plots/pairs.png", "parameter_pairs.png"),
    ("plots/pairs.svg", "parameter_pairs.svg"),
]


def interval_lines(calibration: dict) -> list[str]:
    """The best value and interval of each free parameter, or why there is none."""
    uncertainty = calibration.get("uncertainty")
    if not uncertainty:
        return ["no interval yet: the calibration has not finished"]
    if uncertainty["reason"]:
        return [f"no interval: {uncertainty['reason']}"]
    lines = [f"{name} = {i['best']:.4g} {MICROPARAMETERS[name].unit}, interval {i['lower']:.4g} – {i['upper']:.4g} "
             f"({100 * i['share_of_bounds']:.0f} % of its bounds)" for name, i in uncertainty["intervals"].items()]
    posterior = uncertainty.get("posterior")
    if posterior:
        lines[0:0] = ["95 % credible intervals of the surrogate posterior (docs/bayesian.md):"]
        for name, levels in posterior["intervals"].items():
            lines.append(f"{name}: posterior median {posterior['median'][name]:.4g}, 50 % {levels['50']['lower']:.4g}"
                         f" – {levels['50']['upper']:.4g}, 90 % {levels['90']['lower']:.4g} – "
                         f"{levels['90']['upper']:.4g}")
        covered = sum(band["covers_lab"] for band in posterior["bands"])
        lines.append(f"{covered} of {len(posterior['bands'])} lab values inside their 95 % predictive band; "
                     f"{posterior['effective_sample_size']:.0f} effective draws; "
                     f"noise scale {posterior['birge_ratio']:.3g}")
    else:
        lines.append(f"{uncertainty['method']} (docs/benchmarks.md), "
                     f"expected floor R2 {uncertainty['expected_floor']:.3g}, "
                     f"z = {uncertainty['floor_multiple']:g}: {len(uncertainty['indistinguishable'])} evaluations "
                     f"within R2 ≤ {uncertainty['threshold']:.3g} of the best {uncertainty['best_r2']:.3g}")
    return lines + [f"warning: {w}" for w in uncertainty["warnings"]]


def test_lines(best: dict) -> list[str]:
    """Each test's term in the best fit's objective, with the strengths a rock mechanic checks."""
    lines = [f"{'UCS' if t['test_type'] == 'ucs' else 'σ3 = %g MPa' % t['confining_pressure_mpa']}: R2 {t['r2']:.3g}"
             for t in best["tests"]]
    lines += [f"{t['test_type']} at σ3 = {t['confining_pressure_mpa']:g} MPa: "
              + ", ".join(f"{name} lab {value:.3g}, DEM {(t['simulated_values'] or {}).get(name, float('nan')):.3g}"
                          for name, value in t["lab_values"].items()) + f", term {t['r2']:.3g}"
              for t in best.get("value_tests", [])]
    lines += [f"Brazilian {i + 1}: σt lab {t['lab_tensile_strength_mpa']:.3g} MPa, DEM "
              f"{t['simulated_tensile_strength_mpa']:.3g} MPa, term {t['r2']:.3g}"
              for i, t in enumerate(best["brazilian_tests"])]
    simulated = best["macro_properties"]["simulated"]
    strengths = [f"{label} {simulated[key]:.3g}{unit}" for key, label, unit in (
        ("ucs_mpa", "UCS", " MPa"), ("tensile_strength_mpa", "σt", " MPa"), ("ucs_to_tensile_ratio", "UCS/σt", ""))
        if simulated.get(key) is not None]
    return lines + ([f"DEM strengths: {', '.join(strengths)}"] if strengths else [])


TEST_TYPES = ("triaxial", "ucs", "brazilian", "strength", "moduli")
STRENGTH_COLUMNS = ({"confining_pressure_mpa", "sigma3", "σ3"}, {"peak_axial_stress_mpa", "sigma1_peak", "σ1_peak"})


def strength_tests(path: Path) -> list[dict]:
    """The (σ3, peak σ1) rows of a CSV whose header names both (units in brackets are dropped: sigma3[MPa])."""
    import csv

    rows = list(csv.reader(path.read_text(encoding="utf-8-sig").splitlines()))
    if not rows:
        raise SystemExit(f"{path}: empty; expected a header confining_pressure_mpa,peak_axial_stress_mpa")
    header = [name.split("[")[0].strip().lower() for name in rows[0]]
    sigma3, sigma1 = (next((i for i, name in enumerate(header) if name in names), None) for names in STRENGTH_COLUMNS)
    if sigma3 is None or sigma1 is None:
        raise SystemExit(f"{path}: the header {rows[0]} names no σ3 and peak σ1 column; expected "
                         "confining_pressure_mpa,peak_axial_stress_mpa (or sigma3,sigma1_peak)")
    tests = []
    for number, row in enumerate(rows[1:], start=2):
        if not any(cell.strip() for cell in row):
            continue
        try:
            tests.append({"confining_pressure_mpa": float(row[sigma3]), "peak_axial_stress_mpa": float(row[sigma1])})
        except (ValueError, IndexError):
            raise SystemExit(f"{path}, line {number}: {row} is not two numbers in MPa") from None
    return tests


def modulus_test(text: str) -> dict:
    fields = text.split(":")
    if not 2 <= len(fields) <= 4:
        raise argparse.ArgumentTypeError(f"{text!r}: expected SIGMA3:E[:NU[:FROM-TO]] (MPa, GPa, –, MPa)")
    try:
        test: dict = {"confining_pressure_mpa": float(fields[0]), "youngs_modulus_gpa": float(fields[1])}
        if len(fields) > 2 and fields[2]:
            test["poissons_ratio"] = float(fields[2])
        if len(fields) > 3:
            low, _, high = fields[3].partition("-")
            test["stress_range_mpa"] = [float(low), float(high)]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected numbers, SIGMA3:E[:NU[:FROM-TO]]") from None
    return test


def test_weight(text: str) -> tuple[str, float]:
    test_type, _, value = text.partition("=")
    if test_type not in TEST_TYPES:
        raise argparse.ArgumentTypeError(f"{text!r}: the test type is one of {', '.join(TEST_TYPES)}")
    try:
        return test_type, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected TYPE=WEIGHT") from None


def parameter_name(text: str) -> str:
    name = _SHORT_NAMES.get(text, text)
    if name not in MICROPARAMETERS:
        raise argparse.ArgumentTypeError(f"unknown parameter {text!r}; known: {', '.join(MICROPARAMETERS)}")
    return name


def free_parameter(text: str) -> tuple[str, dict]:
    fields = text.split(":")
    if len(fields) not in (3, 4):
        raise argparse.ArgumentTypeError(f"{text!r}: expected NAME:LOWER:UPPER[:START]")
    try:
        bounds = {"lower": float(fields[1]), "upper": float(fields[2])}
        if len(fields) == 4:
            bounds["start"] = float(fields[3])
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: bounds must be numbers") from None
    return parameter_name(fields[0]), bounds


def fixed_parameter(text: str) -> tuple[str, float]:
    name, _, value = text.partition("=")
    try:
        return parameter_name(name), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected NAME=VALUE") from None


def _check(response: httpx.Response) -> dict:
    if response.status_code >= 400:
        try:
            detail = response.json().get("detail")
        except ValueError:
            detail = response.text
        if isinstance(detail, list):
            detail = "\n".join(f"  {'.'.join(map(str, d['loc']))}: {d['msg']}" for d in detail)
        sys.exit(f"demcal: HTTP {response.status_code}\n{detail}")
    return response.json()


def progress_bar(done: int, total: int, width: int = 30) -> str:
    filled = round(width * min(done / total, 1.0)) if total else 0
    return "[" + "#" * filled + "-" * (width - filled) + "]"


def progress_line(calibration: dict) -> str:
    best = calibration["best_r2"]
    parts = [f"#{calibration['id']} {calibration['status']} "
             f"{progress_bar(calibration['evaluations_done'], calibration['max_evaluations'])}",
             f"{calibration['evaluations_done']}/{calibration['max_evaluations']} evaluations",
             f"best R2 {best:.3g}" if best is not None else "no successful evaluation yet"]
    if calibration["estimated_time_left_s"]:
        parts.append(f"≤ {calibration['estimated_time_left_s'] / 60:.0f} min left")
    if calibration["status_reason"]:
        parts.append(calibration["status_reason"])
    running = [f"{s['test']} at {s['axial_strain_percent']:.2f}/{s['strain_limit_percent']:.2f} % strain"
               if s["axial_strain_percent"] is not None and s["strain_limit_percent"] else s["test"]
               for s in calibration.get("simulations_in_flight") or []]
    if running:
        parts.append("running " + "; ".join(running))
    return ", ".join(parts)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="demcal", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--url", default=os.environ.get("DEMCAL_URL", "http://127.0.0.1:8000"))
    parser.add_argument("--api-key", default=os.environ.get("DEMCAL_API_KEY"),
                        help="the team's key (default: $DEMCAL_API_KEY); make one with demcal-admin create-key")
    commands = parser.add_subparsers(dest="command", required=True)
    submit = commands.add_parser("submit", help="queue a calibration from CSV files")
    submit.add_argument("files", nargs="*", type=Path, help="lab curve files (none with --strengths or --moduli "
                        "alone)")
    submit.add_argument("--free", type=free_parameter, action="append", required=True,
                        metavar="NAME:LOWER:UPPER[:START]")
    submit.add_argument("--fixed", type=fixed_parameter, action="append", default=[], metavar="NAME=VALUE")
    submit.add_argument("--sigma3", help="confining pressures in MPa, in file order: 1,5,10")
    submit.add_argument("--columns", help="for files without a row of column names: each column's role and unit, "
                        "'axial_strain[%%],axial_stress[MPa]' (docs/lab_files.md)")
    submit.add_argument("--preset", choices=["tiny", "small", "medium", "paper"], default="small")
    submit.add_argument("--replicates", type=int, default=1,
                        help="simulate every test on this many packings (≥ 2 gives intervals)")
    submit.add_argument("--max-evaluations", type=int)
    submit.add_argument("--seed", type=int)
    submit.add_argument("--local-evaluations", type=int, default=0,
                        help="after the search, evaluate this many points around its best, for the intervals")
    submit.add_argument("--method", choices=list(OPTIMIZERS), default=DEFAULT_METHOD,
                        help="the optimizer: " + "; ".join(f"{name}: {method.summary}"
                                                           for name, method in OPTIMIZERS.items()))
    submit.add_argument("--batch-size", type=int, help="bayesian: points per round (default: the executor's)")
    submit.add_argument("--brazilian", type=float, action="append", default=[], metavar="MPA",
                        help="a Brazilian test's tensile strength; repeat per specimen")
    submit.add_argument("--weight", type=test_weight, action="append", default=[], metavar="TYPE=WEIGHT",
                        help="a test type's weight in the objective (default triaxial=1, ucs=1, brazilian=0.5)")
    submit.add_argument("--strengths", type=Path, help="CSV of peak strengths: σ3 and σ1 at the peak, MPa")
    submit.add_argument("--moduli", type=modulus_test, action="append", default=[], metavar="SIGMA3:E[:NU[:FROM-TO]]",
                        help="one moduli test: E in GPa (and ν) at σ3, read over σd FROM–TO MPa; repeatable")
    submit.add_argument("--name")
    for name in ("status", "watch"):
        command = commands.add_parser(name, help="show a calibration" if name == "status" else "follow it to its end")
        command.add_argument("id", type=int)
    results = commands.add_parser("results", help="download curves, plots and tables of a calibration")
    results.add_argument("id", type=int)
    results.add_argument("--out", type=Path, required=True)
    floor = commands.add_parser("noise-floor", help="measure R2's noise floor at a calibration's best point")
    floor.add_argument("id", type=int)
    floor.add_argument("--repeats", type=int, default=4)
    floor.add_argument("--nudge", type=float, default=1e-6, help="relative nudge per repeat (default 1e-6)")
    floor.add_argument("--wait", action="store_true", help="wait for the job and print its R2 values")
    args = parser.parse_args(argv)

    if not args.api_key:
        parser.error("an API key is needed: --api-key or DEMCAL_API_KEY")
    with httpx.Client(base_url=args.url, timeout=60.0, headers={"X-API-Key": args.api_key}) as client:
        if args.command == "submit":
            optimizer = {k: v for k, v in (("max_evaluations", args.max_evaluations), ("seed", args.seed),
                                           ("batch_size", args.batch_size)) if v}
            optimizer["method"] = args.method
            job = {"parameters": dict(args.free), "fixed": dict(args.fixed), "optimizer": optimizer,
                   "sample": {"preset": args.preset, "replicates": args.replicates},
                   "uncertainty": {"local_evaluations": args.local_evaluations},
                   "brazilian_tests": [{"tensile_strength_mpa": strength} for strength in args.brazilian],
                   "objective": {"test_weights": dict(args.weight)}}
            if args.strengths:
                job["strength_tests"] = strength_tests(args.strengths)
            if args.moduli:
                job["modulus_tests"] = args.moduli
            if args.name:
                job["name"] = args.name
            if not (args.files or args.strengths or args.moduli):
                parser.error("give lab curve files, --strengths or --moduli")
            form = {"job": json.dumps(job)}
            if args.sigma3:
                form["confining_pressures_mpa"] = args.sigma3
            if args.columns:
                form["columns"] = args.columns
            files = [("tests", (path.name, path.read_bytes(), "text/csv")) for path in args.files]
            # Without curve files the job is the whole submission: JSON, not a form.
            created = _check(client.post("/calibrations", data=form, files=files) if files else
                             client.post("/calibrations", json=job))
            print(f"calibration {created['id']} queued: {args.url}{created['url']}")
            if created.get("cost_estimate"):
                print(f"estimated cost: {created['cost_estimate']['summary']}")
            for lab_file in created["lab_files"]:  # what the reader dropped is said, never silent
                for warning in lab_file["warnings"]:
                    print(f"warning: {lab_file['file']}: {warning}")
        elif args.command == "results":
            args.out.mkdir(parents=True, exist_ok=True)
            base = f"/calibrations/{args.id}"
            for remote, local in RESULT_FILES:
                response = client.get(f"{base}/{remote}")
                if response.status_code == 404 and remote != "export":
                    print(f"skipped {local}: {response.json().get('detail')}")
                    continue
                if response.status_code >= 400:
                    _check(response)
                (args.out / local).write_bytes(response.content)
                print(args.out / local)
            calibration = _check(client.get(base))
            if calibration["best_evaluation_index"] is not None:
                print("\n".join(test_lines(_check(client.get(f"{base}/best")))))
            print("\n".join(interval_lines(calibration)))
        elif args.command == "noise-floor":
            created = _check(client.post(f"/calibrations/{args.id}/noise-floor",
                                         json={"repeats": args.repeats, "repeat_nudge_relative": args.nudge}))
            print(f"sensitivity {created['id']} queued: {args.url}{created['url']}", flush=True)
            while args.wait:
                result = _check(client.get(created["url"]))
                if result["job"]["status"] in _FINISHED:
                    floor = result["determinism"]
                    print(f"{result['job']['status']}: R2 at the best point {result['base_r2']}, "
                          f"nudged repeats {floor['r2_values'][1:]}, spread {floor['spread']}")
                    break
                time.sleep(5.0)
        elif args.command == "status":
            print(json.dumps(_check(client.get(f"/calibrations/{args.id}")), indent=2))
        else:
            # On a terminal the bar redraws in place; piped, each state is a line.
            end = "\r" if sys.stdout.isatty() else "\n"
            while True:
                calibration = _check(client.get(f"/calibrations/{args.id}"))
                print(progress_line(calibration), end=end, flush=True)
                if calibration["status"] in _FINISHED:
                    if end == "\r":
                        print()
                    break
                time.sleep(5.0)


if __name__ == "__main__":
    main()
