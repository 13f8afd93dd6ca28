"""Lab files parsed as a submission or a preview reads them: a pure function of the files' bytes and the form's
fields, importing only the lab-file reader, so that the API can run it in another process (`demcal.service.uploads`
does for large files: a thread would hold the GIL, and with it the event loop, between its switches)."""

from __future__ import annotations

from collections import Counter

from demcal.labfiles import PRESSURE_COLUMN, LabFile, LabFileError, lab_sheets, read_sheet


def short(name: str) -> str:
    """A file name as a message starts with it (the error's location holds it whole)."""
    return name if len(name) <= 80 else name[:80] + "…"


class UploadError(ValueError):
    """Bad input in a multipart form: `location` names the part (as a 422's loc does), the message the problem."""

    def __init__(self, location: tuple, message: str):
        super().__init__(message)
        self.location = location

    def __reduce__(self):
        # Raised in the parsing process, re-raised in the API's: pickled with both of its arguments.
        return (type(self), (self.location, str(self)))


def parse_lab_files(files: list[tuple[str, bytes]], columns: str | None, pressures: list[float] | None,
                    max_points_per_test: int) -> list[tuple[str, LabFile]]:
    """(name, what was read) per test: one per text file, one per worksheet of a workbook, in order; the given
    pressures go to the one-test files in order; UploadError naming the part and the problem. Blocking, and a pure
    function of its arguments: the API calls it in a thread, or in another process for large files."""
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
            _check_points(sheet.name, lab_file, max_points_per_test)
            parsed.append((sheet.name, lab_file))
    if pressures is not None and given != len(pressures):
        raise UploadError(("body", "confining_pressures_mpa"),
                          f"{len(pressures)} pressures for {given} files (or workbook sheets)")
    return parsed


def _check_points(name: str, lab_file: LabFile, max_points_per_test: int) -> None:
    """No test over the points a submission takes: the preview's answer stays bounded (about 1 MB a test)."""
    per_test = Counter(lab_file.columns[PRESSURE_COLUMN]) if PRESSURE_COLUMN in lab_file.columns else \
        Counter({None: len(lab_file.columns["axial_strain"])})
    pressure, points = per_test.most_common(1)[0]
    if points > max_points_per_test:
        at = "" if pressure is None else f" at σ3 = {pressure:g} MPa"
        raise UploadError(("body", "tests", name), f"{short(name)}: {points:,} points{at}, more than a test may have "
                          f"({max_points_per_test:,}): keep every k-th row, or send fewer points")
