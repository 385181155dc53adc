"""What a study found, at a glance: shares tracked, error distributions, worst cases, maps.

Writes, next to the journal ``runs.jsonl``:

- ``results.parquet`` and ``results.csv``: one row per run, every grid
  coordinate, every perturbed value and every summary figure;
- ``study.md``: per method the share of runs tracked with its 95 % Wilson
  interval, the distribution of ``rms_error_last10s``, the share per grid
  point, and the worst cases, each with the params file that reproduces it
  (``worst/*.yaml``) and the ``dosc-ros simulate`` line;
- ``heatmap_<method>.png`` for a two-axis grid (share tracked per cell,
  annotated with the median error; one per value of the other axes of a
  larger grid), ``share_tracked.png`` for a one-axis
  numeric grid, and ``rms_distribution.png``.
"""

from __future__ import annotations

import itertools
import math
import os
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.stats import binomtest

from ..core.config import write_params_file
from ..safe_files import open_new_file
from ..plotting import save_png

from .criterion import BEYOND_ESCAPE, DIVERGED, NOT_TRACKED, TRACKED, verdict_legend
from .study import SUMMARY_FIELDS
from .study_design import Study, format_value

QUANTILES = (0.0, 0.5, 0.9, 1.0)


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def wilson_interval(successes: int, trials: int, confidence: float = 0.95) -> tuple:
    """The Wilson score interval of a binomial proportion (scipy's ``binomtest``)."""
    if trials == 0:
        return (math.nan, math.nan)
    ci = binomtest(successes, trials).proportion_ci(confidence_level=confidence,
                                                     method="wilson")
    return (float(ci.low), float(ci.high))


def results_frame(rows: list[dict]) -> pd.DataFrame:
    """The rows as a DataFrame (lists, e.g. a whole-array grid value, as text)."""
    frame = pd.DataFrame(rows)
    for column in frame.columns:
        if frame[column].map(lambda v: isinstance(v, list)).any():
            frame[column] = frame[column].map(format_value)
    return frame


def write_results(out_dir, frame: pd.DataFrame) -> list[Path]:
    """``results.parquet`` and ``results.csv`` (each written whole, then renamed)."""
    out_dir = Path(out_dir)
    written = []
    for name, writer in (("results.parquet", lambda p: frame.to_parquet(p, index=False)),
                         ("results.csv", lambda p: frame.to_csv(p, index=False))):
        path = out_dir / name
        tmp = out_dir / f".{name}.tmp"
        with open_new_file(tmp, binary=True) as stream:   # never through a planted symlink
            writer(stream)
        os.replace(tmp, path)
        written.append(path)
    return written


def method_summary(frame: pd.DataFrame) -> list[dict]:
    """Per method: runs, verdict counts, share tracked with its Wilson interval, rms quantiles."""
    out = []
    for method, group in frame.groupby("method", sort=False):
        tracked = int((group["verdict"] == TRACKED).sum())
        low, high = wilson_interval(tracked, len(group))
        finished = group.loc[group["finished"].astype(bool), "rms_error_last10s"].dropna()
        quantiles = ({q: float(finished.quantile(q)) for q in QUANTILES} if len(finished)
                     else {q: None for q in QUANTILES})
        out.append({"method": method, "runs": len(group), "tracked": tracked,
                    "share": tracked / len(group), "ci_low": low, "ci_high": high,
                    "not_tracked": int((group["verdict"] == NOT_TRACKED).sum()),
                    "diverged": int((group["verdict"] == DIVERGED).sum()),
                    "beyond_escape": int((group["verdict"] == BEYOND_ESCAPE).sum()),
                    "finished": len(finished), "rms_quantiles": quantiles})
    return out


_RANK = {DIVERGED: 0, NOT_TRACKED: 1, TRACKED: 2, BEYOND_ESCAPE: 3}


def worst_runs(frame: pd.DataFrame, method: str, count: int) -> pd.DataFrame:
    """A method's ``count`` worst runs: diverged (earliest first), then the largest errors.

    Runs *beyond escape* (no controller could keep them) come last.
    """
    group = frame[frame["method"] == method].copy()
    group["_rank"] = group["verdict"].map(_RANK)
    group["_time"] = group["diverged_at"].fillna(math.inf)
    group["_error"] = -group["rms_error_last10s"].fillna(-math.inf)
    return group.sort_values(["_rank", "_time", "_error"], kind="stable").head(count)


def run_figure(row) -> str:
    """``rms 0.0123 tracked`` or ``diverged at 1.85 s``."""
    if not row["finished"]:
        text = f"diverged at {row['diverged_at']:.4g} s"
        return text if row["verdict"] == DIVERGED else f"{row['verdict']} ({text})"
    rms = row["rms_error_last10s"]
    figure = "rms n/a" if rms is None or not math.isfinite(rms) else f"rms {rms:.4g}"
    return f"{figure} {row['verdict']}"


def _fmt(value) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:.3g}"


def summary_lines(study: Study, frame: pd.DataFrame) -> list[str]:
    lines = ["| method | runs | tracked | share tracked [95 % Wilson] | not tracked | diverged "
             "| beyond escape | rms_error_last10s of finished runs: min / median / p90 / max |",
             "|---|---|---|---|---|---|---|---|"]
    for s in method_summary(frame):
        q = s["rms_quantiles"]
        lines.append(f"| {s['method']} | {s['runs']} | {s['tracked']} | {s['share']:.2f} "
                     f"[{s['ci_low']:.2f}, {s['ci_high']:.2f}] | {s['not_tracked']} | "
                     f"{s['diverged']} | {s['beyond_escape']} | "
                     + " / ".join(_fmt(q[k]) for k in QUANTILES) + f" ({s['finished']} runs) |")
    return lines


def grid_lines(study: Study, frame: pd.DataFrame) -> list[str]:
    """Per grid point and method: ``tracked/runs`` and the median error of finished runs."""
    if not study.axes:
        return []
    labels = [axis.label for axis in study.axes]
    lines = ["| " + " | ".join(labels) + " | " + " | ".join(study.methods) + " |",
             "|" + "---|" * (len(labels) + len(study.methods))]
    for point, group in frame.groupby(labels, sort=False):
        point = point if isinstance(point, tuple) else (point,)
        cells = []
        for method in study.methods:
            runs = group[group["method"] == method]
            tracked = int((runs["verdict"] == TRACKED).sum())
            finished = runs.loc[runs["finished"].astype(bool), "rms_error_last10s"].dropna()
            median = f", median rms {finished.median():.3g}" if len(finished) else ""
            cells.append(f"{tracked}/{len(runs)}{median}")
        lines.append("| " + " | ".join(map(format_value, point)) + " | " + " | ".join(cells)
                     + " |")
    return lines


def write_worst_cases(study: Study, frame: pd.DataFrame, out_dir, runs_by_key) -> list[str]:
    """The worst runs of each method, each with its params file and command line."""
    out_dir = Path(out_dir)
    if study.worst == 0:
        return []
    folder = out_dir / "worst"
    folder.mkdir(exist_ok=True)
    lines = []
    perturbed = [c for c in frame.columns if c not in identity_columns(study)]
    for method in study.methods:
        lines.append(f"**{method}**, the {study.worst} worst runs:")
        lines.append("")
        for rank, (_, row) in enumerate(worst_runs(frame, method, study.worst).iterrows(), 1):
            run = runs_by_key[row["key"]]
            path = folder / f"{method}-{rank}-{row['key']}.yaml"
            write_params_file(path, run.params,
                              comment=f"study {study.name!r}: {run.describe()}\n"
                                      f"measured: {run_figure(row)}\n"
                                      f"reproduce: dosc-ros simulate --config {path}")
            values = ", ".join(f"{c} = {format_value(row[c])}" for c in perturbed
                               if c in row and not _missing(row[c]))
            lines.append(f"{rank}. {run.describe()}: **{run_figure(row)}**"
                         + (f"; {values}" if values else ""))
            lines.append(f"   `dosc-ros simulate --config {path}`")
        lines.append("")
    return lines


def _missing(value) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


def identity_columns(study: Study) -> set:
    """The columns that are not perturbed values (identity, coordinates, figures)."""
    return ({"key", "method", "sample", "tau", "tau_constant", *SUMMARY_FIELDS}
            | {axis.label for axis in study.axes})


def draw_heatmaps(study: Study, frame: pd.DataFrame, out_dir) -> list[Path]:
    """Per method, share tracked per cell of the last two grid axes, with the median error.

    A grid of more than two axes gets one map per combination of the others
    (``heatmap_<method>_<value>...png``).
    """
    if len(study.axes) < 2:
        return []
    *facet_axes, row_axis, col_axis = study.axes
    paths = []
    for method in study.methods:
        group = frame[frame["method"] == method]
        for facet in itertools.product(*(axis.values for axis in facet_axes)):
            cells = group
            for axis, value in zip(facet_axes, facet):
                cells = cells[cells[axis.label].map(format_value) == format_value(value)]
            where = ", ".join(f"{axis.label} = {format_value(value)}"
                              for axis, value in zip(facet_axes, facet))
            suffix = "".join(f"_{format_value(value)}" for value in facet)
            paths.append(_draw_heatmap(study, method, cells, row_axis, col_axis, where,
                                       Path(out_dir) / f"heatmap_{method}{suffix}.png"))
    return paths


def _draw_heatmap(study, method, group, row_axis, col_axis, where, path) -> Path:
    plt = _pyplot()
    share = np.full((len(row_axis.values), len(col_axis.values)), np.nan)
    text = [["" for _ in col_axis.values] for _ in row_axis.values]
    for i, a in enumerate(row_axis.values):
        for j, b in enumerate(col_axis.values):
            cell = group[(group[row_axis.label].map(format_value) == format_value(a))
                         & (group[col_axis.label].map(format_value) == format_value(b))]
            if not len(cell):
                continue
            tracked = int((cell["verdict"] == TRACKED).sum())
            share[i, j] = tracked / len(cell)
            finished = cell.loc[cell["finished"].astype(bool), "rms_error_last10s"].dropna()
            median = f"\n{finished.median():.2g}" if len(finished) else "\ndiverged"
            text[i][j] = f"{tracked}/{len(cell)}{median}"
    fig, ax = plt.subplots(figsize=(max(5.0, 1.6 + 1.1 * len(col_axis.values)),
                                    max(3.2, 1.6 + 0.8 * len(row_axis.values))))
    image = ax.imshow(share, cmap="RdYlGn", vmin=0.0, vmax=1.0, aspect="auto", origin="lower")
    for i in range(share.shape[0]):
        for j in range(share.shape[1]):
            ax.text(j, i, text[i][j], ha="center", va="center", fontsize=8)
    ax.set_xticks(range(len(col_axis.values)), [format_value(v) for v in col_axis.values])
    ax.set_yticks(range(len(row_axis.values)), [format_value(v) for v in row_axis.values])
    ax.set_xlabel(col_axis.label)
    ax.set_ylabel(row_axis.label)
    ax.set_title(f"{study.name}: {method}{', ' + where if where else ''}\nshare tracked; each "
                 "cell: tracked/runs and\nthe median rms_error_last10s of its finished runs",
                 fontsize=8)
    fig.colorbar(image, ax=ax, label="share tracked")
    fig.tight_layout()
    return save_png(fig, path, dpi=110)


def draw_share_plot(study: Study, frame: pd.DataFrame, out_dir) -> Path | None:
    """For a one-axis numeric grid: share tracked against the axis, with Wilson intervals."""
    if len(study.axes) != 1 or not all(isinstance(v, float) for v in study.axes[0].values):
        return None
    plt = _pyplot()

    axis = study.axes[0]
    fig, ax = plt.subplots(figsize=(6.0, 3.6))
    for method in study.methods:
        shares, lows, highs = [], [], []
        for value in axis.values:
            cell = frame[(frame["method"] == method) & (frame[axis.label] == value)]
            tracked = int((cell["verdict"] == TRACKED).sum())
            low, high = wilson_interval(tracked, len(cell))
            share = tracked / len(cell) if len(cell) else math.nan
            shares.append(share)
            lows.append(share - low)
            highs.append(high - share)
        ax.errorbar(axis.values, shares, yerr=[lows, highs], marker="o", capsize=3,
                    label=method)
    ax.set_ylim(-0.05, 1.05)
    ax.set_xlabel(axis.label)
    ax.set_ylabel("share tracked (95 % Wilson)")
    ax.set_title(f"{study.name}: share of runs tracked", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(out_dir) / "share_tracked.png"
    return save_png(fig, path, dpi=110)


def draw_rms_distribution(study: Study, frame: pd.DataFrame, out_dir) -> Path | None:
    """Histogram (log scale) of ``rms_error_last10s`` of the finished runs, per method."""
    plt = _pyplot()

    finished = frame[frame["finished"].astype(bool) & (frame["rms_error_last10s"] > 0)]
    if not len(finished):
        return None
    values = finished["rms_error_last10s"]
    bins = np.logspace(math.log10(values.min()) - 0.05, math.log10(values.max()) + 0.05, 30)
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    for method in study.methods:
        data = finished.loc[finished["method"] == method, "rms_error_last10s"]
        if len(data):
            ax.hist(data, bins=bins, alpha=0.6,
                    label=f"{method} ({len(data)} finished of "
                          f"{int((frame['method'] == method).sum())})")
    ax.axvline(study.criterion.threshold, color="k", linestyle="--", linewidth=1,
               label=f"threshold {study.criterion.threshold:g}")
    ax.set_xscale("log")
    ax.set_xlabel("rms_error_last10s")
    ax.set_ylabel("runs")
    ax.set_title(f"{study.name}: tracking error of the finished runs", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = Path(out_dir) / "rms_distribution.png"
    return save_png(fig, path, dpi=110)


def write_report(study: Study, rows: list[dict], out_dir, counts: dict) -> tuple[str, list]:
    """All of the study's outputs; returns the report text and the files written."""
    out_dir = Path(out_dir)
    frame = results_frame(rows)
    written = write_results(out_dir, frame)
    runs_by_key = {run.key: run for run in study.runs()}
    lines = [f"# Study {study.name}", "", *[f"{line}  " for line in study.describe()], "",
             f"{counts['runs']} runs ({counts['reused']} taken from an earlier, interrupted "
             f"run of this study, {counts['ran']} run now).", "", "## Per method", "",
             *summary_lines(study, frame), ""]
    grid = grid_lines(study, frame)
    if grid:
        lines += ["## Per grid point (tracked/runs, median rms_error_last10s of the finished "
                  "runs)", "", *grid, ""]
    worst = write_worst_cases(study, frame, out_dir, runs_by_key)
    if worst:
        lines += ["## Worst cases (each reproduced exactly by its params file)", "", *worst]
    lines += ["Verdicts:", "", *[f"- {line}" for line in verdict_legend(study.criterion)], ""]
    text = "\n".join(lines)
    (out_dir / "study.md").write_text(text, encoding="utf-8")
    written.append(out_dir / "study.md")
    written += draw_heatmaps(study, frame, out_dir)
    for figure in (draw_share_plot(study, frame, out_dir),
                   draw_rms_distribution(study, frame, out_dir)):
        if figure is not None:
            written.append(figure)
    return text, written
