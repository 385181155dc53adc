"""The paper's figures of one run, drawn from its trajectory's columns block by block."""

from __future__ import annotations

import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .safe_files import open_new_file


def _matplotlib():
    import matplotlib
    matplotlib.use("Agg")
    # Draw a long path in pieces: without it Agg refuses paths of millions of points
    # ("Exceeded cell block limit"), measured on a 1.8 million-sample series.
    matplotlib.rcParams["agg.path.chunksize"] = 10000
    return matplotlib


def new_figure(figsize: tuple, dpi: int):
    """A ``Figure`` on an Agg canvas, outside pyplot: the figure ``plt.figure`` makes with
    the Agg backend, without importing pyplot (its GUI helpers) or registering a manager
    (nothing to close: the garbage collector frees the figure once nothing refers to it)."""
    _matplotlib()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=figsize, dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def _close(fig) -> None:
    """Close ``fig`` in pyplot if pyplot made it (a figure of :func:`new_figure` has no
    manager to close; pyplot is not imported for it)."""
    plt = sys.modules.get("matplotlib.pyplot")
    if plt is not None:
        plt.close(fig)


def save_png(fig, path, dpi: int) -> Path:
    """Draw ``fig`` into ``<path>.tmp``, rename it to ``path`` when whole, close ``fig``.

    A full disk or an interrupt leaves no half-written PNG under the final name.
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    _drop_spent_layout(fig)
    try:
        with open_new_file(tmp, binary=True) as stream:
            fig.savefig(stream, dpi=dpi, format="png")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    finally:
        _close(fig)
    return path


def _drop_spent_layout(fig) -> None:
    """Forget the placeholder ``fig.tight_layout()`` leaves as the figure's layout engine.

    It does nothing when the figure is drawn, but ``savefig`` sees a layout engine and
    walks every artist once more before drawing (a layout pass for an engine that has none
    to do): a third of the cost of saving a run's figure. The pixels are the same.
    """
    from matplotlib.layout_engine import PlaceHolderLayoutEngine
    if type(fig.get_layout_engine()) is PlaceHolderLayoutEngine:
        fig.set_layout_engine(None)   # none (or the rcParams' figure.autolayout choice)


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


#: Dots per inch of a run's PNG files. The figures are made at it, so that the text laid out
#: by ``tight_layout`` is the text drawn (matplotlib caches text metrics per dpi): made at
#: another dpi, every label is measured twice and the symlog axis' labels parsed twice.
RUN_FIGURE_DPI = 90
#: The PNG files :func:`draw_run_figures` writes (in this order).
RUN_FIGURES = ("tracking.png", "tracking_error.png", "states.png", "surfaces.png",
               "auxiliary.png", "weights.png", "disturbance_estimates.png", "control.png")


def trajectory_envelopes(trajectory) -> Envelopes:
    """The :class:`Envelopes` of a trajectory, read block by block (``trajectory.blocks()``)."""
    series = Envelopes(len(trajectory), len(trajectory.columns), trajectory.columns.index("t"))
    for start, block in trajectory.blocks():
        series.add(start, block)
    return series


def draw_run_figures(trajectory, out_dir, title: str = "", summary: dict | None = None,
                     params: dict | None = None) -> list[Path]:
    """Draw the figures of a run's trajectory (:class:`~dosc_ros.core.recording.TrajectoryRows`:
    read block by block) as PNG files in ``out_dir`` (:func:`draw_envelope_figures`)."""
    return draw_envelope_figures(trajectory.columns, trajectory_envelopes(trajectory),
                                 out_dir, title, FigureContext.of_run(summary, params))


def run_figures(trajectory, title: str = "", summary: dict | None = None,
                params: dict | None = None) -> dict:
    """File name -> matplotlib ``Figure`` of a run (not saved; outside pyplot)."""
    return build_run_figures(trajectory.columns, trajectory_envelopes(trajectory), title,
                             FigureContext.of_run(summary, params))


def draw_envelope_figures(columns: list[str], series: Envelopes, out_dir,
                          title: str = "", context: FigureContext | None = None) -> list[Path]:
    """Draw the figures of one run (:func:`build_run_figures`) as PNG files in ``out_dir``;
    returns the paths written."""
    out_dir = Path(out_dir)
    figures = build_run_figures(columns, series, title, context)
    written = []
    try:
        for name in RUN_FIGURES:
            figure = figures.pop(name)
            written.append(save_png(figure, out_dir / name, dpi=RUN_FIGURE_DPI))
    finally:
        for figure in figures.values():
            _close(figure)
    return written


def build_run_figures(columns: list[str], series: Envelopes, title: str = "",
                      context: FigureContext | None = None) -> dict:
    """File name -> ``Figure`` of one run, in :data:`RUN_FIGURES` order.

    Figures: y against y_d; every state x_1..x_n (one axis each); z; mu; ||W_i||; each
    D_hat_i against its ground truth where the record has it (CONTRACT B: a truth column
    absent or all NaN draws no line, and the axis title says why); the applied torque u
    with the command v on a symlog scale (linear within the dead-zone's reach, so the
    steady state shows below the start-up spike), the dead-zone band and the delay
    marked. Every axis has its unit; a run that diverged has the time marked on each.
    Each series is drawn from ``series`` (every sample of a run up to
    :data:`MAX_PLOTTED_SAMPLES`, else its envelope).
    """
    context = context or FigureContext()
    index = {name: j for j, name in enumerate(columns)}

    def points(name):
        return series.points(index[name])

    n = sum(1 for name in columns if re.fullmatch(r"x\d+", name))
    units = context.state_units(n)
    figures = {}

    def finish(fig, axes, name, heading=""):
        axes = list(np.atleast_1d(axes))
        for ax in axes:
            ax.grid(True, alpha=0.3)
            context.mark_divergence(ax)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(loc="best", fontsize=7)
        axes[-1].set_xlabel(TIME_LABEL)
        text = "; ".join(part for part in (title, heading) if part)
        if text:
            axes[0].set_title(text, fontsize=9)
        fig.tight_layout()
        figures[name] = fig

    def panel(name, lines, ylabel, heading=""):
        fig = new_figure((7, 3.2), RUN_FIGURE_DPI)
        ax = fig.subplots()
        for label, column, style in lines:
            ax.plot(*points(column), style, label=label, linewidth=1.0)
        ax.set_ylabel(ylabel)
        finish(fig, ax, name, heading)

    def per_state(symbol):
        return f"{symbol}_i [{' | '.join(units)}]" if len(set(units)) > 1 \
            else f"{symbol}_i [{units[0]}]"

    panel("tracking.png", [("y = x1", "x1", "-"), ("y_d", "yd", "--")],
          f"y, y_d [{units[0]}]", "output and reference")
    panel("tracking_error.png", [("e = y - y_d", "e", "-")], f"e [{units[0]}]",
          "tracking error")
    fig = new_figure((7, 1.9 * n + 0.6), RUN_FIGURE_DPI)
    axes = fig.subplots(n, 1, sharex=True)
    for i, ax in enumerate(np.atleast_1d(axes), start=1):
        ax.plot(*points(f"x{i}"), "-", label=f"x{i}", linewidth=1.0)
        ax.set_ylabel(f"x{i} [{units[i - 1]}]")
    finish(fig, axes, "states.png", "states")
    panel("surfaces.png", [(f"z{i} [{units[i - 1]}]", f"z{i}", "-") for i in range(1, n + 1)],
          per_state("z"), "surface errors")
    panel("auxiliary.png", [(f"mu{i} [{units[i - 1]}]", f"mu{i}", "-")
                            for i in range(1, n + 1)], per_state("mu"), "auxiliary system")
    panel("weights.png", [(f"|W{i}| [{rate(units[i - 1])}]", f"Wnorm{i}", "-")
                          for i in range(1, n + 1)],
          f"||W_i|| [{' | '.join(rate(u) for u in units)}]" if len(set(units)) > 1
          else f"||W_i|| [{rate(units[0])}]", "RBF weight norms")
    fig = new_figure((7, 2.2 * n + 0.8), RUN_FIGURE_DPI)
    axes = fig.subplots(n, 1, sharex=True)
    missing = {}   # axis number -> why it has no truth line
    for i, ax in enumerate(np.atleast_1d(axes), start=1):
        t_truth, y_truth = points(f"Dtrue{i}") if f"Dtrue{i}" in index else (None, None)
        if y_truth is not None and np.isfinite(y_truth).any():
            ax.plot(t_truth, y_truth, "-", label=f"D{i} (truth)", linewidth=1.0)
        else:
            missing[i] = f"no ground truth for D{i}: {context.truth_reason_or_default}"
        ax.plot(*points(f"Dhat{i}"), "--", label=f"D_hat{i} (estimate)", linewidth=1.0)
        ax.set_ylabel(f"D{i} [{rate(units[i - 1])}]")
    heading = "disturbance estimates D_hat_i" + (
        " against the truth" if len(missing) < n else " (no ground truth)")
    finish(fig, axes, "disturbance_estimates.png", heading)
    for i, ax in enumerate(np.atleast_1d(axes), start=1):
        if i in missing:
            ax.set_title("\n".join(filter(None, [ax.get_title(), missing[i]])), fontsize=8)
    if missing:            # the titles grew: lay the figure out again
        fig.tight_layout()
    figures["control.png"] = control_figure(points, title, context)
    return {name: figures[name] for name in RUN_FIGURES}


def control_figure(points, title: str, context: FigureContext):
    """u and v on a symlog axis, the dead-zone band (v inside: u = 0) and t = tau marked."""
    fig = new_figure((7, 3.6), RUN_FIGURE_DPI)
    ax = fig.subplots()
    t_u, u = points("u")
    t_v, v = points("v")
    ax.plot(t_u, u, "-", label="u = D(v(t - tau))", linewidth=1.0)
    ax.plot(t_v, v, ":", label="v (command)", linewidth=1.0)
    linear = context.linear_reach(v)
    ax.set_yscale("symlog", linthresh=linear)
    if context.deadzone is not None:
        low, high = context.deadzone
        ax.axhspan(low, high, color="0.5", alpha=0.15,
                   label=f"dead-zone band {low:g} < v < {high:g} (u = 0)")
    if context.tau is not None and context.tau_amplitude:
        ax.axvline(context.tau, color="C2", ls="-.", lw=1.0,
                   label=f"t = tau.offset = {context.tau:g} s (the delay varies by "
                         f"+-{context.tau_amplitude:g} s)")
    elif context.tau is not None:
        ax.axvline(context.tau, color="C2", ls="-.", lw=1.0,
                   label=f"t = tau = {context.tau:g} s (first command applied)")
    ax.set_ylabel(f"u, v [{context.input_unit}] (symlog)")
    ax.set_xlabel(TIME_LABEL)
    ax.grid(True, which="both", alpha=0.3)
    context.mark_divergence(ax)
    ax.legend(loc="best", fontsize=7)
    heading = f"control (linear within +-{linear:g}, logarithmic beyond)"
    ax.set_title("; ".join(part for part in (title, heading) if part), fontsize=9)
    fig.tight_layout()
    return fig


TIME_LABEL = "t [s]"
#: The unit of a state or input without a physical one (the paper's numerical Example 1).
NO_UNIT = "-"
#: Each plant's state units (x_1..x_n) and input unit, for the figures' axes.
PLANT_UNITS = {"example2": (("rad", "rad/s", "A"), "V")}


def output_unit(plant: str | None) -> str:
    """The unit of plant ``plant``'s output y = x1 (``-`` for none)."""
    return PLANT_UNITS.get(plant, ((NO_UNIT,), NO_UNIT))[0][0]


def rate(unit: str) -> str:
    """The unit of the time derivative of ``unit``: ``rad`` -> ``rad/s`` -> ``rad/s²``,
    ``-`` -> ``1/s``."""
    return "1/s" if unit == NO_UNIT else f"{unit}²" if unit.endswith("/s") else f"{unit}/s"


@dataclass
class FigureContext:
    """What the figures of a run take besides its columns.

    Attributes
    ----------
    plant : str or None
        The plant's name (its units, :data:`PLANT_UNITS`).
    tau : float or None
        The delay (its offset, s), marked on the control plot.
    tau_amplitude : float
        The amplitude of a time-varying delay's sinusoid (s; 0: a constant delay).
    deadzone : (float, float) or None
        ``(b_l, b_r)``: where the command gives no torque.
    diverged_at : float or None
        Time (s) the run diverged, marked on every time axis.
    truth_reason : str or None
        Why the disturbance truth is absent (None: it is recorded).
    """

    plant: str | None = None
    tau: float | None = None
    tau_amplitude: float = 0.0
    deadzone: tuple | None = None
    diverged_at: float | None = None
    truth_reason: str | None = None

    @classmethod
    def of_run(cls, summary: dict | None, params: dict | None) -> FigureContext:
        """The context of a run from its ``summary.json`` and (optionally) parameters."""
        summary, params = summary or {}, params or {}
        truth = summary.get("truth")
        reason = None
        if isinstance(truth, dict) and truth.get("available") is False:
            reason = truth.get("reason") or "not recorded"
        tau = params.get("tau.offset", summary.get("tau"))
        deadzone = ((float(params["deadzone.b_l"]), float(params["deadzone.b_r"]))
                    if "deadzone.b_l" in params and "deadzone.b_r" in params else None)
        diverged = summary.get("diverged_at")
        return cls(plant=params.get("plant", summary.get("plant")),
                   tau=float(tau) if isinstance(tau, (int, float)) else None,
                   tau_amplitude=abs(float(params.get("tau.amplitude", 0.0))),
                   deadzone=deadzone,
                   diverged_at=float(diverged) if isinstance(diverged, (int, float)) else None,
                   truth_reason=reason)

    def state_units(self, n: int) -> list[str]:
        states = PLANT_UNITS.get(self.plant, ((), NO_UNIT))[0]
        return [states[i] if i < len(states) else NO_UNIT for i in range(n)]

    @property
    def input_unit(self) -> str:
        return PLANT_UNITS.get(self.plant, ((), NO_UNIT))[1]

    @property
    def truth_reason_or_default(self) -> str:
        return self.truth_reason or "not in the record"

    def linear_reach(self, v: np.ndarray) -> float:
        """The symlog axis' linear range: the dead-zone's reach, else the command's typical
        size over the second half of the run (1 if it is zero)."""
        if self.deadzone is not None:
            return max(abs(self.deadzone[0]), abs(self.deadzone[1]))
        tail = np.abs(v[len(v) // 2:])
        tail = tail[np.isfinite(tail)]
        typical = float(np.median(tail)) if tail.size else 0.0
        return typical if typical > 0 else 1.0

    def mark_divergence(self, ax) -> None:
        if self.diverged_at is not None:
            ax.axvline(self.diverged_at, color="red", ls="--", lw=1.2,
                       label=f"diverged at t = {self.diverged_at:g} s")
