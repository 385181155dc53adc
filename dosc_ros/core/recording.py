"""The trajectory record of a run, its CSV file and its summary."""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

import numpy as np


def trajectory_columns(n: int) -> list[str]:
    """``t,x1..xn,yd,e,v,u,mu1..mun,z1..zn,Dhat1..Dhatn,Dtrue1..Dtruen,Wnorm1..Wnormn``."""
    cols = ["t"] + [f"x{i}" for i in range(1, n + 1)] + ["yd", "e", "v", "u"]
    for stem in ("mu", "z", "Dhat", "Dtrue", "Wnorm"):
        cols += [f"{stem}{i}" for i in range(1, n + 1)]
    return cols


class Trajectory:
    """Rows of a run, one per sample, in :func:`trajectory_columns` order.

    Rows are kept in a growing float array, so a recorded run of any length
    costs 8 bytes per value and nothing recorded is lost on a stop.
    """

    def __init__(self, n: int, capacity: int = 1024):
        self.n = n
        self.columns = trajectory_columns(n)
        self._data = np.empty((max(capacity, 1), len(self.columns)))
        self._rows = 0

    def __len__(self) -> int:
        return self._rows

    def append(self, t, x, yd, v, u, mu, z, d_hat, d_true, w_norm) -> None:
        """Add the row of one sample."""
        if self._rows == self._data.shape[0]:
            grown = np.empty((2 * self._data.shape[0], self._data.shape[1]))
            grown[:self._rows] = self._data[:self._rows]
            self._data = grown
        # One assignment of the whole row: a numpy call per block would cost more than the
        # values themselves.
        self._data[self._rows] = [t, *x, yd, x[0] - yd, v, u, *mu, *z, *d_hat, *d_true,
                                  *w_norm]
        self._rows += 1

    @property
    def data(self) -> np.ndarray:
        """The recorded rows, shape (rows, columns) (a view)."""
        return self._data[:self._rows]

    def column(self, name: str) -> np.ndarray:
        return self.data[:, self.columns.index(name)]

    def write_csv(self, path) -> None:
        """Write the rows with the header; values in full precision (``repr``)."""
        write_csv(path, self.columns, self.data)


def write_csv(path, columns, data) -> None:
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as stream:
        writer = csv.writer(stream)
        writer.writerow(columns)
        for row in data:
            writer.writerow([repr(float(v)) for v in row])
    os.replace(tmp, path)


def read_csv(path) -> tuple[list[str], np.ndarray]:
    """Read a trajectory CSV back: (header, rows)."""
    with open(path, newline="", encoding="utf-8") as stream:
        reader = csv.reader(stream)
        header = next(reader)
        rows = [[float(v) for v in row] for row in reader]
    return header, np.array(rows, dtype=float).reshape(-1, len(header))


def error_metrics(t: np.ndarray, e: np.ndarray, v: np.ndarray, duration: float) -> dict:
    """Tracking metrics of a run.

    ``rms_error`` over every sample; ``rms_error_last10s`` and
    ``max_abs_error_last10s`` over samples with ``t >= duration - 10`` (all
    samples when the run is shorter than 10 s). For a run that stopped early
    the last-10 s window still ends at ``duration``, so it may be empty:
    then those two are None.
    """
    def rms(values):
        return float(math.sqrt(np.mean(values ** 2))) if values.size else None

    window = t >= duration - 10.0 - 1e-9
    tail = e[window]
    return {
        "rms_error": rms(e),
        "rms_error_last10s": rms(tail),
        "max_abs_error_last10s": float(np.max(np.abs(tail))) if tail.size else None,
        "max_abs_v": float(np.max(np.abs(v))) if v.size else None,
    }


def write_summary(path, summary: dict) -> None:
    """Write ``summary.json`` atomically."""
    path = Path(path)
    tmp = path.with_suffix(".json.tmp")
    with open(tmp, "w", encoding="utf-8") as stream:
        json.dump(summary, stream, indent=2, sort_keys=True, allow_nan=False,
                  default=_json_default)
        stream.write("\n")
    os.replace(tmp, path)


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {value!r}")
