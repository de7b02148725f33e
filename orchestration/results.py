"""Result files: CSV with ``time`` first and ``component.variable`` columns."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import IO, Sequence

import numpy as np

__all__ = ["CsvWriter", "read_csv", "to_structured"]


def to_structured(rows: np.ndarray, names: Sequence[str]) -> np.ndarray:
    """View a (n, 1+len(names)) float array as a structured array with ``time`` first."""
    dtype = np.dtype([("time", np.float64)] + [(n, np.float64) for n in names])
    rows = np.ascontiguousarray(rows, dtype=np.float64)
    return rows.view(dtype).reshape(rows.shape[0])


class CsvWriter:
    """Append rows to a CSV file incrementally.

    Parameters
    ----------
    path : Path
        Output file (parent directories are created).
    names : sequence of str
        Column names after ``time``.
    flush_every : int
        Rows buffered between flushes to disk.
    """

    def __init__(self, path: str | Path, names: Sequence[str], flush_every: int = 100):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.flush_every = flush_every
        self._f: IO[str] = open(self.path, "w", newline="")
        csv.writer(self._f).writerow(["time", *names])
        self._f.flush()
        self._written = 0
        self._fmt = ",".join(["%.17g"] * (1 + len(names)))

    def write_upto(self, rows: np.ndarray, n: int, force: bool = False) -> None:
        """Write ``rows[written:n]`` if at least ``flush_every`` are pending or ``force``."""
        if n - self._written >= self.flush_every or (force and n > self._written):
            np.savetxt(self._f, rows[self._written:n], fmt=self._fmt)
            self._f.flush()
            self._written = n

    @property
    def rows_written(self) -> int:
        return self._written

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()

    def __enter__(self) -> "CsvWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_csv(path: str | Path) -> np.ndarray:
    """Read a result CSV back as a structured array (column names kept verbatim)."""
    with open(path, newline="") as f:
        names = next(csv.reader(f))
        rest = f.read()
    data = (np.loadtxt(io.StringIO(rest), delimiter=",", ndmin=2) if rest.strip()
            else np.empty((0, len(names))))
    return to_structured(data, names[1:])
