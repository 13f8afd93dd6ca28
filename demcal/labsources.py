"""The bytes of an uploaded lab file, opened as sheets of lines: a text file is one sheet, an Excel workbook (.xlsx)
one per non-empty worksheet.

- Text: UTF-8 with or without BOM; UTF-16 with its BOM, or without one when every other byte is NUL (a
  spreadsheet's "Unicode text"); else Windows-1252 (a superset of the printable Latin-1 that European spreadsheets
  write). A file that decodes as none of them (UTF-16 cut in the middle of a character, a binary file) is refused
  with the encoding problem named, never read as mojibake.
- Workbooks: read with openpyxl (read-only, the values Excel last computed), each cell as text, so that a sheet
  goes through the same reading as a text file. An Excel 97–2003 `.xls` is refused with the way out.

Then a sheet's lines are split into cells (`delimiter_of`, `cells_of`) and its columns read as floats
(`read_columns`, strictly: `parse_number`); what the columns mean is `demcal.labfiles`'s business.

Memory and time are bounded: a text sheet keeps the decoded text and its lines; a workbook's unpacked XML may not
exceed `MAX_WORKBOOK_XML_BYTES` (a zip bomb is refused before it is unpacked) and its reading stops past
`MAX_WORKBOOK_CELLS`.
"""

from __future__ import annotations

import csv
import io
import math
import zipfile
from dataclasses import dataclass, field
from datetime import date, datetime, time

MAX_WORKBOOK_XML_BYTES = 64 * 1024 * 1024
MAX_WORKBOOK_CELLS = 150_000
"""openpyxl reads a cell in tens of µs: a workbook's reading is stopped past this many cells (a test of 20,000
points with three columns is 60,000), so that one upload costs seconds at most."""
XLSX_MAGIC = b"PK\x03\x04"
XLS_MAGIC = b"\xd0\xcf\x11\xe0"


class LabFileError(ValueError):
    """The file cannot be read without guessing; the message names the place and the way out.

    `field` is the form field whose value would resolve it: "tests" (the file itself) or "columns" (the roles of
    the columns of a file without a row of column names)."""

    def __init__(self, message: str, field: str = "tests"):
        super().__init__(message)
        self.field = field


Line = str | list[str]
"""A text line, split later by the delimiter it uses, or a worksheet row already split into cells."""


@dataclass
class LabSheet:
    """One test's worth of a lab file: its lines (or rows), blank ones included, so that line n is lines[n - 1]
    as an editor (or Excel) numbers them."""

    name: str
    """The file name, or 'book.xlsx [sheet]' for a worksheet."""
    lines: list[Line]
    conversions: list[str] = field(default_factory=list)
    """What opening it took (an encoding other than UTF-8, a worksheet)."""


def lab_sheets(content: bytes, file_name: str) -> list[LabSheet]:
    """The sheets of a lab file: one for a text file, one per non-empty worksheet of an .xlsx workbook.

    Raises LabFileError naming the encoding or workbook problem; no other exception escapes for any content."""
    if content.startswith(XLS_MAGIC):
        raise LabFileError("an Excel 97–2003 workbook (.xls): save it as .xlsx (one sheet per test) or as CSV")
    if content.startswith(XLSX_MAGIC):
        return workbook_sheets(content, file_name)
    conversions: list[str] = []
    text = decode(content, conversions)
    lines: list[Line] = list(text.splitlines())
    if all(is_blank(line) for line in lines):
        raise LabFileError("the file is empty")
    return [LabSheet(file_name, lines, conversions)]


def is_blank(line: Line) -> bool:
    return not line.strip() if isinstance(line, str) else not any(cell.strip() for cell in line)


def decode(content: bytes, conversions: list[str]) -> str:
    """The text of a lab file; the encoding, when not UTF-8, is stated in `conversions`."""
    if content.startswith((b"\xff\xfe", b"\xfe\xff")):
        return _decode_utf16(content, "utf-16", "with its byte-order mark", conversions)
    # Without a BOM, UTF-16 of mostly ASCII text has a NUL in every other byte: in the odd bytes little-endian.
    sample = content[:4096]
    if len(sample) >= 4 and sample.count(0) >= len(sample) // 3:
        odd_nuls, even_nuls = sample[1::2].count(0), sample[0::2].count(0)
        if max(odd_nuls, even_nuls) >= 0.9 * (len(sample) // 2):
            encoding = "utf-16-le" if odd_nuls > even_nuls else "utf-16-be"
            return _decode_utf16(content, encoding, "without a byte-order mark", conversions)
    if 0 in content:
        raise LabFileError(f"not a text file: a NUL byte at offset {content.index(0)} (a binary file?); export the "
                           "test as CSV, text or .xlsx")
    try:
        text = content.decode("utf-8-sig")
    except UnicodeDecodeError:
        # Every byte decodes in Windows-1252 but five; those five are control codes no spreadsheet writes.
        text = content.decode("cp1252", errors="replace")
        if "\ufffd" in text:
            position = text.index("\ufffd")
            raise LabFileError(f"neither UTF-8 nor Windows-1252 text: byte {content[position]:#04x} at offset "
                               f"{position} decodes in neither; save the file as UTF-8") from None
        conversions.append("read as Windows-1252 (Latin-1) text: the file is not UTF-8")
    return text


def _decode_utf16(content: bytes, encoding: str, how: str, conversions: list[str]) -> str:
    try:
        text = content.decode(encoding)
    except UnicodeDecodeError as error:
        problem = "an odd number of bytes (cut in the middle of a character)" if len(content) % 2 else \
            f"bytes {error.object[error.start:error.end]!r} at offset {error.start} ({error.reason})"
        raise LabFileError(f"UTF-16 text {how} that does not decode: {problem}; save the file again as UTF-8 or "
                           "UTF-16") from None
    conversions.append(f"read as UTF-16 text {how} (a spreadsheet's 'Unicode text' export)")
    return text.removeprefix("\ufeff")


def workbook_sheets(content: bytes, file_name: str) -> list[LabSheet]:
    """One sheet per worksheet that holds anything, named 'book.xlsx [sheet]'; each cell as text."""
    try:
        archive = zipfile.ZipFile(io.BytesIO(content))
        unpacked = sum(member.file_size for member in archive.infolist())
    except Exception as error:  # zipfile raises BadZipFile, NotImplementedError, OSError, … on a damaged archive
        raise LabFileError(f"not a readable .xlsx workbook ({type(error).__name__}: {error}); save it again as "
                           ".xlsx or CSV") from None
    if unpacked > MAX_WORKBOOK_XML_BYTES:
        raise LabFileError(f"the workbook unpacks to {unpacked / 2**20:.0f} MiB, more than "
                           f"{MAX_WORKBOOK_XML_BYTES // 2**20} MiB: send fewer points, or one CSV per test")
    import openpyxl  # only workbooks need it

    sheets = []
    try:
        book = openpyxl.load_workbook(io.BytesIO(content), read_only=True, data_only=True)
        try:
            cells = 0
            for worksheet in book.worksheets:
                # Rows as long as their cells, not padded to the sheet's declared (and forgeable) dimensions.
                worksheet.reset_dimensions()
                lines: list[Line] = []
                for values in worksheet.iter_rows(values_only=True):  # every row from 1, empty ones too
                    cells += len(values) + 1
                    if cells > MAX_WORKBOOK_CELLS:
                        raise LabFileError(f"the workbook has more than {MAX_WORKBOOK_CELLS:,} cells: send fewer "
                                           "points (a test has at most 20,000), or one CSV per test")
                    lines.append([_cell_text(value) for value in values])
                if not all(is_blank(line) for line in lines):
                    sheets.append(LabSheet(f"{file_name} [{worksheet.title}]", lines,
                                           [f"sheet {worksheet.title!r} of the workbook {file_name!r}"]))
        finally:
            book.close()
    except LabFileError:
        raise
    except Exception as error:  # openpyxl raises what its zip and XML layers raise on a damaged workbook
        raise LabFileError(f"not a readable .xlsx workbook ({type(error).__name__}: {error}); save it again as "
                           ".xlsx or CSV") from None
    if not sheets:
        raise LabFileError("the workbook is empty")
    return sheets


def _cell_text(value: object) -> str:
    """A worksheet cell as a text file would hold it: numbers in full precision, empty cells as ''."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, (int, float)):
        number = float(value)
        if not math.isfinite(number):
            raise LabFileError(f"a cell holds {number}, not a finite number")
        return repr(number)
    if isinstance(value, (datetime, date, time)):
        return value.isoformat()
    return str(value)


# ---------------------------------------------------------------- a sheet's lines as cells, its cells as numbers

MAX_QUOTED_CHARACTERS = 60
"""How much of a cell or line an error message quotes."""


def quoted(text: str) -> str:
    """`text` for an error message: repr, cut to MAX_QUOTED_CHARACTERS."""
    return repr(text if len(text) <= MAX_QUOTED_CHARACTERS else text[:MAX_QUOTED_CHARACTERS] + "…")


def parse_number(text: str, decimal_comma: bool = False) -> float | None:
    r"""The finite float that `text` spells (`1.5`, `-2e+000`, `0,5` with `decimal_comma`), else None.

    Stricter than float(): no underscores (`1_0` is not 10), no `nan` or `inf`, no thousands separators, ASCII
    digits only: the numbers of `[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?`, read by float() at a fraction of a
    regular expression's cost per cell."""
    if decimal_comma:
        text = text.replace(",", ".")
    if "_" in text or not text.isascii():
        return None
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def delimiter_of(line: Line) -> str | None:
    """The delimiter of a text line (`,` `;` tab), None for runs of spaces; '' for a worksheet row."""
    if isinstance(line, list):
        return ""
    counts = {d: line.count(d) for d in (";", "\t", ",")}
    best = max(counts, key=lambda d: (counts[d], d != ","))
    return best if counts[best] else None


def cells_of(line: Line, delimiter: str | None) -> list[str]:
    if isinstance(line, list):
        return line
    if delimiter is None:
        return line.split()
    if '"' not in line:
        return line.split(delimiter)
    return next(csv.reader([line], delimiter=delimiter))


ROWS_PER_CHUNK = 4096


def read_columns(lines: list[Line], first: int, header: list[str], delimiter: str | None, decimal_comma: bool,
                 positions: dict[str, tuple[int, str, str | None]]) -> dict[str, list[float]]:
    """The recognised columns of the non-blank lines from lines[first] on, as floats, a chunk of rows at a time (a
    chunk's cells are dropped once read).

    A chunk's column is read by float() in one go and checked as parse_number checks a cell (no underscore,
    ASCII, finite); a chunk that fails is read cell by cell, to name the first bad cell."""
    values: dict[str, list[float]] = {quantity: [] for quantity in positions}
    for start in range(first, len(lines), ROWS_PER_CHUNK):
        chunk = [(number, line) for number, line in enumerate(lines[start:start + ROWS_PER_CHUNK], start=start + 1)
                 if not is_blank(line)]
        if not chunk:
            continue
        cells = [cells_of(line, delimiter) for _, line in chunk]
        if max(map(len, cells)) > len(header):
            _check_row_lengths(chunk, cells, header, delimiter)
        for quantity, (position, label, _) in positions.items():
            column = [row[position] if position < len(row) else "" for row in cells]
            if decimal_comma:
                column = [cell.replace(",", ".") for cell in column]
            values[quantity] += _floats(column, chunk, label)
    return values


def _floats(column: list[str], chunk: list[tuple[int, Line]], label: str) -> list[float]:
    joined = "".join(column)
    if "_" not in joined and joined.isascii():
        try:
            floats = list(map(float, column))
            if math.isfinite(math.fsum(floats)):
                return floats
        except (ValueError, OverflowError):  # fsum overflows on finite values near the float limit
            pass
    floats = []
    for (number, _), cell in zip(chunk, column, strict=True):
        value = parse_number(cell)
        if value is None:
            underscore = " (an underscore is not a decimal point)" if "_" in cell else ""
            raise LabFileError(f"line {number}, column {quoted(label)}: {quoted(cell)} is not a number{underscore}")
        floats.append(value)
    return floats


def _check_row_lengths(chunk: list[tuple[int, Line]], cells: list[list[str]], header: list[str],
                       delimiter: str | None) -> None:
    for (number, _), row in zip(chunk, cells, strict=True):
        if len(row) > len(header) and len([cell for cell in row if cell.strip()]) > len(header):
            hint = (": decimal commas in a comma-separated file? Export with ';' as the delimiter"
                    if delimiter == "," else "")
            raise LabFileError(f"line {number} has {len(row)} cells for {len(header)} columns{hint}")
