"""The figures of a run, read through matplotlib's API (issue 25, item 5).

Each figure of a short run is built (``run_figures``: the Figures, not the PNGs) and its
axes checked: a unit on every axis label, tau in s in the title, one axis per state (of
any order n), the control plot on a symlog scale with the dead-zone band and t = tau
marked, the divergence marked on every time axis of a run that diverged, and the
disturbance truth drawn where it exists and said absent where it does not (CONTRACT B).
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from dosc_ros.commands.outputs import run_title
from dosc_ros.core.config import example_config_path, load_suite_params
from dosc_ros.core.simulator import simulate
from dosc_ros.plotting import (RUN_FIGURES, Envelopes, FigureContext, build_run_figures,
                               run_figures)

UNIT = re.compile(r"\[[^\]]+\]")


@pytest.fixture(autouse=True)
def close_figures():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    try:
        yield
    finally:
        plt.close("all")


def short_run(example: int, duration: float = 0.5):
    params = load_suite_params(example_config_path(example),
                               {"tau.offset": 0.1, "tau.amplitude": 0.0,
                                "duration": duration})
    result = simulate(params)
    summary = {"example": example, "method": params["method"], "tau": 0.1,
               "plant": params["plant"], "diverged_at": result.diverged_at}
    return result.trajectory, summary, params


def legend_labels(ax) -> list[str]:
    return ax.get_legend_handles_labels()[1]


def check_units_and_title(figures, tau_text="tau = 0.1 s"):
    for name, fig in figures.items():
        axes = fig.get_axes()
        assert axes, name
        assert axes[-1].get_xlabel() == "t [s]", name
        for ax in axes:
            assert UNIT.search(ax.get_ylabel()), (name, ax.get_ylabel())
        assert tau_text in axes[0].get_title(), (name, axes[0].get_title())


@pytest.mark.parametrize("example, units", [(1, ("-", "-", "-", "-")),
                                            (2, ("rad", "rad/s", "A", "V"))])
def test_every_figure_of_a_run_has_units_a_title_and_its_marks(example, units):
    trajectory, summary, params = short_run(example)
    figures = run_figures(trajectory, run_title(summary), summary, params)
    assert list(figures) == list(RUN_FIGURES)
    check_units_and_title(figures)

    states = figures["states.png"].get_axes()
    assert [ax.get_ylabel() for ax in states] == [f"x{i} [{u}]"
                                                  for i, u in enumerate(units[:3], 1)]
    assert figures["tracking.png"].get_axes()[0].get_ylabel() == f"y, y_d [{units[0]}]"

    estimates = figures["disturbance_estimates.png"].get_axes()
    assert len(estimates) == 3
    for i, ax in enumerate(estimates, start=1):
        assert legend_labels(ax)[:2] == [f"D{i} (truth)", f"D_hat{i} (estimate)"]
    assert "against the truth" in estimates[0].get_title()

    (control,) = figures["control.png"].get_axes()
    assert control.get_yscale() == "symlog"
    assert control.get_ylabel() == f"u, v [{units[3]}] (symlog)"
    labels = legend_labels(control)
    b_l, b_r = params["deadzone.b_l"], params["deadzone.b_r"]
    assert f"dead-zone band {b_l:g} < v < {b_r:g} (u = 0)" in labels
    assert any(label.startswith("t = tau = 0.1 s") for label in labels)
    tau_lines = [line for line in control.get_lines() if line.get_label().startswith("t = tau")]
    assert list(tau_lines[0].get_xdata()) == [0.1, 0.1]
    assert control.yaxis.get_transform().linthresh == max(abs(b_l), abs(b_r))


def synthetic(n: int, samples: int = 400, truth: str = "values"):
    """Columns of an order-n run (``truth``: values, nan or absent) and their envelopes."""
    columns = ["t", *(f"x{i}" for i in range(1, n + 1)), "yd", "e", "v", "u",
               *(f"{p}{i}" for p in ("mu", "z", "Dhat") for i in range(1, n + 1)),
               *((f"Dtrue{i}" for i in range(1, n + 1)) if truth != "absent" else ()),
               *(f"Wnorm{i}" for i in range(1, n + 1))]
    rows = np.random.default_rng(0).normal(size=(samples, len(columns)))
    rows[:, 0] = np.arange(samples) * 0.01
    if truth == "nan":
        for i in range(1, n + 1):
            rows[:, columns.index(f"Dtrue{i}")] = np.nan
    series = Envelopes(samples, len(columns), 0)
    series.add(0, rows)
    return columns, series


@pytest.mark.parametrize("truth", ["nan", "absent"])
@pytest.mark.parametrize("n", [2, 5])
def test_any_order_and_an_absent_truth(n, truth):
    columns, series = synthetic(n, truth=truth)
    reason = "an external plant: its f and d are unknown"
    context = FigureContext(plant="external", tau=0.5, deadzone=None, diverged_at=None,
                            truth_reason=reason if truth == "nan" else None)
    figures = build_run_figures(columns, series, "plant external, paper, tau = 0.5 s", context)
    check_units_and_title(figures, "tau = 0.5 s")
    assert len(figures["states.png"].get_axes()) == n
    estimates = figures["disturbance_estimates.png"].get_axes()
    assert len(estimates) == n
    for i, ax in enumerate(estimates, start=1):
        assert legend_labels(ax) == [f"D_hat{i} (estimate)"]   # no truth line
        assert f"no ground truth for D{i}: " in ax.get_title()
        if truth == "nan":
            assert reason in ax.get_title()
    assert "(no ground truth)" in estimates[0].get_title()
    (control,) = figures["control.png"].get_axes()
    assert control.get_yscale() == "symlog"
    assert not any("dead-zone" in label for label in legend_labels(control))


def test_a_divergence_is_marked_on_every_time_axis():
    columns, series = synthetic(3)
    context = FigureContext(plant="example1", tau=0.1, deadzone=(-2.0, 2.0),
                            diverged_at=2.5, truth_reason=None)
    figures = build_run_figures(columns, series, "example 1, paper, tau = 0.1 s", context)
    for name, fig in figures.items():
        for ax in fig.get_axes():
            marks = [line for line in ax.get_lines()
                     if line.get_label() == "diverged at t = 2.5 s"]
            assert len(marks) == 1 and list(marks[0].get_xdata()) == [2.5, 2.5], name


def test_a_run_that_diverged_says_so_from_its_summary():
    context = FigureContext.of_run({"diverged_at": 0.924, "tau": 0.1, "plant": "example2",
                                    "truth": {"available": False, "reason": "MuJoCo model"}},
                                   {"deadzone.b_l": -1.5, "deadzone.b_r": 2.5})
    assert context.diverged_at == 0.924 and context.tau == 0.1
    assert context.deadzone == (-1.5, 2.5) and context.truth_reason == "MuJoCo model"
    assert context.tau_amplitude == 0.0
    assert FigureContext.of_run({}, {"tau.offset": 1.0, "tau.amplitude": 0.5}).tau_amplitude \
        == 0.5
    assert context.state_units(4) == ["rad", "rad/s", "A", "-"] and context.input_unit == "V"
    assert run_title({"example": 1, "method": "paper", "tau": 0.1}) \
        == "example 1, paper, tau = 0.1 s"


def test_the_sweeps_figure_has_units_and_tau_in_s():
    from dosc_ros.analysis.criterion import TRACKED, TrackingCriterion
    from dosc_ros.analysis.figures import error_vs_tau_figure

    outcomes = [{"method": "paper", "tau": tau, "tau_constant": True, "finished": done,
                 "rms_error_last10s": error, "verdict": TRACKED if done else "diverged"}
                for tau, done, error in ((0.1, True, 0.01), (0.5, True, 0.02),
                                         (1.0, False, None))]
    fig = error_vs_tau_figure(outcomes, TrackingCriterion(), escape=1.2,
                              title="Example 2: tracking error against the delay tau [s]",
                              unit="rad")
    (ax,) = fig.get_axes()
    assert ax.get_xlabel() == "constant input delay tau [s]"
    assert ax.get_ylabel() == "rms of e = y - y_d over the last 10 s [rad]"
    assert "tau [s]" in ax.get_title() and ax.get_yscale() == "log"
