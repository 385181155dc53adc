"""The baselines of ``dosc-ros bench startup``: the plain numpy script runs ``simulate``'s
loop (issue 23 item 8)."""

from __future__ import annotations

import numpy as np
import pytest

from dosc_ros.benchmarks import plain_numpy_loop
from dosc_ros.core.config import example_config_path, load_suite_params
from dosc_ros.core.recording import read_csv, trajectory_columns
from dosc_ros.core.simulator import simulate

#: Each column's largest |plain - simulate| over the run, as a share of the column's largest
#: |value|. The two differ only in the order of rounding (W as an n x N array against the
#: core's span form, np.interp against the delay line's formula, np.sin against math.sin):
#: measured 8e-13 at most over 10 s of Example 1 at tau = 0.1 s.
RELATIVE_TOLERANCE = 1e-9


def simulate_rows(tau: float, duration: float) -> np.ndarray:
    params = load_suite_params(example_config_path(1), {
        "tau.offset": tau, "tau.amplitude": 0.0, "duration": duration})
    result = simulate(params)
    assert result.finished
    return result.trajectory.data


@pytest.mark.parametrize("duration", [pytest.param(10.0, marks=pytest.mark.slow), 1.0])
def test_the_plain_numpy_script_runs_the_loop_of_simulate(duration):
    tau = 0.1
    plain = plain_numpy_loop.simulate(tau, duration)
    core = simulate_rows(tau, duration)
    assert plain_numpy_loop.COLUMNS == trajectory_columns(3)
    assert plain.shape == core.shape == (round(duration / 0.001), len(plain_numpy_loop.COLUMNS))
    scale = np.abs(core).max(axis=0)
    worst = np.abs(plain - core).max(axis=0)
    assert np.all(worst <= RELATIVE_TOLERANCE * scale), {
        name: (w, s) for name, w, s in zip(plain_numpy_loop.COLUMNS, worst, scale)
        if w > RELATIVE_TOLERANCE * s}
    # Not a trivial agreement: the command spikes to thousands and the delay is in effect.
    assert scale[plain_numpy_loop.COLUMNS.index("v")] > 1000
    u = core[:, plain_numpy_loop.COLUMNS.index("u")]
    assert np.all(u[:100] == 0) and np.any(u[100:] != 0)


def test_the_plain_script_writes_its_trajectory_csv(tmp_path):
    path = tmp_path / "plain.csv"
    plain_numpy_loop.main([str(path), "0.1", "0.05"])
    header, rows = read_csv(path)
    assert header == trajectory_columns(3)
    np.testing.assert_array_equal(rows, plain_numpy_loop.simulate(0.1, 0.05))


def test_the_phases_of_a_simulate_process_cover_its_cpu(tmp_path):
    from dosc_ros.benchmarks.startup_bench import measure_phases, report_phases

    (phases,) = measure_phases(1, 0.1, 0.05, str(tmp_path), figures=True)
    total = phases.pop("total (process)")
    assert {"import matplotlib", "parameters' objects and the loop", "trajectory.csv",
            "figures: build (tight_layout)", "figures: draw and save PNG",
            "bag: write"} <= set(phases)
    assert all(value >= 0 for value in phases.values()), phases
    # The steps are parts of the process: together no more than its CPU (os.wait4), and
    # most of it (what is left is the exit).
    assert 0.8 * total <= sum(phases.values()) <= total * 1.01 + 0.01, (phases, total)
    lines = report_phases([{**phases, "total (process)": total}], "simulate")
    assert lines[0].startswith("where the CPU of simulate goes") and len(lines) == len(phases) + 1


def test_pycache_gives_the_children_a_bytecode_cache_of_their_own(tmp_path, monkeypatch):
    from dosc_ros.benchmarks.startup_bench import child_environment, measure_phases

    monkeypatch.setenv("PYTHONDONTWRITEBYTECODE", "1")
    assert child_environment(str(tmp_path))["PYTHONDONTWRITEBYTECODE"] == "1"
    env = child_environment(str(tmp_path), pycache=True)
    assert "PYTHONDONTWRITEBYTECODE" not in env
    assert env["PYTHONPYCACHEPREFIX"] == str(tmp_path / "pycache")
    measure_phases(1, 0.1, 0.02, str(tmp_path), figures=False, pycache=True)
    cached = {p.name for p in (tmp_path / "pycache").rglob("*.pyc")}
    assert any(name.startswith("simulator.") for name in cached), sorted(cached)[:5]


def test_the_figures_floor_makes_the_run_figures_and_says_what_they_leave(tmp_path):
    from dosc_ros.benchmarks.startup_bench import measure_figures_floor, report_figures_floor
    from dosc_ros.cli import main
    from dosc_ros.plotting import RUN_FIGURES

    run = tmp_path / "run"
    assert main(["simulate", "--example", "1", "--tau", "0.1", "--duration", "0.05",
                 "--no-figures", "--no-bag", "--out", str(run)]) == 0
    (floor,) = measure_figures_floor(1, 0.1, 0.05, str(tmp_path), str(run))
    assert floor["files"] == len(RUN_FIGURES)
    assert sorted(p.name for p in (tmp_path / "figures_floor").iterdir()) == sorted(RUN_FIGURES)
    assert floor["import matplotlib"] > 0 and floor["make and save the figures"] > 0

    def verdict(imported, figures, plain, no_figures):
        lines = report_figures_floor([{"import matplotlib": imported, "files": 8,
                                       "make and save the figures": figures}],
                                     plain, no_figures)
        assert f"= {(imported + figures) / plain:.2f} of the plain numpy script" in lines[0]
        return lines[1]
    assert "cannot be met with matplotlib" in verdict(0.3, 0.5, 2.0, 0.3)
    assert verdict(0.1, 0.1, 2.0, 0.3).endswith("within reach")
    assert verdict(0.15, 0.15, 2.0, 0.45).endswith("comes down by 0.10 of the plain script")
