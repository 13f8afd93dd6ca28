"""The bytes of an uploaded lab file, opened as sheets of lines: a text file is one sheet, an Excel workbook (.xlsx)
one per non-empty worksheet.

- Text: UTF-8 with or without BOM; UTF-16 with its BOM, or without one when every other byte is NUL (a
  spreadsheet's "Unicode text"); else Windows-1252 (a superset of the printable Latin-1 that European spreadsheets
  write). A file that decodes as none of them (UTF-16 cut in the middle of a character, a binary file) is refused
  with the encoding problem named, never read as mojibake.
- Workbooks: read with openpyxl (read-only, the values Excel last computed), each cell as text, so that a sheet
  goes through the same reading as a text file. An Excel 97–2003 `.xls` is refused with the way out.

Memory and time are bounded: a text sheet keeps the decoded text and its lines; a workbook's unpacked XML may not
exceed `MAX_WORKBOOK_XML_BYTES` (a zip bomb is refused before it is unpacked) and its reading stops past
`MAX_WORKBOOK_CELLS`.
"""

from __future__ import annotations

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
    except (zipfile.BadZipFile, ValueError, OSError) as error:
        raise LabFileError(f"not a readable .xlsx workbook ({error}); save it again as .xlsx or CSV") from None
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
