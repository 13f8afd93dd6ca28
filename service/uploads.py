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

The files are read off the event loop, so that parsing a large upload never holds /health or any other request:
in a thread of the pool, or, from `PROCESS_PARSE_BYTES` of files on, in a process of the API's parsing pool (a
thread holds the GIL between switches: measured, a 5 MiB file held /health for up to 270 ms that way; a process
also gives its memory back when it ends).
"""

from __future__ import annotations

import asyncio
import json
import multiprocessing
from concurrent.futures import ProcessPoolExecutor

from starlette.concurrency import run_in_threadpool
from starlette.datastructures import UploadFile

from demcal.labfiles import (
    CURVE_COLUMNS,
    PRESSURE_COLUMN,
    LabFile,
    parse_number,
)
from demcal.service.lab_parsing import UploadError, parse_lab_files, short
from demcal.service.schemas import MAX_POINTS_PER_TEST

MAX_FILE_BYTES = 5 * 1024 * 1024
PROCESS_PARSE_BYTES = 256 * 1024
"""From this many bytes of files on, a form's files are parsed in another process (below, a thread's few
milliseconds cost less than a process's start)."""
PARSING_PROCESSES = 2
"""Large uploads parsed at once per API process; more wait their turn, so memory stays bounded."""
_parsing_pool: ProcessPoolExecutor | None = None


def parsing_pool() -> ProcessPoolExecutor:
    """The API process's pool for large uploads: spawned (a fork of a threaded server is unsafe), each process
    ending after one parse so that its memory goes back to the system."""
    global _parsing_pool
    if _parsing_pool is None:
        _parsing_pool = ProcessPoolExecutor(PARSING_PROCESSES, mp_context=multiprocessing.get_context("spawn"),
                                            max_tasks_per_child=1)
    return _parsing_pool


def shutdown_parsing_pool() -> None:
    global _parsing_pool
    if _parsing_pool is not None:
        _parsing_pool.shutdown(cancel_futures=True)
        _parsing_pool = None


MAX_FIELD_CHARACTERS = 10_000
"""Of the form fields columns and confining_pressures_mpa."""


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
    if sum(len(content) for _, content in files) < PROCESS_PARSE_BYTES:
        return await run_in_threadpool(parse_lab_files, files, columns, pressures, MAX_POINTS_PER_TEST)
    return await asyncio.get_running_loop().run_in_executor(parsing_pool(), parse_lab_files, files, columns,
                                                            pressures, MAX_POINTS_PER_TEST)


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
