"""The paper's figures of one run, drawn from its trajectory's columns block by block."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .core.recording import open_new_file


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    # Draw a long path in pieces: without it Agg refuses paths of millions of points
    # ("Exceeded cell block limit"), measured on a 1.8 million-sample series.
    matplotlib.rcParams["agg.path.chunksize"] = 10000
    return plt


def save_png(fig, path, dpi: int) -> Path:
    """Draw ``fig`` into ``<path>.tmp``, rename it to ``path`` when whole, close ``fig``.

    A full disk or an interrupt leaves no half-written PNG under the final name.
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open_new_file(tmp, binary=True) as stream:
            fig.savefig(stream, dpi=dpi, format="png")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    finally:
        _pyplot().close(fig)
    return path


#: Above this many samples a series is drawn from its envelope (:func:`envelope`); runs
#: up to 100 s at 1 ms are drawn sample by sample.
MAX_PLOTTED_SAMPLES = 100_000
#: Buckets of an envelope: two samples each, about six per pixel of a 630-pixel-wide axis.
ENVELOPE_BUCKETS = 2000


class Envelopes:
    """The points drawn of every column of a run, taken from its rows block by block.

    A run of at most ``limit`` samples (or ``2 * buckets``) keeps every row:
    each series is drawn sample by sample. A longer one keeps, per column, the
    smallest and largest value of each of ``buckets`` equal runs of samples (the
    first of equal ones; NaN-aware: an all-NaN run keeps its first sample) and
    the ``count % buckets`` samples after the last run, in time order, so every
    peak is still drawn and memory does not grow with the run. The points are
    the same whether the rows come in one array or in any blocks.

    Parameters
    ----------
    count : int
        Rows the run has (all must be given, in order, through :meth:`add`).
    width : int
        Columns per row.
    time_column : int
        The column of ``t`` (each point is drawn at its sample's time).
    """

    def __init__(self, count: int, width: int, time_column: int = 0,
                 buckets: int = ENVELOPE_BUCKETS, limit: int = MAX_PLOTTED_SAMPLES):
        self.count, self.width, self.time_column = int(count), int(width), time_column
        self.thinned = self.count > max(limit, 2 * buckets)
        self._kept: list[np.ndarray] = []      # whole rows (short runs; the remainder)
        if self.thinned:
            self.buckets = buckets
            self.size = self.count // buckets
            self.whole = buckets * self.size
            shape = (buckets, self.width)
            self._low = {"index": np.full(shape, -1), "key": np.full(shape, np.inf),
                         "t": np.full(shape, np.nan), "y": np.full(shape, np.nan)}
            self._high = {"index": np.full(shape, -1), "key": np.full(shape, -np.inf),
                          "t": np.full(shape, np.nan), "y": np.full(shape, np.nan)}

    def add(self, start: int, block: np.ndarray) -> None:
        """Take rows ``start..start+len(block)-1`` (each row once, in order)."""
        if not self.thinned:
            self._kept.append(np.array(block, dtype=float))
            return
        stop = start + len(block)
        size, whole = self.size, self.whole
        if stop > whole:
            self._kept.append(np.array(block[max(whole, start) - start:], dtype=float))
        end = min(stop, whole)
        if start >= end:
            return
        head = min(end, -(-start // size) * size)          # the first bucket boundary
        middle = head + (end - head) // size * size
        for first, last in ((start, head), (middle, end)):
            if first < last:
                self._merge(first // size, first, block[first - start:last - start])
        if middle > head:
            rows = block[head - start:middle - start]
            buckets = rows.reshape(-1, size, self.width)
            for side, pick in ((self._low, np.argmin), (self._high, np.argmax)):
                fill = np.inf if side is self._low else -np.inf
                keys = np.where(np.isnan(buckets), fill, buckets)
                index = pick(keys, axis=1)                   # (buckets, width)
                b = slice(head // size, middle // size)
                side["index"][b] = head + np.arange(len(buckets))[:, None] * size + index
                side["key"][b] = np.take_along_axis(keys, index[:, None, :], axis=1)[:, 0]
                side["y"][b] = np.take_along_axis(buckets, index[:, None, :], axis=1)[:, 0]
                side["t"][b] = np.take_along_axis(buckets[:, :, self.time_column], index,
                                                  axis=1)

    def _merge(self, bucket: int, first: int, rows: np.ndarray) -> None:
        """Fold rows ``first..`` (part of one bucket) into what it holds (earlier rows win
        ties)."""
        for side, pick, better in ((self._low, np.argmin, np.less),
                                   (self._high, np.argmax, np.greater)):
            fill = np.inf if side is self._low else -np.inf
            keys = np.where(np.isnan(rows), fill, rows)
            index = pick(keys, axis=0)
            columns = np.arange(self.width)
            key = keys[index, columns]
            unset = side["index"][bucket] < 0
            take = unset | better(key, side["key"][bucket])
            side["index"][bucket] = np.where(take, first + index, side["index"][bucket])
            side["key"][bucket] = np.where(take, key, side["key"][bucket])
            side["y"][bucket] = np.where(take, rows[index, columns], side["y"][bucket])
            side["t"][bucket] = np.where(take, rows[index, self.time_column],
                                         side["t"][bucket])

    def points(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        """``(t, y)`` to draw of column ``j``."""
        kept = np.concatenate(self._kept) if self._kept else np.empty((0, self.width))
        rest_t, rest_y = kept[:, self.time_column], kept[:, j]
        if not self.thinned:
            return rest_t, rest_y
        low, high = self._low, self._high
        low_first = low["index"][:, j] <= high["index"][:, j]

        def in_time_order(field):   # each bucket's minimum and maximum, the earlier first
            pair = np.stack([low[field][:, j], high[field][:, j]], axis=1)
            return np.where(low_first[:, None], pair, pair[:, ::-1]).ravel()
        return (np.concatenate([in_time_order("t"), rest_t]),
                np.concatenate([in_time_order("y"), rest_y]))


def envelope(t: np.ndarray, y: np.ndarray, buckets: int = ENVELOPE_BUCKETS,
             limit: int = MAX_PLOTTED_SAMPLES):
    """``(t, y)`` of more than ``limit`` samples thinned to ``buckets`` minima and maxima
    (:class:`Envelopes` of one series); a shorter series comes back as it is."""
    if len(y) <= max(limit, 2 * buckets):
        return t, y
    series = Envelopes(len(y), 2, buckets=buckets, limit=limit)
    series.add(0, np.column_stack([t, y]))
    return series.points(1)


#: The PNG files :func:`draw_run_figures` writes (in this order).
RUN_FIGURES = ("tracking.png", "tracking_error.png", "states.png", "surfaces.png",
               "auxiliary.png", "weights.png", "disturbance_estimates.png", "control.png")


def trajectory_envelopes(trajectory) -> Envelopes:
    """The :class:`Envelopes` of a trajectory, read block by block (``trajectory.blocks()``)."""
    series = Envelopes(len(trajectory), len(trajectory.columns), trajectory.columns.index("t"))
    for start, block in trajectory.blocks():
        series.add(start, block)
    return series


def draw_run_figures(trajectory, out_dir, title: str = "") -> list[Path]:
    """Draw the figures of a run's trajectory (:class:`~dosc_ros.core.recording.TrajectoryRows`:
    read block by block) as PNG files in ``out_dir`` (:func:`draw_envelope_figures`)."""
    return draw_envelope_figures(trajectory.columns, trajectory_envelopes(trajectory),
                                 out_dir, title)


def draw_envelope_figures(columns: list[str], series: Envelopes, out_dir,
                          title: str = "") -> list[Path]:
    """Draw the figures of one run as PNG files in ``out_dir``.

    Figures: y against y_d; x2 and x3 (all states beyond x1); z; mu; ||W_i||;
    each D_hat_i against its ground truth; the applied torque u with the
    command v. Each series is drawn from ``series`` (every sample of a run up to
    :data:`MAX_PLOTTED_SAMPLES`, else its envelope). Returns the paths written.
    """
    plt = _pyplot()
    out_dir = Path(out_dir)
    index = {name: j for j, name in enumerate(columns)}

    def points(name):
        return series.points(index[name])

    n = sum(1 for name in columns if name.startswith("x"))
    written = []

    def save(fig, name):
        fig.tight_layout()
        written.append(save_png(fig, out_dir / name, dpi=90))

    def panel(name, lines, ylabel):
        fig, ax = plt.subplots(figsize=(7, 3.2))
        for label, column, style in lines:
            ax.plot(*points(column), style, label=label, linewidth=1.0)
        ax.set_xlabel("t (s)")
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        if title:
            ax.set_title(title, fontsize=9)
        save(fig, name)

    panel("tracking.png", [("y = x1", "x1", "-"), ("y_d", "yd", "--")], "output")
    panel("tracking_error.png", [("e = y - y_d", "e", "-")], "error")
    panel("states.png", [(f"x{i}", f"x{i}", "-") for i in range(2, n + 1)], "states")
    panel("surfaces.png", [(f"z{i}", f"z{i}", "-") for i in range(1, n + 1)], "z")
    panel("auxiliary.png", [(f"mu{i}", f"mu{i}", "-") for i in range(1, n + 1)], "mu")
    panel("weights.png", [(f"|W{i}|", f"Wnorm{i}", "-") for i in range(1, n + 1)],
          "weight norms")
    fig, axes = plt.subplots(n, 1, figsize=(7, 2.2 * n), sharex=True)
    for i, ax in enumerate(np.atleast_1d(axes), start=1):
        ax.plot(*points(f"Dtrue{i}"), "-", label=f"D{i} (truth)", linewidth=1.0)
        ax.plot(*points(f"Dhat{i}"), "--", label=f"D_hat{i}", linewidth=1.0)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    np.atleast_1d(axes)[-1].set_xlabel("t (s)")
    save(fig, "disturbance_estimates.png")
    panel("control.png", [("u = D(v(t - tau))", "u", "-"), ("v", "v", ":")], "control")
    return written
