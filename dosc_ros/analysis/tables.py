"""Sweep tables: ``table.md``, ``table.csv`` (method x delay) and ``runs.csv`` (one run a row)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

from ..core.methods import METHODS
from ..core.recording import write_atomically
from .criterion import BEYOND_ESCAPE, DIVERGED, TrackingCriterion, verdict_legend
from .escape import describe_escape

#: The long-form columns of ``runs.csv``.
RUN_COLUMNS = ("example", "method", "oracle", "tau", "tau_constant", "tau_label", "dt",
               "duration", "verdict", "finished", "diverged_at", "rms_error_last10s",
               "max_abs_error_last10s", "rms_error", "diagnosis", "wall_s")


def method_label(name: str) -> str:
    """The method's name, marked when the method is an oracle (given the true plant)."""
    method = METHODS.get(name)
    return f"{name} (oracle, not an admissible controller)" if method and method.oracle else name


def column_label(outcome: dict) -> str:
    """``tau = 0.02 s`` for a constant delay, ``tau = <description>`` otherwise."""
    if outcome["tau_constant"]:
        return f"tau = {outcome['tau']:g} s"
    return f"tau = {outcome['tau_label']} (the example's own)"


def cell_text(outcome: dict) -> str:
    """The measured figure and the verdict of one run."""
    verdict = outcome["verdict"]
    if not outcome["finished"]:
        measured = f"diverged at {outcome['diverged_at']:.3g} s"
        return measured if verdict == DIVERGED else f"{verdict} ({measured})"
    rms = outcome["rms_error_last10s"]
    measured = "rms n/a" if rms is None or not math.isfinite(rms) else f"{rms:.3g}"
    return f"{measured} {verdict}" if verdict != BEYOND_ESCAPE else f"{verdict} ({measured})"


def grid(outcomes) -> tuple[list[str], list[str], dict]:
    """Methods (rows), column labels and ``{(method, column): outcome}``, in first-seen order."""
    methods, columns, cells = [], [], {}
    for outcome in outcomes:
        column = column_label(outcome)
        if outcome["method"] not in methods:
            methods.append(outcome["method"])
        if column not in columns:
            columns.append(column)
        cells[(outcome["method"], column)] = outcome
    return methods, columns, cells


def table_header_lines(example: int | str, criterion: TrackingCriterion,
                       escape: float | None, duration: float, dt: float,
                       bound: float = 1e3) -> list[str]:
    """What the table's numbers mean: the example (its number, or a label such as
    ``plant my_module:my_arm``), run length, criterion and escape time."""
    subject = example if isinstance(example, str) else f"Example {example}"
    return [f"{subject}: rms_error_last10s (or the divergence time) and the verdict "
            f"of each run; duration {duration:g} s, dt {dt * 1000:g} ms.",
            f"Criterion: {criterion.describe()}.",
            describe_escape(subject, escape, bound) + "."]


def markdown_table(outcomes) -> str:
    """The method x delay table in GitHub markdown."""
    methods, columns, cells = grid(outcomes)
    lines = ["| method | " + " | ".join(columns) + " |",
             "|---|" + "---|" * len(columns)]
    for method in methods:
        row = [cell_text(cells[(method, c)]) if (method, c) in cells else "not run"
               for c in columns]
        lines.append(f"| {method_label(method)} | " + " | ".join(row) + " |")
    return "\n".join(lines)


def write_table_md(path, outcomes, header_lines, criterion: TrackingCriterion) -> Path:
    """``table.md``: the header lines, the table and the verdict legend."""
    path = Path(path)
    legend = "\n".join(f"- {line}" for line in verdict_legend(criterion))
    text = ("\n\n".join(header_lines) + "\n\n" + markdown_table(outcomes) + "\n\nVerdicts:\n\n"
            + legend + "\n")
    write_atomically(path, lambda stream: stream.write(text))
    return path


def write_table_csv(path, outcomes) -> Path:
    """``table.csv``: one row per method, one column per delay, cells as in the markdown."""
    path = Path(path)
    methods, columns, cells = grid(outcomes)

    def write(stream):
        writer = csv.writer(stream)
        writer.writerow(["method", *columns])
        for method in methods:
            writer.writerow([method_label(method),
                             *(cell_text(cells[(method, c)]) if (method, c) in cells
                               else "not run" for c in columns)])
    write_atomically(path, write)
    return path


def write_runs_csv(path, outcomes) -> Path:
    """``runs.csv``: every run's fields, one run a row (for scripts)."""
    path = Path(path)

    def write(stream):
        writer = csv.DictWriter(stream, fieldnames=RUN_COLUMNS, extrasaction="ignore")
        writer.writeheader()
        for outcome in outcomes:
            method = METHODS.get(outcome["method"])
            row = {**outcome, "oracle": bool(method and method.oracle)}
            writer.writerow({k: ("" if row.get(k) is None else row.get(k))
                             for k in RUN_COLUMNS})
    write_atomically(path, write)
    return path
