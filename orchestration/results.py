"""Results: recorders the master's loop hands each row to, and the CSV format.

A result CSV has ``time`` first, then one ``component.variable`` column per recorded
variable.  Every float is written with the shortest digits that read back to the same
double (``float(text) == value`` bit for bit), by blocks of rows.

Two recorders, used alone or together (:class:`Tee`):

* :class:`CsvRecorder` streams rows to the CSV, a block at a time (memory does not
  grow with the run's length);
* :class:`ArrayRecorder` keeps every row in memory (the API's default).
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Sequence

import numpy as np

try:  # fast, exact shortest float formatting (Ryu) of a whole block in C
    import orjson
except ImportError:  # pragma: no cover - declared dependency; the numpy path is exact too
    orjson = None

__all__ = ["ArrayRecorder", "CsvRecorder", "Recorder", "Tee", "format_block", "read_csv", "to_structured"]


def to_structured(rows: np.ndarray, names: Sequence[str]) -> np.ndarray:
    """View a (n, 1+len(names)) float array as a structured array with ``time`` first."""
    dtype = np.dtype([("time", np.float64)] + [(n, np.float64) for n in names])
    rows = np.ascontiguousarray(rows, dtype=np.float64)
    return rows.view(dtype).reshape(rows.shape[0])


def format_block(block: np.ndarray) -> bytes:
    """CSV lines (``\\n``-terminated) of a 2-D float block, each value round-trip exact.

    orjson writes the shortest round-trip digits of finite doubles (it writes ``null``
    for nan and inf, so a block holding one goes through ``%.17g``, also exact).
    """
    if not block.size:
        return b""
    if orjson is not None and np.isfinite(block).all():
        text = orjson.dumps(np.ascontiguousarray(block), option=orjson.OPT_SERIALIZE_NUMPY)
        return text[2:-2].replace(b"],[", b"\n") + b"\n"
    buf = io.BytesIO()
    np.savetxt(buf, block, fmt="%.17g", delimiter=",")
    return buf.getvalue()


class Recorder:
    """What the loop calls once per row: ``record(t, values)``.

    ``values`` is the master's whole value vector; a recorder keeps ``values[columns]``.
    This base class keeps nothing and counts the rows.

    Parameters
    ----------
    names : sequence of str
        Column names after ``time``.
    columns : array of int
        Entries of the value vector recorded, in ``names`` order.
    """

    def __init__(self, names: Sequence[str], columns: np.ndarray):
        self.names = tuple(names)
        self.columns = np.asarray(columns, dtype=np.intp)
        self.rows = 0  # rows recorded

    def record(self, t: float, values: np.ndarray) -> None:
        """Take one row (the base class only counts it)."""
        self.rows += 1

    def flush(self) -> None:
        """Make every row recorded so far durable (no-op in memory)."""

    def close(self) -> None:
        self.flush()


class ArrayRecorder(Recorder):
    """Every row in memory, in one array allocated for ``capacity`` rows."""

    def __init__(self, names: Sequence[str], columns: np.ndarray, capacity: int):
        super().__init__(names, columns)
        self._rows = np.zeros((capacity, 1 + len(self.names)))

    def record(self, t: float, values: np.ndarray) -> None:
        row = self._rows[self.rows]
        row[0] = t
        row[1:] = values[self.columns]
        self.rows += 1

    def result(self) -> np.ndarray:
        """Structured array of the rows recorded so far (a copy if the run stopped early)."""
        rows = self._rows if self.rows == len(self._rows) else self._rows[:self.rows].copy()
        return to_structured(rows, self.names)


class CsvRecorder(Recorder):
    """Stream rows to a CSV file, ``block`` rows per write (each write flushed to the OS).

    Parameters
    ----------
    path : Path
        Output file (its parent directories are created).
    block : int
        Rows formatted and written together: a killed run loses at most this many.
    """

    def __init__(self, path: str | Path, names: Sequence[str], columns: np.ndarray, block: int = 100):
        super().__init__(names, columns)
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._buf = np.zeros((max(int(block), 1), 1 + len(self.names)))
        self._pending = 0
        self._f = open(self.path, "wb")
        header = io.StringIO()
        csv.writer(header, lineterminator="\n").writerow(["time", *self.names])
        self._f.write(header.getvalue().encode("utf-8"))
        self._f.flush()

    def record(self, t: float, values: np.ndarray) -> None:
        row = self._buf[self._pending]
        row[0] = t
        row[1:] = values[self.columns]
        self._pending += 1
        self.rows += 1
        if self._pending == len(self._buf):
            self.flush()

    def flush(self) -> None:
        if self._pending and not self._f.closed:
            self._f.write(format_block(self._buf[:self._pending]))
            self._f.flush()
            self._pending = 0

    def close(self) -> None:
        if not self._f.closed:
            self.flush()
            self._f.close()


class Tee(Recorder):
    """Hand each row to several recorders."""

    def __init__(self, *recorders: Recorder):
        super().__init__(recorders[0].names, recorders[0].columns)
        self.recorders = recorders

    def record(self, t: float, values: np.ndarray) -> None:
        for r in self.recorders:
            r.record(t, values)
        self.rows += 1

    def flush(self) -> None:
        for r in self.recorders:
            r.flush()

    def close(self) -> None:
        for r in self.recorders:
            r.close()


def read_csv(path: str | Path) -> np.ndarray:
    """Read a result CSV back as a structured array (column names kept verbatim)."""
    with open(path, newline="") as f:
        names = next(csv.reader(f))
        rest = f.read()
    data = (np.loadtxt(io.StringIO(rest), delimiter=",", ndmin=2) if rest.strip()
            else np.empty((0, len(names))))
    return to_structured(data, names[1:])
