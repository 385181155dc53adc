"""A run's tracking metrics (rms error, over the last 10 s, peak command), read in blocks.

:class:`ErrorMetrics` takes a run's ``t``, ``e = y - y_d`` and ``v`` block by block, so
its memory does not grow with the run, and gives numpy's numbers over the whole columns
bit for bit (:class:`PairwiseSum` sums in numpy's pairwise order).
"""

from __future__ import annotations

import math

import numpy as np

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


