"""A 2-D float64 record whose memory follows the rows held, optionally spilled to disk.

:class:`ChunkedRows` keeps a run's rows in chunks allocated as rows land in them (by
append or by sample index, in any order), and with a spill folder only a few chunks in
memory; a trajectory (:mod:`.recording`) and the ROS recorder's tables keep their rows
so.
"""

from __future__ import annotations

import os
import tempfile
from collections import OrderedDict

import numpy as np

#: Rows per chunk of a :class:`ChunkedRows` record: 4096 rows of 23 doubles are 754 KiB.
CHUNK_ROWS = 4096
#: Chunks a spilled :class:`ChunkedRows` keeps in memory (the newest ones written or read).
RESIDENT_CHUNKS = 4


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


