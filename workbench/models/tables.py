"""Reading and writing the project's CSV files.

Every data file in ``cycles/`` and ``maps/`` is a CSV with a block of comment lines on top. Comment
lines of the form ``# key: value`` are metadata (source, licence, units, scalar parameters); other
comment lines are prose. The first non-comment line is the header.

Two layouts exist:

* a *table*: a header of column names (each with its unit, ``speed_mps``) and one row per sample;
* a *grid*: the header is ``<row axis>\\<column axis>,c1,c2,...`` and every row starts with its row
  coordinate, e.g. ``speed_rpm\\torque_nm,0,10,20`` followed by ``1000,0.1,0.2,0.3``.
"""

from __future__ import annotations

import difflib
import math

import csv
import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError


@dataclass
class CsvFile:
    path: Path
    metadata: dict[str, str]
    header: list[str]
    rows: list[list[str]]
    first_data_line: int  # 1-based line number of the first data row
    comments: list[str] = field(default_factory=list)

    def meta_float(self, key: str, default: float | None = None, lo: float | None = None, hi: float | None = None,
                   lo_open: bool = False, unit: str = "") -> float:
        """A number from a '# key: value' line: finite, and in [lo, hi] ((lo, hi] with ``lo_open``)."""
        if key not in self.metadata:
            if default is not None:
                return default
            raise InputError(self.path, "header", f"missing metadata line '# {key}: <value>'")
        try:
            v = float(self.metadata[key])
        except ValueError:
            raise InputError(self.path, f"metadata '{key}'", f"'{self.metadata[key]}' is not a number") from None
        if not math.isfinite(v):
            raise InputError(self.path, f"metadata '{key}'", f"'{self.metadata[key]}' is not a finite number")
        if (lo is not None and (v <= lo if lo_open else v < lo)) or (hi is not None and v > hi):
            span = f"{'(' if lo_open else '['}{'-inf' if lo is None else f'{lo:g}'}, {'inf)' if hi is None else f'{hi:g}]'}"
            raise InputError(self.path, f"metadata '{key}'", f"{v:g} is not in {span}{f' [{unit}]' if unit else ''}")
        return v


def read_csv(path: str | Path) -> CsvFile:
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "file", "does not exist")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as e:
        raise InputError(path, f"byte {e.start}", "is not UTF-8 text: a CSV file is expected") from None
    metadata: dict[str, str] = {}
    comments: list[str] = []
    lines = text.splitlines()
    header: list[str] | None = None
    rows: list[list[str]] = []
    first_data_line = 0
    for number, line in enumerate(lines, start=1):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            body = stripped[1:].strip()
            comments.append(body)
            if ":" in body:
                key, _, value = body.partition(":")
                key = key.strip()
                if key and " " not in key:
                    if key in metadata and metadata[key] != value.strip():
                        raise InputError(path, f"line {number}", f"metadata '{key}' is given twice, as "
                                         f"{metadata[key]!r} and {value.strip()!r}: which one is meant?")
                    metadata.setdefault(key, value.strip())
            continue
        cells = next(csv.reader(io.StringIO(stripped)))
        if header is None:
            header = [c.strip() for c in cells]
            twice = sorted({c for c in header if header.count(c) > 1 and c})
            if twice:
                raise InputError(path, f"line {number} (header)", f"column {twice[0]!r} is given twice")
            continue
        if not first_data_line:
            first_data_line = number
        rows.append([c.strip() for c in cells])
    if header is None:
        raise InputError(path, "header", "no header line found")
    if not rows:
        raise InputError(path, "data", "no data rows")
    return CsvFile(path, metadata, header, rows, first_data_line, comments)


def _to_float(path: Path, line: int, column: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise InputError(path, f"line {line}, column '{column}'", f"'{text}' is not a number") from None
    if not np.isfinite(value):
        raise InputError(path, f"line {line}, column '{column}'", f"value is {text} (NaN or infinite)")
    return value


def table_columns(f: CsvFile, required: list[str], optional: list[str] = ()) -> dict[str, np.ndarray]:
    """Numeric columns of a table file, checked for presence, NaN and row length."""
    known = list(required) + list(optional)
    missing = [c for c in required if c not in f.header]
    if missing:
        near = difflib.get_close_matches(missing[0], f.header, n=1, cutoff=0.5)
        hint = f" ('{near[0]}' is not '{missing[0]}': the unit is part of the name)" if near else ""
        raise InputError(f.path, "header", f"missing column(s) {missing}; found {f.header}{hint}")
    unknown = [c for c in f.header if c not in known]
    if unknown:  # a typo or a unit the file does not say must not be dropped silently
        near = difflib.get_close_matches(unknown[0], known, n=1, cutoff=0.5)
        hint = f"; did you mean '{near[0]}'?" if near else ""
        raise InputError(f.path, f"column '{unknown[0]}'", f"unknown column{hint} (the columns are {known})")
    wanted = [c for c in list(required) + list(optional) if c in f.header]
    out = {c: np.empty(len(f.rows)) for c in wanted}
    index = {c: f.header.index(c) for c in wanted}
    for r, row in enumerate(f.rows):
        line = f.first_data_line + r
        if len(row) != len(f.header):
            raise InputError(f.path, f"line {line}", f"{len(row)} values for {len(f.header)} columns")
        for c in wanted:
            out[c][r] = _to_float(f.path, line, c, row[index[c]])
    return out


def read_table(path: str | Path, required: list[str], optional: list[str] = ()) -> tuple[CsvFile, dict[str, np.ndarray]]:
    f = read_csv(path)
    return f, table_columns(f, required, optional)


@dataclass
class Grid:
    path: Path
    metadata: dict[str, str]
    row_name: str
    column_name: str
    row_values: np.ndarray
    column_values: np.ndarray
    values: np.ndarray  # shape (len(row_values), len(column_values))


def read_grid(path: str | Path, row_name: str, column_name: str) -> Grid:
    """A grid file whose header starts with ``row_name\\column_name``; axes strictly increasing."""
    f = read_csv(path)
    corner = f.header[0]
    expected = f"{row_name}\\{column_name}"
    if corner != expected:
        raise InputError(f.path, "header, first cell", f"expected '{expected}', found '{corner}'")
    columns = np.array([_to_float(f.path, f.first_data_line - 1, "header", c) for c in f.header[1:]])
    rows = np.empty(len(f.rows))
    values = np.empty((len(f.rows), len(columns)))
    for r, row in enumerate(f.rows):
        line = f.first_data_line + r
        if len(row) != len(columns) + 1:
            raise InputError(f.path, f"line {line}", f"{len(row) - 1} values for {len(columns)} columns")
        rows[r] = _to_float(f.path, line, row_name, row[0])
        for c, cell in enumerate(row[1:]):
            values[r, c] = _to_float(f.path, line, f"{column_name}={f.header[c + 1]}", cell)
    for name, axis in ((column_name, columns), (row_name, rows)):
        bad = np.nonzero(np.diff(axis) <= 0)[0]
        if bad.size:
            i = bad[0]
            raise InputError(f.path, f"axis '{name}'", f"not strictly increasing at {axis[i]} -> {axis[i + 1]}")
    if len(rows) < 2 or len(columns) < 2:  # one row would be an engine that never turns past it
        raise InputError(f.path, "grid", f"{len(rows)} {row_name} value(s) x {len(columns)} {column_name} value(s): "
                         "a map needs at least two of each")
    return Grid(f.path, f.metadata, row_name, column_name, rows, columns, values)


def write_csv(path: str | Path, metadata: dict[str, object], prose: list[str], header: list[str],
              rows: np.ndarray | list, fmt: str = "%.6g") -> None:
    """Write a table or grid file with the metadata block on top."""
    path = Path(path)
    out = io.StringIO()
    for key, value in metadata.items():
        out.write(f"# {key}: {value}\n")
    for line in prose:
        out.write(f"# {line}\n" if line else "#\n")
    out.write(",".join(header) + "\n")
    for row in rows:
        out.write(",".join(fmt % v if isinstance(v, (float, np.floating)) else str(v) for v in row) + "\n")
    path.write_text(out.getvalue(), encoding="utf-8")


_LOADED: dict = {}
MAX_CACHED = 256


def content_key(*paths) -> tuple | None:
    """What a file-loaded object depends on: each file's resolved path and the SHA-256 of its
    bytes (not its size and time: an edit within the file system's time resolution, or one that
    keeps the size, is still seen). None if a file cannot be read (its loader says why)."""
    import hashlib

    key = []
    for p in paths:
        p = Path(p)
        try:
            data = p.read_bytes()
        except OSError:
            return None
        key.append((str(p.resolve()), hashlib.sha256(data).hexdigest()))
    return tuple(key)


def cached_load(loader, *paths, **options):
    """``loader(*paths, **options)``, computed once per content of the files (:func:`content_key`),
    so an edited file is read again. The object returned is shared between callers: its arrays
    are read-only (components and cycles freeze them), so no caller can change what a later one
    loads; derive variants with ``dataclasses.replace``."""
    stamps = content_key(*paths)
    if stamps is None:
        return loader(*paths, **options)  # let the loader say what is wrong with the file
    key = (loader.__module__, loader.__qualname__, stamps, tuple(sorted(options.items())))
    if key not in _LOADED:
        if len(_LOADED) >= MAX_CACHED:
            _LOADED.clear()
        _LOADED[key] = loader(*paths, **options)
    return _LOADED[key]
