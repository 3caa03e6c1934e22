"""Read a CSV log with a header row of any column names into float columns."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

__all__ = ["read_columns"]



def utf8_text(path: Path, what: str) -> str:
    """A text file's content, UTF-8 with or without a byte-order mark.

    Args:
        path: the file.
        what: what it is, for the message of a missing file (``"CSV file"``).

    Raises:
        FileNotFoundError: no such file (naming it).
        ValueError: the bytes are not UTF-8 (naming the file and the byte).
    """
    if not path.exists():
        raise FileNotFoundError(f"no such {what}: {str(path)!r}")
    try:
        return path.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None

def read_columns(path, names) -> dict:
    """The named columns of the CSV file ``path`` as float64 arrays.

    The first line is the header; every later non-blank line is one row.
    Cells must be numbers (no blanks: a row with a missing value is an
    error, never skipped).

    Args:
        path: the CSV file (UTF-8, with or without a byte-order mark).
        names: the columns to read (others in the file are ignored).

    Returns:
        Column name -> (N,) float64 array.

    Raises:
        ValueError: a missing column, a short row or a cell that is not a
            number, naming the file, the line and the column.
    """
    path = Path(path)
    text = utf8_text(path, "CSV file")
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise ValueError(f"{path}: empty file (expected a header row)") from None
    index = {}
    for j, h in enumerate(header):
        if h in index:
            raise ValueError(f"{path}: column {h!r} appears twice in the header")
        index[h] = j
    for name in names:
        if name not in index:
            raise ValueError(f"{path}: no column {name!r} in the header; it has {', '.join(header)}")
    cols = {name: [] for name in names}
    try:
        for row in reader:
            if not row or all(not c.strip() for c in row):
                continue
            line = reader.line_num
            if len(row) != len(header):
                raise ValueError(f"{path}: line {line} has {len(row)} values, expected {len(header)}")
            for name in names:
                cell = row[index[name]]
                try:
                    cols[name].append(float(cell))
                except ValueError:
                    raise ValueError(f"{path}: line {line}, column {name!r}: cannot read {cell!r} as a number") from None
    except csv.Error as exc:
        raise ValueError(f"{path}: line {reader.line_num}: not readable as CSV ({exc})") from None
    if not cols or not next(iter(cols.values())):
        raise ValueError(f"{path}: no data rows after the header")
    return {name: np.asarray(v, dtype=np.float64) for name, v in cols.items()}
