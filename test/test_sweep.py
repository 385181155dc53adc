"""The sweep: verdicts, parallel runs, the table files and the figure, on tiny grids.

Runs are 1-3 s long so the file takes seconds; the project's Table 1 comes from
30 s runs (docs/claims.md). Assertions check that each verdict follows from its
run's numbers and the criterion, and physical facts that hold whatever the
controller: at a constant delay beyond the open-loop escape time a run diverges
at that escape time, before any command arrives.
"""

import csv
from pathlib import Path

import pytest

from dosc_ros.analysis.criterion import (BEYOND_ESCAPE, DIVERGED, NOT_TRACKED, TRACKED,
                                         TrackingCriterion)
from dosc_ros.analysis.escape import escape_time_of_config
from dosc_ros.analysis.runs import RunSpec, config_for_example, run_many, run_one
from dosc_ros.analysis.tables import method_label
from dosc_ros.cli import main as cli_main
from dosc_ros.core.config import load_suite_params
from dosc_ros.core import methods as methods_module
from dosc_ros.core.methods import METHODS, Method


def outcome(finished=True, rms=0.01, tau=0.1, constant=True):
    return {"finished": finished, "rms_error_last10s": rms, "tau": tau,
            "tau_constant": constant, "diverged_at": None if finished else 1.0}


def test_verdicts_follow_the_criterion_and_the_escape_time():
    criterion = TrackingCriterion(0.05)
    assert criterion.verdict(outcome(rms=0.05)) == TRACKED       # the threshold is inclusive
    assert criterion.verdict(outcome(rms=0.0501)) == NOT_TRACKED
    assert criterion.verdict(outcome(finished=False)) == DIVERGED
    assert criterion.verdict(outcome(finished=False, tau=3.0), escape_time=2.3) == BEYOND_ESCAPE
    assert criterion.verdict(outcome(finished=False, tau=2.3), escape_time=2.3) == BEYOND_ESCAPE
    assert criterion.verdict(outcome(finished=False, tau=2.2), escape_time=2.3) == DIVERGED
    # A time-varying delay is never marked by the constant-delay escape argument.
    assert criterion.verdict(outcome(finished=False, tau=3.0, constant=False),
                             escape_time=2.3) == DIVERGED
    assert TrackingCriterion(0.001).verdict(outcome(rms=0.01)) == NOT_TRACKED
    assert "rms_error_last10s <= 0.05" in criterion.describe()
    with pytest.raises(ValueError):
        TrackingCriterion(0.0)


@pytest.mark.slow
def test_parallel_runs_give_the_numbers_of_serial_runs():
    # The pool must not change a run (each is deterministic) nor the order of the outcomes.
    params = load_suite_params(config_for_example(2))
    specs = [RunSpec(2, params, "paper", tau, 1.0, 0.001) for tau in (0.02, 0.5)]
    pooled = run_many(specs, jobs=2)
    serial = [run_one(spec) for spec in specs]
    for a, b in zip(pooled, serial):
        a.pop("wall_s"), b.pop("wall_s")
        assert a == b
    assert [o["tau"] for o in pooled] == [0.02, 0.5]


def test_a_run_needs_no_file_once_its_spec_is_made(tmp_path):
    # A spec carries its parameters, not a path: a remote worker need not have the config.
    config = tmp_path / "example2.yaml"
    config.write_text(Path(config_for_example(2)).read_text())
    spec = RunSpec(2, load_suite_params(str(config)), "paper", 0.02, 0.5, 0.001)
    config.unlink()
    moved = run_one(spec)
    here = run_one(RunSpec(2, load_suite_params(config_for_example(2)), "paper", 0.02, 0.5,
                           0.001))
    moved.pop("wall_s"), here.pop("wall_s")
    assert moved == here and moved["finished"]


@pytest.mark.slow
def test_sweep_command_writes_the_table_files(tmp_path, capsys):
    out = tmp_path / "sweep"
    code = cli_main(["sweep", "--example", "1", "--taus", "0.02,3.0", "--duration", "3",
                     "--jobs", "2", "--out", str(out)])
    assert code == 0
    printed = capsys.readouterr().out
    escape = escape_time_of_config(config_for_example(1))
    assert f"open-loop escape time {escape:.3f} s" in printed
    assert "Criterion: tracked = the run finished without divergence and " \
           "rms_error_last10s <= 0.05" in printed

    with open(out / "runs.csv", newline="") as stream:
        runs = list(csv.DictReader(stream))
    assert [(r["method"], float(r["tau"])) for r in runs] == [
        (m, tau) for m in ("paper", "no-compensation", "no-observer") for tau in (0.02, 3.0)]
    for run in runs:
        finished = run["finished"] == "True"
        tracks = finished and float(run["rms_error_last10s"]) <= 0.05
        assert (run["verdict"] == TRACKED) == tracks
        if float(run["tau"]) == 3.0:
            # No command arrives before t = 3 s: every method sees the open-loop escape,
            # which the 1 ms RK4 loop finds within a few samples of scipy's adaptive time.
            assert run["verdict"] == BEYOND_ESCAPE
            assert float(run["diverged_at"]) == pytest.approx(escape, abs=0.005)
    paper_small = next(r for r in runs if r["method"] == "paper" and float(r["tau"]) == 0.02)
    # The paper's controller at a 20 ms delay tracks well within the threshold (lead: 0.0021
    # over the last 10 s of a 30 s run; the 3 s transient here stays below 0.05 too).
    assert paper_small["verdict"] == TRACKED

    with open(out / "table.csv", newline="") as stream:
        table = list(csv.reader(stream))
    assert table[0] == ["method", "tau = 0.02 s", "tau = 3 s"]
    assert [row[0] for row in table[1:]] == ["paper", "no-compensation", "no-observer"]
    by_cell = {(r["method"], float(r["tau"])): r for r in runs}
    for row in table[1:]:
        for tau, cell in zip((0.02, 3.0), row[1:]):
            assert by_cell[(row[0], tau)]["verdict"] in cell
    markdown = (out / "table.md").read_text()
    assert "| method | tau = 0.02 s | tau = 3 s |" in markdown
    assert "Criterion: tracked = the run finished" in markdown
    assert f"open-loop escape time {escape:.3f} s" in markdown
    assert "beyond escape (diverged at" in markdown
    assert (out / "error_vs_tau.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_sweep_threshold_option_and_own_delay(tmp_path):
    out = tmp_path / "sweep"
    code = cli_main(["sweep", "--example", "2", "--taus", "0.02", "--methods", "paper",
                     "--duration", "1", "--threshold", "1e-9", "--own-delay", "--jobs", "1",
                     "--out", str(out)])
    assert code == 0
    with open(out / "runs.csv", newline="") as stream:
        runs = list(csv.DictReader(stream))
    # Nothing tracks to 1e-9: the option reaches the verdicts.
    assert runs[0]["verdict"] == NOT_TRACKED
    assert runs[1]["tau_constant"] == "False"
    assert runs[1]["tau_label"].startswith("0.8+0.5")
    assert "(the example's own)" in (out / "table.md").read_text()


def test_sweep_runs_any_registered_method_and_labels_oracles(tmp_path, monkeypatch):
    # A new method is one registry entry: the sweep must run it unchanged, and an oracle
    # must be labelled as one (not an admissible controller).
    monkeypatch.setitem(METHODS, "paper-oracle-copy",
                        Method("paper-oracle-copy", "the paper's controller, flagged oracle",
                               METHODS["paper"].build, oracle=True))
    assert methods_module.METHODS is METHODS
    out = tmp_path / "sweep"
    code = cli_main(["sweep", "--example", "2", "--taus", "0.02",
                     "--methods", "paper-oracle-copy", "--duration", "1", "--jobs", "1",
                     "--out", str(out)])
    assert code == 0
    assert "not an admissible controller" in method_label("paper-oracle-copy")
    assert "paper-oracle-copy (oracle, not an admissible" in (out / "table.md").read_text()
    with open(out / "runs.csv", newline="") as stream:
        (run,) = list(csv.DictReader(stream))
    assert run["oracle"] == "True"


@pytest.mark.parametrize("argv, message", [
    (["--taus", "0.1,abc"], "--taus"),
    (["--taus", "0.1,-1"], "--taus"),
    (["--taus", "0.1,0.1"], "given twice"),
    (["--methods", "paper,nope"], "unknown method"),
    (["--duration", "0"], "--duration"),
    (["--jobs", "0"], "--jobs"),
    (["--config", "/nonexistent.yaml"], "--config"),
])
def test_sweep_command_rejects_bad_input(argv, message, tmp_path, capsys):
    code = cli_main(["sweep", "--example", "1", "--out", str(tmp_path), *argv])
    assert code == 2
    assert message in capsys.readouterr().err

