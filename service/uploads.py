"""The multipart form of a submission: one CSV file per lab test plus a JSON part.

- `job`: a JSON object with every field of the JSON submission except `tests`.
- `tests`: one CSV file per lab test, a header row naming the columns
  `axial_strain`, `deviatoric_stress_mpa`, `volumetric_strain` (any order,
  other columns ignored), comma, semicolon or tab separated, UTF-8.
- σ3 of each file: the form field `confining_pressures_mpa` ("1,5,10", in the
  order of the files), or else a number followed by "MPa" in the file name
  (`sandstone_5MPa.csv`, `s3-10.5mpa.csv`).
- Or a single CSV holding the whole series with a fourth column
  `confining_pressure_mpa`: its rows are split into one test per σ3 value, in
  order of first appearance (such a file needs no σ3 from the form or its name).
"""

from __future__ import annotations

import csv
import io
import json
import re

from starlette.datastructures import UploadFile

CURVE_COLUMNS = ("axial_strain", "deviatoric_stress_mpa", "volumetric_strain")
PRESSURE_COLUMN = "confining_pressure_mpa"
MAX_FILE_BYTES = 5 * 1024 * 1024
_PRESSURE_IN_NAME = re.compile(r"(\d+(?:\.\d+)?)\s*mpa", re.IGNORECASE)


class UploadError(ValueError):
    def __init__(self, location: tuple, message: str):
        super().__init__(message)
        self.location = location


def parse_curves_csv(text: str, file_name: str) -> dict[str, list[float]]:
    location = ("body", "tests", file_name)
    try:
        dialect = csv.Sniffer().sniff(text.splitlines()[0] if text.strip() else "", delimiters=",;\t")
        delimiter = dialect.delimiter
    except csv.Error:
        delimiter = ","
    rows = list(csv.reader(io.StringIO(text), delimiter=delimiter))
    rows = [row for row in rows if any(cell.strip() for cell in row)]
    if not rows:
        raise UploadError(location, "the file is empty")
    header = [cell.strip().lstrip("\ufeff") for cell in rows[0]]
    missing = [column for column in CURVE_COLUMNS if column not in header]
    if missing:
        raise UploadError(location, f"header row lacks column(s) {', '.join(missing)}; found {header}")
    wanted = CURVE_COLUMNS + ((PRESSURE_COLUMN,) if PRESSURE_COLUMN in header else ())
    positions = {column: header.index(column) for column in wanted}
    columns: dict[str, list[float]] = {column: [] for column in wanted}
    for line_number, row in enumerate(rows[1:], start=2):
        for column, position in positions.items():
            try:
                columns[column].append(float(row[position]))
            except (IndexError, ValueError):
                cell = row[position] if position < len(row) else ""
                raise UploadError(location, f"line {line_number}, column {column}: {cell!r} is not a number") from None
    if not columns["axial_strain"]:
        raise UploadError(location, "the file has a header but no data rows")
    return columns


def split_by_pressure(columns: dict[str, list[float]]) -> list[dict]:
    """Tests from a series file with a σ3 column, one per value, in order of first appearance."""
    tests: dict[float, dict[str, list[float]]] = {}
    for i, pressure in enumerate(columns[PRESSURE_COLUMN]):
        test = tests.setdefault(pressure, {column: [] for column in CURVE_COLUMNS})
        for column in CURVE_COLUMNS:
            test[column].append(columns[column][i])
    return [{PRESSURE_COLUMN: pressure, **curves} for pressure, curves in tests.items()]


def pressures_from_names(names: list[str]) -> list[float]:
    pressures = []
    for name in names:
        match = _PRESSURE_IN_NAME.search(name)
        if not match:
            raise UploadError(
                ("body", "confining_pressures_mpa"),
                f"no confining pressure for {name!r}: give the form field confining_pressures_mpa "
                "or put it in the file name, e.g. test_5MPa.csv",
            )
        pressures.append(float(match.group(1)))
    return pressures


async def read_multipart(form) -> dict:
    """The JSON submission that the multipart form stands for."""
    job_text = form.get("job")
    if job_text is None:
        raise UploadError(("body", "job"), "the multipart form needs a 'job' part with the JSON settings")
    if isinstance(job_text, UploadFile):
        job_text = (await job_text.read()).decode("utf-8", errors="replace")
    try:
        job = json.loads(job_text)
    except json.JSONDecodeError as error:
        raise UploadError(("body", "job"), f"not valid JSON: {error}") from None
    if not isinstance(job, dict):
        raise UploadError(("body", "job"), "must be a JSON object")
    if "tests" in job:
        raise UploadError(("body", "job", "tests"), "tests come as CSV files in a multipart submission")
    files = [item for item in form.getlist("tests") if isinstance(item, UploadFile)]
    if not files:
        raise UploadError(("body", "tests"), "attach at least one CSV file as 'tests'")
    parsed = []
    for i, upload in enumerate(files):
        name = upload.filename or f"file {i + 1}"
        content = await upload.read(MAX_FILE_BYTES + 1)
        if len(content) > MAX_FILE_BYTES:
            raise UploadError(("body", "tests", name), f"file larger than {MAX_FILE_BYTES // 1024 // 1024} MiB")
        try:
            text = content.decode("utf-8-sig")
        except UnicodeDecodeError:
            raise UploadError(("body", "tests", name), "not UTF-8 text") from None
        parsed.append((name, parse_curves_csv(text, name)))
    single = [(name, columns) for name, columns in parsed if PRESSURE_COLUMN not in columns]
    pressure_field = form.get("confining_pressures_mpa")
    if pressure_field:
        try:
            pressures = [float(v) for v in str(pressure_field).replace(";", ",").split(",") if v.strip()]
        except ValueError:
            raise UploadError(("body", "confining_pressures_mpa"), "must be numbers separated by commas") from None
        if len(pressures) != len(single):
            raise UploadError(
                ("body", "confining_pressures_mpa"), f"{len(pressures)} pressures for {len(single)} files"
            )
    else:
        pressures = pressures_from_names([name for name, _ in single])
    given = iter(pressures)
    tests = []
    for _, columns in parsed:
        if PRESSURE_COLUMN in columns:
            tests += split_by_pressure(columns)
        else:
            tests.append({PRESSURE_COLUMN: next(given), **columns})
    return {**job, "tests": tests}
