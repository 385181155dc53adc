"""The trajectory record of a run, its CSV file and its summary."""

from __future__ import annotations

import csv
import json
import math
import os
import tempfile
from collections import OrderedDict
from pathlib import Path

import numpy as np

from ..safe_files import open_new_file  # noqa: F401 - also offered here

#: Rows per chunk of a :class:`ChunkedRows` record: 4096 rows of 23 doubles are 754 KiB.
CHUNK_ROWS = 4096
#: Chunks a spilled :class:`ChunkedRows` keeps in memory (the newest ones written or read).
RESIDENT_CHUNKS = 4


def trajectory_columns(n: int) -> list[str]:
    """``t,x1..xn,yd,e,v,u,mu1..mun,z1..zn,Dhat1..Dhatn,Dtrue1..Dtruen,Wnorm1..Wnormn``."""
    cols = ["t"] + [f"x{i}" for i in range(1, n + 1)] + ["yd", "e", "v", "u"]
    for stem in ("mu", "z", "Dhat", "Dtrue", "Wnorm"):
        cols += [f"{stem}{i}" for i in range(1, n + 1)]
    return cols


class ChunkedRows:
    """A 2-D float64 record of ``width`` columns whose memory follows the rows held.

    Rows live in chunks of ``chunk_rows`` rows (shape ``(chunk_rows, width)``),
    allocated only when a row lands in them, so a record costs
    ``8 * width * chunk_rows`` bytes per chunk touched, never the length a run
    asked for. Rows may be appended (:meth:`append`) or put by index
    (:meth:`put`, any order: a recorder's sample index ``k``); a row never put
    reads as NaN.

    With ``spill`` (a folder) the chunks live in a file there instead (an
    unnamed temporary file: the system frees it when the process ends, also on
    SIGKILL) and at most ``resident`` of them in memory, the most recently
    used: the record's memory is then a constant, whatever it holds, and its
    disk ``8 * width`` bytes a row (:attr:`disk_bytes`). Values read back are
    the values written, bit for bit.

    Parameters
    ----------
    width : int
        Values per row.
    chunk_rows : int
        Rows per chunk (default :data:`CHUNK_ROWS`).
    spill : str or Path, optional
        Keep the chunks in a file in this folder (default: all in memory).
    resident : int
        With ``spill``: chunks kept in memory (default :data:`RESIDENT_CHUNKS`).

    Attributes
    ----------
    rows : int
        One past the highest row index written (``len(record)``).
    """

    def __init__(self, width: int, chunk_rows: int = CHUNK_ROWS, spill=None,
                 resident: int = RESIDENT_CHUNKS):
        if width < 1 or chunk_rows < 1 or resident < 1:
            raise ValueError(f"width, chunk_rows and resident must be >= 1, got {width}, "
                             f"{chunk_rows}, {resident}")
        self.width = int(width)
        self.chunk_rows = int(chunk_rows)
        self.rows = 0
        self._chunks: OrderedDict[int, np.ndarray] = OrderedDict()
        self._tail = None          # the chunk append() writes into, and its index
        self._tail_index = -1
        self._file = None
        self.resident = int(resident)
        self._dirty: set[int] = set()     # resident chunks newer than their copy on disk
        self._stored: dict[int, int] = {}  # chunk on disk -> rows present in it
        if spill is not None:
            self._file = tempfile.TemporaryFile(dir=spill, prefix=".dosc-rows-")

    def __len__(self) -> int:
        return self.rows

    @property
    def nbytes(self) -> int:
        """Bytes held in memory by the chunks."""
        return sum(chunk.nbytes for chunk in self._chunks.values())

    @property
    def disk_bytes(self) -> int:
        """Bytes of the chunks written to the spill file (0 without ``spill``)."""
        return len(self._stored) * self.chunk_rows * self.width * 8

    def _chunk_bytes(self) -> int:
        return self.chunk_rows * self.width * 8

    def _read(self, index: int) -> np.ndarray:
        """Chunk ``index`` from the spill file (NaN if it was never written), a new array."""
        chunk = np.full((self.chunk_rows, self.width), np.nan)
        if index in self._stored:
            view, offset, fd = memoryview(chunk).cast("B"), index * self._chunk_bytes(), \
                self._file.fileno()
            while view:
                got = os.preadv(fd, [view], offset)
                if got <= 0:
                    raise OSError(f"the spilled record ended early at chunk {index}")
                view, offset = view[got:], offset + got
        return chunk

    def _write(self, index: int, chunk: np.ndarray) -> None:
        view, offset, fd = memoryview(chunk).cast("B"), index * self._chunk_bytes(), \
            self._file.fileno()
        while view:
            written = os.pwrite(fd, view, offset)
            view, offset = view[written:], offset + written
        self._stored[index] = present_rows(chunk)

    def _chunk(self, index: int) -> np.ndarray:
        """Chunk ``index`` to write into (allocated, or read back from the spill file)."""
        chunk = self._chunks.get(index)
        if chunk is None:
            chunk = (self._read(index) if self._file is not None
                     else np.full((self.chunk_rows, self.width), np.nan))
            self._chunks[index] = chunk
            if self._file is not None:
                self._evict()
        elif self._file is not None:
            self._chunks.move_to_end(index)
        if self._file is not None:
            self._dirty.add(index)
        return chunk

    def _evict(self) -> None:
        while len(self._chunks) > self.resident:
            index, chunk = self._chunks.popitem(last=False)
            if index in self._dirty:
                self._write(index, chunk)
                self._dirty.discard(index)
            if index == self._tail_index:
                self._tail, self._tail_index = None, -1

    def append(self, values) -> None:
        """Write ``values`` (``width`` numbers) as row ``len(self)``."""
        k = self.rows
        offset = k - self._tail_index * self.chunk_rows
        if self._tail is None or offset >= self.chunk_rows:
            self._tail_index = k // self.chunk_rows
            self._tail = self._chunk(self._tail_index)
            offset = k - self._tail_index * self.chunk_rows
        self._tail[offset] = values
        self.rows = k + 1

    def put(self, k: int, values) -> None:
        """Write ``values`` as row ``k`` (``k >= 0``; rows between stay NaN)."""
        if k < 0:
            raise ValueError(f"row index must be >= 0, got {k}")
        self._chunk(k // self.chunk_rows)[k % self.chunk_rows] = values
        if k >= self.rows:
            self.rows = k + 1

    def _peek(self, index: int):
        """Chunk ``index`` to read (resident, read from the spill file, or None if never
        written), without changing what stays in memory."""
        chunk = self._chunks.get(index)
        if chunk is None and index in self._stored:
            chunk = self._read(index)
        return chunk

    def row(self, k: int) -> np.ndarray:
        """Row ``k`` (NaN where nothing was put). Spilled: the chunk is read into memory."""
        index = k // self.chunk_rows
        if self._file is not None and (index in self._chunks or index in self._stored):
            chunk = self._chunks.get(index)
            if chunk is None:
                chunk = self._read(index)
                self._chunks[index] = chunk
                self._evict()
            return chunk[k % self.chunk_rows]
        chunk = self._chunks.get(index)
        return chunk[k % self.chunk_rows] if chunk is not None else np.full(self.width, np.nan)

    def __getitem__(self, k: int) -> np.ndarray:
        """``record[k]``: :meth:`row` ``k`` (an integer index; slices: :meth:`to_array`)."""
        if not isinstance(k, (int, np.integer)) or k < 0:
            raise TypeError(f"a ChunkedRows index is a row number >= 0, got {k!r}")
        return self.row(int(k))

    def blocks(self, stop: int | None = None, start: int = 0):
        """Yield ``(start, array)`` for rows ``start..stop-1`` in order, one per chunk.

        ``start`` is a multiple of ``chunk_rows``. Each array is a view of its chunk
        (rows never written are NaN, including chunks never allocated, yielded as NaN
        arrays); spilled chunks not in memory are read one at a time.
        """
        stop = self.rows if stop is None else stop
        for first in range(start, stop, self.chunk_rows):
            chunk = self._peek(first // self.chunk_rows)
            size = min(self.chunk_rows, stop - first)
            yield first, (chunk[:size] if chunk is not None
                          else np.full((size, self.width), np.nan))

    def to_array(self, stop: int | None = None) -> np.ndarray:
        """Rows ``0..stop-1`` (default all) as one new ``(stop, width)`` array."""
        stop = self.rows if stop is None else stop
        return join_blocks(self.blocks(stop), stop, self.width)

    def column(self, j: int, stop: int | None = None) -> np.ndarray:
        """Column ``j`` of rows ``0..stop-1`` as a new 1-D array."""
        stop = self.rows if stop is None else stop
        return join_blocks(self.blocks(stop), stop, self.width, column=j)

    def present(self, stop: int | None = None) -> int:
        """How many of rows ``0..stop-1`` were written (their first value is not NaN).

        Counted per chunk and kept for the chunks on disk, so a spilled record is not
        read back to answer.
        """
        stop = self.rows if stop is None else stop
        count = 0
        indices = set(self._chunks) | set(self._stored)
        for index in indices:
            first = index * self.chunk_rows
            if first >= stop:
                continue
            size = min(self.chunk_rows, stop - first)
            if index not in self._chunks and size == self.chunk_rows:
                count += self._stored[index]
                continue
            chunk = self._peek(index)
            count += present_rows(chunk[:size])
        return count

    def close(self) -> None:
        """Drop the chunks; a spill file is closed (and so freed)."""
        self._chunks.clear()
        self._tail, self._tail_index = None, -1
        if self._file is not None:
            self._file.close()
            self._file = None
            self._stored.clear()


def join_blocks(blocks, rows: int, width: int, column: int | None = None) -> np.ndarray:
    """The ``(start, array)`` pairs of ``blocks`` joined into one new ``(rows, width)``
    array, or only its ``column`` (a ``(rows,)`` array)."""
    out = np.empty((rows, width) if column is None else rows)
    for start, block in blocks:
        out[start:start + len(block)] = block if column is None else block[:, column]
    return out


def present_rows(block: np.ndarray) -> int:
    """Rows of ``block`` whose first value is not NaN."""
    return int(np.count_nonzero(~np.isnan(block[:, 0])))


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


#: numpy's pairwise summation sums runs of at most this many values directly.
PAIRWISE_BLOCK = 128


class PairwiseSum:
    """The sum of ``total`` float64 values given in pieces, equal to ``np.add.reduce`` of
    them all at once, bit for bit.

    numpy sums a contiguous float64 array pairwise: ``n`` values are split at
    ``n2 = n // 2 - (n // 2) % 8`` while ``n > 128``. The split points depend only
    on ``n``, so walking the same tree over the pieces as they come (each subtree
    that lies within the values at hand summed by numpy itself) gives the same
    rounding as one sum over the whole array, with only the unfinished values in memory.
    """

    def __init__(self, total: int):
        self.total = int(total)
        self._todo = [("node", 0, self.total)] if self.total > 0 else []
        self._values: list[np.float64] = []
        self._buffer = np.empty(0)
        self._buffer_start = 0       # index of _buffer[0]
        self._given = 0

    def add(self, values) -> None:
        """Take the next ``len(values)`` values."""
        values = np.asarray(values, dtype=np.float64)
        if self._given + len(values) > self.total:
            raise ValueError(f"PairwiseSum of {self.total} values given "
                             f"{self._given + len(values)}")
        keep = self._buffer[self._next_start() - self._buffer_start:] if self._todo else \
            self._buffer[:0]
        self._buffer_start = self._given - len(keep)
        self._buffer = np.concatenate([keep, values]) if len(keep) else values
        self._given += len(values)
        self._walk()

    def _next_start(self) -> int:
        for entry in reversed(self._todo):
            if entry[0] == "node":
                return entry[1]
        return self._given

    def _walk(self) -> None:
        todo, values, end = self._todo, self._values, self._given
        while todo:
            entry = todo[-1]
            if entry[0] == "join":
                todo.pop()
                right = values.pop()
                values.append(values.pop() + right)
                continue
            _, start, n = entry
            if start + n <= end:
                todo.pop()
                first = start - self._buffer_start
                values.append(np.add.reduce(self._buffer[first:first + n]))
                continue
            if n <= PAIRWISE_BLOCK:
                return                  # a leaf waits for the rest of its values
            half = n // 2
            half -= half % 8
            todo.pop()
            todo += [("join",), ("node", start + half, n - half), ("node", start, half)]

    def value(self) -> np.float64:
        """The sum (all ``total`` values must have been given; 0.0 for none)."""
        if self._given != self.total:
            raise ValueError(f"PairwiseSum of {self.total} values given {self._given}")
        return self._values[0] if self._values else np.float64(0.0)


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
            # NaN (no value: an absent truth, a row never written) is an empty cell.
            writer.writerows([repr(v) if v == v else "" for v in row]
                             for row in block.tolist())
    write_atomically(path, write)


def read_csv(path) -> tuple[list[str], np.ndarray]:
    """Read a trajectory CSV back: (header, rows); an empty cell is NaN."""
    with open(path, newline="", encoding="utf-8") as stream:
        reader = csv.reader(stream)
        header = next(reader)
        rows = [[float(v) if v else math.nan for v in row] for row in reader]
    return header, np.array(rows, dtype=float).reshape(-1, len(header))


#: Seconds at the end of a run over which ``rms_error_last10s`` is taken.
LAST_WINDOW_S = 10.0


class ErrorMetrics:
    """The tracking metrics of a run of ``rows`` samples, from its blocks in row order.

    ``rms_error`` over every sample; ``rms_error_last10s`` and
    ``max_abs_error_last10s`` over samples with ``t >= duration - 10`` (all
    samples when the run is shorter than 10 s). For a run that stopped early
    the last-10 s window still ends at ``duration``, so it may be empty:
    then those two are None. The numbers equal numpy's over the whole columns
    (``sqrt(mean(e**2))``, ``max(abs(v))``) bit for bit (:class:`PairwiseSum`);
    only the window's values are kept (10 s of samples).
    """

    def __init__(self, rows: int, duration: float):
        self.rows = int(rows)
        self.threshold = duration - LAST_WINDOW_S - 1e-9
        self._squares = PairwiseSum(self.rows)
        self._tail: list[np.ndarray] = []
        self._max_v = None

    def add(self, t: np.ndarray, e: np.ndarray, v: np.ndarray) -> None:
        """Take the next rows' ``t``, ``e`` and ``v``."""
        self._squares.add(e ** 2)
        window = t >= self.threshold
        if window.any():
            self._tail.append(e[window])
        if v.size:
            peak = np.max(np.abs(v))
            self._max_v = peak if self._max_v is None else np.maximum(self._max_v, peak)

    def value(self) -> dict:
        rows = self.rows
        tail = np.concatenate(self._tail) if self._tail else np.empty(0)
        return {
            "rms_error": float(math.sqrt(self._squares.value() / rows)) if rows else None,
            "rms_error_last10s": (float(math.sqrt(np.mean(tail ** 2))) if tail.size
                                  else None),
            "max_abs_error_last10s": float(np.max(np.abs(tail))) if tail.size else None,
            "max_abs_v": float(self._max_v) if self._max_v is not None else None,
        }


def error_metrics(t: np.ndarray, e: np.ndarray, v: np.ndarray, duration: float) -> dict:
    """Tracking metrics of a run from its columns (:class:`ErrorMetrics`)."""
    metrics = ErrorMetrics(len(e), duration)
    metrics.add(np.asarray(t, dtype=float), np.asarray(e, dtype=float),
                np.asarray(v, dtype=float))
    return metrics.value()


def trajectory_metrics(trajectory: TrajectoryRows, duration: float) -> dict:
    """Tracking metrics of ``trajectory`` (:class:`ErrorMetrics`), read block by block."""
    col = {name: j for j, name in enumerate(trajectory.columns)}
    metrics = ErrorMetrics(len(trajectory), duration)
    for _, block in trajectory.blocks():
        metrics.add(block[:, col["t"]], block[:, col["e"]], block[:, col["v"]])
    return metrics.value()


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
