"""``error_vs_tau.png``: each method's rms_error_last10s against the constant delay."""

from __future__ import annotations

from pathlib import Path

from ..plotting import save_png
from .criterion import TRACKED, TrackingCriterion
from .tables import method_label


def draw_error_vs_tau(path, outcomes, criterion: TrackingCriterion,
                      escape: float | None = None, title: str = "", unit: str = "-") -> Path:
    """Save :func:`error_vs_tau_figure` as a PNG at ``path``."""
    fig = error_vs_tau_figure(outcomes, criterion, escape, title, unit)
    return save_png(fig, Path(path), dpi=100)


def error_vs_tau_figure(outcomes, criterion: TrackingCriterion, escape: float | None = None,
                        title: str = "", unit: str = "-"):
    """One line per method over the constant-delay runs; failed runs drawn as crosses.

    Runs that did not finish have no last-10 s error: they are drawn as
    crosses on the top edge of the axes. The threshold is a dashed line and
    the open-loop escape time a dotted vertical line. ``unit``: the output y's
    (``-`` for none). Returns the matplotlib Figure.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    constant = [o for o in outcomes if o["tau_constant"]]
    methods = list(dict.fromkeys(o["method"] for o in constant))
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    finite = [o["rms_error_last10s"] for o in constant
              if o["finished"] and o["rms_error_last10s"] is not None
              and o["rms_error_last10s"] > 0]
    top = max([criterion.threshold * 10, *finite]) * 3
    for i, method in enumerate(methods):
        runs = sorted((o for o in constant if o["method"] == method), key=lambda o: o["tau"])
        color = f"C{i}"
        done = [o for o in runs if o["finished"] and o["rms_error_last10s"] is not None
                and o["rms_error_last10s"] > 0]
        ax.plot([o["tau"] for o in done], [o["rms_error_last10s"] for o in done], "o-",
                color=color, label=method_label(method))
        failed = [o for o in runs if not o["finished"]]
        ax.plot([o["tau"] for o in failed], [top / (1.25 ** i) for _ in failed], "x",
                color=color, markersize=9, mew=2,
                label=f"{method}: diverged" if failed else None)
        for o in runs:
            if o["finished"] and o["verdict"] != TRACKED:
                ax.annotate(o["verdict"], (o["tau"], o["rms_error_last10s"]), fontsize=7)
    ax.axhline(criterion.threshold, color="k", ls="--", lw=1,
               label=f"threshold {criterion.threshold:g}")
    if escape is not None:
        ax.axvline(escape, color="0.4", ls=":", lw=1.5,
                   label=f"open-loop escape time {escape:.2f} s")
    ax.set_yscale("log")
    ax.set_xlabel("constant input delay tau [s]")
    ax.set_ylabel(f"rms of e = y - y_d over the last 10 s [{unit}]")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return fig
