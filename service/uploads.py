"""The multipart form of a submission: one CSV file per lab test plus a JSON part.

- `job`: a JSON object with every field of the JSON submission except `tests`.
- `tests`: one lab file per test, as rigs and spreadsheets export them
  (`demcal.labfiles`: encodings, delimiters, decimal commas, units in the
  headers, metadata lines, sign conventions); every conversion is reported.
- σ3 of each file: the form field `confining_pressures_mpa` ("1,5,10", in the
  order of the files), or else a metadata line of the file ("Cell pressure: 5000
  kPa"), or else a number followed by "MPa" or "kPa" in the file name
  (`sandstone_5MPa.csv`, `t_0,5MPa.csv`, `s3-500kPa.csv`).
- Or a single CSV holding the whole series with a fourth column
  `confining_pressure_mpa`: its rows are split into one test per σ3 value, in
  order of first appearance (such a file needs no σ3 from the form or its name).
"""

from __future__ import annotations

import json

from starlette.datastructures import UploadFile

from demcal.labfiles import (
    CURVE_COLUMNS,
    PRESSURE_COLUMN,
    LabFile,
    LabFileError,
    pressure_from_name,
    read_lab_file,
)

MAX_FILE_BYTES = 5 * 1024 * 1024


class UploadError(ValueError):
    def __init__(self, location: tuple, message: str):
        super().__init__(message)
        self.location = location


def parse_curves_csv(content: bytes, file_name: str) -> LabFile:
    try:
        return read_lab_file(content, file_name)
    except LabFileError as error:
        raise UploadError(("body", "tests", file_name), str(error)) from None


def split_by_pressure(columns: dict[str, list[float]]) -> list[dict]:
    """Tests from a series file with a σ3 column, one per value, in order of first appearance."""
    tests: dict[float, dict[str, list[float]]] = {}
    for i, pressure in enumerate(columns[PRESSURE_COLUMN]):
        test = tests.setdefault(pressure, {column: [] for column in CURVE_COLUMNS})
        for column in CURVE_COLUMNS:
            test[column].append(columns[column][i])
    return [{PRESSURE_COLUMN: pressure, **curves} for pressure, curves in tests.items()]


def known_pressure(file_name: str, lab_file: LabFile) -> float | None:
    """σ3 of a one-test file as the file tells it: from its metadata lines, else from its name; None if neither."""
    stated = lab_file.metadata.get(PRESSURE_COLUMN)
    return float(stated) if stated is not None else pressure_from_name(file_name)


def pressure_for(file_name: str, lab_file: LabFile) -> float:
    """σ3 of a one-test file without the form field, or an error that says where to give it."""
    pressure = known_pressure(file_name, lab_file)
    if pressure is None:
        raise UploadError(
            ("body", "confining_pressures_mpa"),
            f"no confining pressure for {file_name!r}: give the form field confining_pressures_mpa, a metadata line "
            "such as 'Confining pressure: 5 MPa' above the column names, or put it in the file name, e.g. "
            "test_5MPa.csv",
        )
    if PRESSURE_COLUMN not in lab_file.metadata:
        lab_file.conversions.append(f"σ3 = {pressure:g} MPa from the file name {file_name!r}")
    return pressure


async def read_lab_files(form) -> list[tuple[str, LabFile]]:
    """(file name, what was read) for each 'tests' part of the form, in order."""
    files = [item for item in form.getlist("tests") if isinstance(item, UploadFile)]
    if not files:
        raise UploadError(("body", "tests"), "attach at least one CSV file as 'tests'")
    parsed = []
    for i, upload in enumerate(files):
        name = upload.filename or f"file {i + 1}"
        content = await upload.read(MAX_FILE_BYTES + 1)
        if len(content) > MAX_FILE_BYTES:
            raise UploadError(("body", "tests", name), f"file larger than {MAX_FILE_BYTES // 1024 // 1024} MiB")
        parsed.append((name, parse_curves_csv(content, name)))
    return parsed


async def read_multipart(form) -> tuple[dict, list[dict]]:
    """The JSON submission that the multipart form stands for, and per file what was read and converted."""
    job_text = form.get("job")
    if job_text is None:
        raise UploadError(("body", "job"), "the multipart form needs a 'job' part with the JSON settings")
    if isinstance(job_text, UploadFile):
        job_text = (await job_text.read()).decode("utf-8", errors="replace")
    try:
        job = json.loads(job_text)
    except (ValueError, RecursionError) as error:  # ValueError: also an integer of more than 4,300 digits
        reason = "nested too deeply" if isinstance(error, RecursionError) else str(error)
        raise UploadError(("body", "job"), f"not valid JSON: {reason}") from None
    if not isinstance(job, dict):
        raise UploadError(("body", "job"), "must be a JSON object")
    if "tests" in job:
        raise UploadError(("body", "job", "tests"), "tests come as CSV files in a multipart submission")
    parsed = await read_lab_files(form)
    single = [(name, lab_file) for name, lab_file in parsed if PRESSURE_COLUMN not in lab_file.columns]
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
        pressures = [pressure_for(name, lab_file) for name, lab_file in single]
    given = iter(pressures)
    tests, reports = [], []
    for name, lab_file in parsed:
        if PRESSURE_COLUMN in lab_file.columns:
            tests += split_by_pressure(lab_file.columns)
        else:
            tests.append({PRESSURE_COLUMN: next(given), **lab_file.columns})
        reports.append({"file": name, "conversions": lab_file.conversions, "metadata": lab_file.metadata})
    return {**job, "tests": tests}, reports
