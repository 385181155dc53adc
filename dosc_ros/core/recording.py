"""The trajectory record of a run, its CSV file and its summary.

A run's rows (:func:`trajectory_columns`) are a :class:`TrajectoryRows`, read block by
block: :class:`Trajectory` records them (in a :class:`~dosc_ros.core.chunked_rows.ChunkedRows`),
:class:`BlockTrajectory` computes them from the recorder's tables. The CSV and the summary
are written atomically from the blocks; the summary's metrics are
:func:`trajectory_metrics` (:mod:`.error_metrics`).
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

import numpy as np

from ..safe_files import open_new_file  # noqa: F401 - also offered here
from .chunked_rows import CHUNK_ROWS, ChunkedRows, join_blocks
from .error_metrics import ErrorMetrics


def trajectory_columns(n: int) -> list[str]:
    """``t,x1..xn,yd,e,v,u,mu1..mun,z1..zn,Dhat1..Dhatn,Dtrue1..Dtruen,Wnorm1..Wnormn``."""
    cols = ["t"] + [f"x{i}" for i in range(1, n + 1)] + ["yd", "e", "v", "u"]
    for stem in ("mu", "z", "Dhat", "Dtrue", "Wnorm"):
        cols += [f"{stem}{i}" for i in range(1, n + 1)]
    return cols


class TrajectoryRows:
    """The rows of a run in :func:`trajectory_columns` order, read block by block.

    Whatever holds them (:class:`Trajectory`'s record, the recorder's tables), a
    consumer reads :meth:`blocks` (``(start, array)`` pairs in row order): the CSV,
    the summary's metrics, the figures and the bag are written that way, so
    their memory does not grow with the run. :attr:`data` and :meth:`column`
    join the blocks into one array (for short runs and tests).
    """

    n: int
    columns: list[str]

    def __len__(self) -> int:
        raise NotImplementedError

    def blocks(self):
        """Yield ``(start, rows x columns array)`` in row order, covering every row once."""
        raise NotImplementedError

    @property
    def data(self) -> np.ndarray:
        """All rows as one new array, shape (rows, columns)."""
        return join_blocks(self.blocks(), len(self), len(self.columns))

    def column(self, name: str) -> np.ndarray:
        return join_blocks(self.blocks(), len(self), len(self.columns),
                           column=self.columns.index(name))

    def write_csv(self, path) -> None:
        """Write the rows with the header; values in full precision (``repr``)."""
        write_csv(path, self.columns, self.blocks())


class Trajectory(TrajectoryRows):
    """Rows of a run, one per sample, in :func:`trajectory_columns` order.

    Rows are kept in a :class:`ChunkedRows` record, so a run costs 8 bytes per
    value recorded (plus at most one partly filled chunk), whatever duration
    it was asked for, and nothing recorded is lost on a stop. With ``spill`` (a
    folder) the record is kept on disk there and only a few chunks in memory.
    """

    def __init__(self, n: int, chunk_rows: int = CHUNK_ROWS, spill=None):
        self.n = n
        self.columns = trajectory_columns(n)
        self.record = ChunkedRows(len(self.columns), chunk_rows, spill=spill)
        self._joined = None        # (rows, array) cache of :attr:`data`

    def __len__(self) -> int:
        return self.record.rows

    def append(self, t, x, yd, v, u, mu, z, d_hat, d_true, w_norm) -> None:
        """Add the row of one sample."""
        # One assignment of the whole row: a numpy call per block would cost more than the
        # values themselves.
        self.record.append([t, *x, yd, x[0] - yd, v, u, *mu, *z, *d_hat, *d_true, *w_norm])

    def blocks(self):
        return self.record.blocks()

    @property
    def data(self) -> np.ndarray:
        """The recorded rows, shape (rows, columns): one contiguous copy, cached until the
        next append (writing and summarising go through the blocks)."""
        rows = self.record.rows
        if self._joined is None or self._joined[0] != rows:
            self._joined = (rows, self.record.to_array())
        return self._joined[1]

    def column(self, name: str) -> np.ndarray:
        return self.record.column(self.columns.index(name))

    def close(self) -> None:
        """Free the record (a spill file with it)."""
        self.record.close()
        self._joined = None


class BlockTrajectory(TrajectoryRows):
    """A trajectory of ``rows`` rows whose blocks ``make_blocks()`` computes on each read
    (the recorder joins its tables so, without a copy of the run)."""

    def __init__(self, n: int, rows: int, make_blocks):
        self.n = n
        self.columns = trajectory_columns(n)
        self.rows = int(rows)
        self._make_blocks = make_blocks

    def __len__(self) -> int:
        return self.rows

    def blocks(self):
        return self._make_blocks() if self.rows else iter(())


def trajectory_metrics(trajectory: TrajectoryRows, duration: float) -> dict:
    """Tracking metrics of ``trajectory`` (:class:`ErrorMetrics`), read block by block."""
    col = {name: j for j, name in enumerate(trajectory.columns)}
    metrics = ErrorMetrics(len(trajectory), duration)
    for _, block in trajectory.blocks():
        metrics.add(block[:, col["t"]], block[:, col["e"]], block[:, col["v"]])
    return metrics.value()


def temporary_path(path) -> Path:
    """Where a file is written before it is renamed into place: ``<name>.tmp``."""
    path = Path(path)
    return path.with_name(path.name + ".tmp")


def write_atomically(path, write) -> Path:
    """Call ``write(stream)`` on ``<path>.tmp``, flush it to disk, rename it to ``path``.

    A reader sees the old file or the whole new one, never a part. On any
    error (a full disk: ``OSError``) the temporary file is removed and the
    error raised again.
    """
    path = Path(path)
    tmp = temporary_path(path)
    try:
        with open_new_file(tmp) as stream:
            write(stream)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def write_csv(path, columns, data) -> None:
    """Write ``columns`` then the rows of ``data`` (an array, or ``(start, block)`` pairs
    as :meth:`ChunkedRows.blocks` yields them), atomically; NaN is an empty cell."""
    def write(stream):
        writer = csv.writer(stream)
        writer.writerow(columns)
        blocks = [(0, data)] if isinstance(data, np.ndarray) else data
        for _, block in blocks:
            stream.write(_csv_lines(block))
    write_atomically(path, write)


def _csv_lines(block: np.ndarray) -> str:
    """The CSV lines of ``block``'s rows: each value as ``repr`` gives it, NaN (no value: an
    absent truth, a row never written) an empty cell, ``\r\n`` after each row.

    The bytes ``csv.writer`` writes for those cells (no value needs quoting); a row is
    formatted by ``repr`` of its list in one C call, not value by value.
    """
    rows = block.tolist()
    has_nan = np.isnan(block).any(axis=1).tolist() if len(rows) else []
    lines = [",".join(repr(v) if v == v else "" for v in row) if nan
             else repr(row)[1:-1].replace(", ", ",")
             for row, nan in zip(rows, has_nan)]
    lines.append("")
    return "\r\n".join(lines) if len(lines) > 1 else ""


def read_csv(path) -> tuple[list[str], np.ndarray]:
    """Read a trajectory CSV back: (header, rows); an empty cell is NaN."""
    with open(path, newline="", encoding="utf-8") as stream:
        reader = csv.reader(stream)
        header = next(reader)
        rows = [[float(v) if v else math.nan for v in row] for row in reader]
    return header, np.array(rows, dtype=float).reshape(-1, len(header))


def finite_json(summary: dict) -> dict:
    """``summary`` with every NaN or infinite number replaced by None, and why.

    JSON has no NaN or infinity. Each replaced value's dotted key is listed in
    ``null_reasons`` with the value it had (``"rms_error": "inf (not finite)"``),
    so a null never hides what happened.
    """
    reasons: dict[str, str] = {}

    def clean(value, key):
        if isinstance(value, np.generic):
            value = value.item()
        if isinstance(value, float) and not math.isfinite(value):
            reasons[key] = f"{value!r} (not finite)"
            return None
        if isinstance(value, dict):
            return {k: clean(v, f"{key}.{k}" if key else str(k)) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [clean(v, f"{key}[{i}]") for i, v in enumerate(value)]
        return value

    out = clean(summary, "")
    if reasons:
        out["null_reasons"] = {**out.get("null_reasons", {}), **reasons}
    return out


def write_summary(path, summary: dict) -> None:
    """Write ``summary.json`` atomically; non-finite numbers become null (:func:`finite_json`)."""
    def write(stream):
        json.dump(finite_json(summary), stream, indent=2, sort_keys=True, allow_nan=False,
                  default=_json_default)
        stream.write("\n")
    write_atomically(path, write)


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {value!r}")

