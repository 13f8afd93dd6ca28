"""The multipart form of a submission (and of a preview): lab files, one test per file or per worksheet.

- `job`: a JSON object with every field of the JSON submission except `tests` (a submission only).
- `tests`: one lab file per test, as rigs and spreadsheets export them (`demcal.labfiles`: encodings,
  delimiters, decimal commas, units in the headers, metadata lines, sign conventions, reversed rows), or an
  `.xlsx` workbook with one test per sheet; every conversion is reported.
- `columns`: the role and unit of each column, for files without a row of column names
  (`axial_strain[%],axial_stress[MPa]`; `skip` leaves a column out). Files that name their columns are read by
  their names.
- σ3 of each test: the form field `confining_pressures_mpa` ("1,5,10", in the order of the files and of a
  workbook's sheets), or else a metadata line of the file ("Cell pressure: 5000 kPa"), or else a number followed
  by "MPa" or "kPa" in the file (or sheet) name (`sandstone_5MPa.csv`, `t_0,5MPa.csv`, `s3-500kPa.csv`).
- Or a single file holding the whole series with a fourth column `confining_pressure_mpa`: its rows are split
  into one test per σ3 value, in order of first appearance (such a file takes no σ3 from the form or its name).
- A file without volumetric (or lateral) strain is a test of σd–εa alone, scored on that curve only. Points where
  the axial strain falls back after the peak (a class II snap-back) or at the curve's start are dropped, each
  drop in the file's `warnings` (and the job's).

The files are read off the event loop (a thread of the pool), so that parsing a large upload never holds /health
or any other request.
"""

from __future__ import annotations

import json
from collections import Counter

from starlette.concurrency import run_in_threadpool
from starlette.datastructures import UploadFile

from demcal.labfiles import (
    CURVE_COLUMNS,
    PRESSURE_COLUMN,
    LabFile,
    LabFileError,
    lab_sheets,
    parse_number,
    read_sheet,
)
from demcal.service.schemas import MAX_POINTS_PER_TEST

MAX_FILE_BYTES = 5 * 1024 * 1024
MAX_FIELD_CHARACTERS = 10_000
"""Of the form fields columns and confining_pressures_mpa."""


def short(name: str) -> str:
    """A file name as a message starts with it (the error's location holds it whole)."""
    return name if len(name) <= 80 else name[:80] + "…"


class UploadError(ValueError):
    def __init__(self, location: tuple, message: str):
        super().__init__(message)
        self.location = location


def split_by_pressure(columns: dict[str, list[float]]) -> list[dict]:
    """Tests from a series file with a σ3 column, one per value, in order of first appearance."""
    tests: dict[float, dict[str, list[float]]] = {}
    for i, pressure in enumerate(columns[PRESSURE_COLUMN]):
        test = tests.setdefault(pressure, {column: [] for column in CURVE_COLUMNS if column in columns})
        for column in test:
            test[column].append(columns[column][i])
    return [{PRESSURE_COLUMN: pressure, **curves} for pressure, curves in tests.items()]


def pressure_for(file_name: str, lab_file: LabFile) -> float:
    """σ3 of a one-test file as the form, its metadata or its name gave it, or an error that says where to give
    it."""
    if lab_file.confining_pressure_mpa is None:
        raise UploadError(
            ("body", "confining_pressures_mpa"),
            f"no confining pressure for {file_name!r}: give the form field confining_pressures_mpa, a metadata line "
            "such as 'Confining pressure: 5 MPa' above the column names, or put it in the file name, e.g. "
            "test_5MPa.csv",
        )
    return lab_file.confining_pressure_mpa


def form_text(form, name: str) -> str | None:
    """A short text field of the form; None when absent or empty."""
    value = form.get(name)
    if value is None:
        return None
    if isinstance(value, UploadFile):
        raise UploadError(("body", name), "must be a text field, not a file")
    if len(value) > MAX_FIELD_CHARACTERS:
        raise UploadError(("body", name), f"longer than {MAX_FIELD_CHARACTERS} characters")
    return value.strip() or None


def confining_pressures(field: str | None) -> list[float] | None:
    """The form field confining_pressures_mpa ('1,5,10' or '1;5;10'), refused unless every value is a number."""
    if field is None:
        return None
    pressures = []
    for text in field.replace(";", ",").split(","):
        if not text.strip():
            continue
        value = parse_number(text)
        if value is None or value < 0:
            raise UploadError(("body", "confining_pressures_mpa"),
                              f"{text.strip()[:60]!r} is not a pressure in MPa: give numbers separated by commas, "
                              "each ≥ 0")
        pressures.append(value)
    return pressures


def parse_lab_files(files: list[tuple[str, bytes]], columns: str | None,
                    pressures: list[float] | None) -> list[tuple[str, LabFile]]:
    """(name, what was read) per test: one per text file, one per worksheet of a workbook, in order; the given
    pressures go to the one-test files in order. Blocking: the routes call it in a thread."""
    parsed: list[tuple[str, LabFile]] = []
    given = 0
    for file_name, content in files:
        try:
            sheets = lab_sheets(content, file_name)
        except LabFileError as error:
            raise UploadError(("body", "tests", file_name), f"{short(file_name)}: {error}") from None
        for sheet in sheets:
            pressure = pressures[given] if pressures is not None and given < len(pressures) else None
            try:
                lab_file = read_sheet(sheet, columns, pressure)
            except LabFileError as error:
                if pressures is not None and pressure is None:
                    raise UploadError(("body", "confining_pressures_mpa"),
                                      f"{len(pressures)} pressures for more files (or workbook sheets) than "
                                      "that") from None
                location = ("body", "columns") if error.field == "columns" else ("body", "tests", sheet.name)
                raise UploadError(location, f"{short(sheet.name)}: {error}") from None
            if PRESSURE_COLUMN not in lab_file.columns:
                given += 1
            _check_points(sheet.name, lab_file)
            parsed.append((sheet.name, lab_file))
    if pressures is not None and given != len(pressures):
        raise UploadError(("body", "confining_pressures_mpa"),
                          f"{len(pressures)} pressures for {given} files (or workbook sheets)")
    return parsed


def _check_points(name: str, lab_file: LabFile) -> None:
    """No test over the points a submission takes: the preview's answer stays bounded (about 1 MB a test)."""
    per_test = Counter(lab_file.columns[PRESSURE_COLUMN]) if PRESSURE_COLUMN in lab_file.columns else \
        Counter({None: len(lab_file.columns["axial_strain"])})
    pressure, points = per_test.most_common(1)[0]
    if points > MAX_POINTS_PER_TEST:
        at = "" if pressure is None else f" at σ3 = {pressure:g} MPa"
        raise UploadError(("body", "tests", name), f"{short(name)}: {points:,} points{at}, more than a test may have "
                          f"({MAX_POINTS_PER_TEST:,}): keep every k-th row, or send fewer points")


async def read_lab_files(form) -> list[tuple[str, LabFile]]:
    """(test name, what was read) for each test in the 'tests' parts of the form, in order."""
    uploads = [item for item in form.getlist("tests") if isinstance(item, UploadFile)]
    if not uploads:
        raise UploadError(("body", "tests"), "attach at least one CSV file (or a text or .xlsx lab file) as 'tests'")
    columns = form_text(form, "columns")
    pressures = confining_pressures(form_text(form, "confining_pressures_mpa"))
    files = []
    for i, upload in enumerate(uploads):
        name = upload.filename or f"file {i + 1}"
        content = await upload.read(MAX_FILE_BYTES + 1)
        if len(content) > MAX_FILE_BYTES:
            raise UploadError(("body", "tests", name), f"{short(name)}: file larger than {MAX_FILE_BYTES // 2**20} MiB")
        files.append((name, content))
    return await run_in_threadpool(parse_lab_files, files, columns, pressures)


def lab_tests(parsed: list[tuple[str, LabFile]]) -> list[dict]:
    """The tests of the JSON submission that the parsed files stand for."""
    tests = []
    for name, lab_file in parsed:
        if PRESSURE_COLUMN in lab_file.columns:
            tests += split_by_pressure(lab_file.columns)
        else:
            tests.append({PRESSURE_COLUMN: pressure_for(name, lab_file), **lab_file.columns})
    return tests


def lab_file_warnings(reports: list[dict]) -> list[str]:
    """Each uploaded file's warnings as the job's, named by the file."""
    return [f"{short(report['file'])}: {warning}" for report in reports for warning in report["warnings"]]


async def read_multipart(form) -> tuple[dict, list[dict]]:
    """The JSON submission that the multipart form stands for, and per test what was read and converted."""
    job_text = form.get("job")
    if job_text is None:
        raise UploadError(("body", "job"), "the multipart form needs a 'job' part with the JSON settings")
    if isinstance(job_text, UploadFile):
        job_text = (await job_text.read()).decode("utf-8", errors="replace")
    try:
        job = await run_in_threadpool(json.loads, job_text)
    except (ValueError, RecursionError) as error:  # ValueError: also an integer of more than 4,300 digits
        reason = "nested too deeply" if isinstance(error, RecursionError) else str(error)
        raise UploadError(("body", "job"), f"not valid JSON: {reason}") from None
    if not isinstance(job, dict):
        raise UploadError(("body", "job"), "must be a JSON object")
    if "tests" in job:
        raise UploadError(("body", "job", "tests"),
                          "tests come as CSV files (or text or .xlsx lab files) in a multipart submission")
    parsed = await read_lab_files(form)
    reports = [{"file": name, "conversions": lab_file.conversions, "metadata": lab_file.metadata,
                "warnings": lab_file.warnings} for name, lab_file in parsed]
    return {**job, "tests": lab_tests(parsed)}, reports
