"""Synthetic "experimental" curves: real Yade runs at known microparameters.

`python -m demcal.worker.synthetic --preset tiny --sigma3 1 5 10 --out DIR` writes
one CSV per σ3 (`synthetic_tiny_5MPa.csv`, the format the API's multipart
submission reads) plus the diagnostics as JSON. With no `--set`, the
microparameters are the thesis's Table 3.2.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

from demcal.labfiles import read_lab_file
from demcal.parameters import MICROPARAMETERS, complete_microparameters
from demcal.presets import SAMPLE_PRESETS
from demcal.settings import get_settings
from demcal.worker.simulator import YadeSimulator

CSV_COLUMNS = ("axial_strain", "deviatoric_stress_mpa", "volumetric_strain")


def write_curves_csv(path: Path, curves: dict[str, list[float] | None]) -> None:
    """The curves' columns, volumetric_strain left out where it is None (a test of σd–εa alone)."""
    columns = [column for column in CSV_COLUMNS if curves.get(column) is not None]
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(columns)
        writer.writerows(zip(*(curves[column] or [] for column in columns), strict=True))


def read_curves_csv(path: Path, confining_pressure_mpa: float) -> dict:
    """A lab test as the JSON submission holds it, from a CSV that `write_curves_csv` wrote (read as the API reads
    lab files)."""
    columns = read_lab_file(path.read_bytes(), path.name).columns
    return {"confining_pressure_mpa": confining_pressure_mpa,
            **{column: columns[column] for column in CSV_COLUMNS if column in columns}}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m demcal.worker.synthetic", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(SAMPLE_PRESETS), default="tiny")
    parser.add_argument("--sigma3", type=float, nargs="+", default=[1.0, 5.0, 10.0], help="MPa")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help=f"override a Table 3.2 value; names: {', '.join(MICROPARAMETERS)}")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    overrides = {}
    for item in args.set:
        name, _, value = item.partition("=")
        if name not in MICROPARAMETERS:
            parser.error(f"unknown microparameter {name!r}")
        overrides[name] = float(value)
    simulator = YadeSimulator.from_settings(SAMPLE_PRESETS[args.preset], get_settings())
    microparameters = complete_microparameters(overrides, overrides)
    args.out.mkdir(parents=True, exist_ok=True)
    report = {"preset": args.preset, "microparameters": microparameters, "tests": []}
    failed = False
    for outcome in simulator(microparameters, args.sigma3):
        if outcome.failure:
            print(f"σ3 = {outcome.confining_pressure_mpa:g} MPa failed: {outcome.failure}\n{outcome.log_tail}",
                  file=sys.stderr)
            failed = True
            continue
        path = args.out / f"synthetic_{args.preset}_{outcome.confining_pressure_mpa:g}MPa.csv"
        write_curves_csv(path, outcome.triaxial.to_lists())
        report["tests"].append({"confining_pressure_mpa": outcome.confining_pressure_mpa, "csv": path.name,
                                "duration_s": outcome.duration_s, "diagnostics": outcome.diagnostics})
        print(f"{path}: peak {outcome.diagnostics.get('peak_deviatoric_stress_mpa', float('nan')):.1f} MPa, "
              f"{outcome.duration_s:.1f} s")
    (args.out / f"synthetic_{args.preset}_report.json").write_text(json.dumps(report, indent=2))
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
