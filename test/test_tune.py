"""`dosc-ros tune`: the gain search end to end (kill, resume, reproduce the best), its
scores, its file checks and its determinism."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
import yaml

from dosc_ros.analysis.tuning import MAX_V_CEILING, load_tuning, run_score
from dosc_ros.analysis.tuning_search import STUDY_NAME, _repair_journal
from dosc_ros.cli import main as cli_main
from dosc_ros.core.config import example_config_path, load_suite_params
from dosc_ros.core.parameters import ConfigError

SMOKE = Path(__file__).resolve().parents[1] / "config" / "tuning" / "example2_pid_smoke.yaml"
COLUMNS = ["number", "state", "score", "pid.p", "pid.i", "pid.d"]


def test_scores_rank_every_divergence_below_every_finished_run_and_early_below_late():
    params = load_suite_params(example_config_path(1), {"duration": 20.0})
    ceiling = 1000.0 + 1.0      # divergence_bound + |0.5| + |0.5|
    finished = {"finished": True, "diverged_at": None, "rms_error_last10s": 0.2,
                "rms_error": 0.3, "max_abs_v": 7.0}
    early = {**finished, "finished": False, "diverged_at": 2.0}
    late = {**finished, "finished": False, "diverged_at": 15.0}
    assert run_score(finished, params, "score") == 0.2
    assert run_score(finished, params, "rms_error") == 0.3
    assert run_score(early, params, "score") == ceiling + 18.0 / 20.0
    assert run_score(late, params, "score") == ceiling + 5.0 / 20.0
    assert run_score(early, params, "max_abs_v") > run_score(late, params, "max_abs_v") \
        >= MAX_V_CEILING


@pytest.mark.parametrize("change,field", [
    ("method: nope", "method"),
    ("parameters: {pid.p: {low: 5, high: 1}}", "parameters.pid.p.high"),
    ("parameters: {pid.p: {low: 0, high: 1, log: true}}", "parameters.pid.p.low"),
    ("parameters: {k: {low: 1, high: 2}}", "parameters.k.mode"),
    ("parameters: {pid.q: {low: 1, high: 2}}", "parameters.pid.q"),
    ("sampler: {name: grid}", "sampler.name"),
    ("scenarios: [{tau: -1}]", "scenarios[0].tau.offset"),
    ("objectives: [speed]", "objectives[0]"),
])
def test_bad_tuning_files_are_refused_naming_the_field(tmp_path, change, field):
    document = {**yaml.safe_load(SMOKE.read_text()), **yaml.safe_load(change)}
    spec = tmp_path / "bad.yaml"
    spec.write_text(yaml.safe_dump(document))
    with pytest.raises(ConfigError) as info:
        load_tuning(spec)
    assert info.value.name == field
    assert cli_main(["tune", str(spec), "--dry-run"]) == 2


def test_a_torn_journal_line_and_a_stale_lock_are_cleared(tmp_path):
    journal = tmp_path / "journal.log"
    journal.write_bytes(b'{"op_code": 0}\n{"op_co')
    (tmp_path / "journal.log.lock").symlink_to(tmp_path / "nowhere")
    assert _repair_journal(journal) == len(b'{"op_co')
    assert journal.read_bytes() == b'{"op_code": 0}\n'
    assert not os.path.lexists(tmp_path / "journal.log.lock")


def _running_batch(journal: Path, size: int) -> bool:
    """Whether the journal shows a whole batch asked (every member's parameters and batch
    stored) and not yet told."""
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    if not journal.is_file() or journal.stat().st_size == 0:
        return False
    try:
        study = optuna.load_study(study_name=STUDY_NAME, storage=JournalStorage(
            JournalFileBackend(str(journal))))
    except (KeyError, ValueError):
        return False
    trials = study.get_trials(deepcopy=False)
    done = sum(1 for t in trials if t.state == optuna.trial.TrialState.COMPLETE)
    running = [t for t in trials if t.state == optuna.trial.TrialState.RUNNING
               and "batch" in t.user_attrs and len(t.params) == 3]
    return done >= 4 and len(running) == size


@pytest.mark.slow
def test_tune_killed_mid_batch_resumes_counts_each_trial_once_and_reproduces_the_best(
        tmp_path, capsys):
    reference, killed = tmp_path / "reference", tmp_path / "killed"
    # The reference: uninterrupted, in this process.
    assert cli_main(["tune", str(SMOKE), "--out", str(reference), "--jobs", "1"]) == 0
    # The same search on a local cluster of 2 workers, killed (SIGKILL, the whole process
    # group: the Dask workers too) while a batch is asked and not told.
    log = open(tmp_path / "killed.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", "dosc_ros.cli", "tune", str(SMOKE),
                             "--out", str(killed), "--jobs", "2"], stdout=log,
                            stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        while not _running_batch(killed / "journal.log", 2):
            assert proc.poll() is None, (tmp_path / "killed.log").read_text()
            assert time.monotonic() < deadline, "no batch in flight within 240 s"
            time.sleep(0.02)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
        log.close()
    capsys.readouterr()
    assert cli_main(["tune", str(SMOKE), "--out", str(killed), "--jobs", "1"]) == 0
    out = capsys.readouterr().out
    assert "2 asked before the interruption run now" in out
    want = pd.read_parquet(reference / "trials.parquet")[COLUMNS]
    got = pd.read_parquet(killed / "trials.parquet")[COLUMNS]
    assert list(got["number"]) == list(range(12)) and set(got["state"]) == {"COMPLETE"}
    pd.testing.assert_frame_equal(got, want)       # the same trials, each once
    best = got.sort_values(["score", "number"]).iloc[0]
    sim = tmp_path / "sim"
    assert cli_main(["simulate", "--config", str(killed / "best_params.yaml"),
                     "--out", str(sim)]) in (0, 3)
    summary = json.loads((sim / "summary.json").read_text())
    params = load_suite_params(killed / "best_params.yaml")
    assert run_score(summary, params, "score") == best["score"]      # exactly
    assert (killed / "optimization_history.png").stat().st_size > 0
    assert (killed / "param_importances.png").stat().st_size > 0
    assert "| number | score |" in (killed / "tuning.md").read_text()


def test_tau_option_replaces_every_scenario_delay_and_trials_the_budget():
    spec = load_tuning(SMOKE, trials=3, tau=0.5)
    assert spec.trials == 3
    assert [(s["tau.offset"], s["tau.amplitude"]) for s in spec.scenarios] == [(0.5, 0.0)]
    params = spec.trial_params({"pid.p": 2.0, "pid.i": 0.5, "pid.d": 0.25})[0]
    assert (params["pid.p"], params["pid.i"], params["pid.d"]) == (2.0, 0.5, 0.25)


def test_shipped_tuning_files_are_valid():
    for path in sorted(SMOKE.parent.glob("*.yaml")):
        spec = load_tuning(path, tau=0.5)
        assert spec.parameters and spec.method in path.stem


@pytest.mark.slow
def test_bench_tune_prints_its_figures(capsys):
    assert cli_main(["bench", "tune", "--trials", "2", "--duration", "0.05",
                     "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert "tune on 1 Dask worker(s)" in out and "trials/s" in out
    assert "the same trial values on every engine: True" in out


def test_cmaes_sampler_searches_and_repeats_itself(tmp_path):
    document = {**yaml.safe_load(SMOKE.read_text()), "sampler": {"name": "cmaes", "seed": 2},
                "duration": 2.0, "trials": 4}
    spec = tmp_path / "cmaes.yaml"
    spec.write_text(yaml.safe_dump(document))
    frames = []
    for run in ("a", "b"):
        assert cli_main(["tune", str(spec), "--jobs", "1", "--out", str(tmp_path / run)]) == 0
        frames.append(pd.read_parquet(tmp_path / run / "trials.parquet")[COLUMNS])
    assert list(frames[0]["state"]) == ["COMPLETE"] * 4
    assert frames[0]["pid.p"].nunique() == 4
    pd.testing.assert_frame_equal(frames[0], frames[1])
