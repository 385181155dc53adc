"""Robustness studies: study files, the Dask engine, resuming, reproduction, a real cluster.

Runs are 1-3 s of simulated time so the file stays short; their numbers are not
the project's claims (docs/studies.md has the measured studies). What is checked:
a study file's rules, that the engine changes no number (a LocalCluster, a real
``dask scheduler`` with ``dask worker`` processes and the serial loop give the
same figures bit for bit), that a restarted study skips the runs it has, that a
worker killed mid-study loses no run, and that a worst case's params file
reproduces its run exactly.
"""

import contextlib
import csv
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
import yaml

from dosc_ros.analysis.engine import Engine, TaskFailed
from dosc_ros.analysis.study import execute, run_study
from dosc_ros.analysis.study_design import run_key
from dosc_ros.analysis.study_file import load_study
from dosc_ros.analysis.study_journal import JOURNAL
from dosc_ros.analysis.study_report import wilson_interval
from dosc_ros.cli import main as cli_main
from dosc_ros.core.config import load_suite_params
from dosc_ros.core.simulator import simulate, summarise

#: The columns that may differ between two executions of the same run.
TIMING = ("wall_s",)


def write_spec(tmp_path, document, name="study.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(document, sort_keys=False), encoding="utf-8")
    return path


def small_study(**changes) -> dict:
    document = {"name": "small", "base": {"example": 2}, "methods": ["paper"],
                "duration": 1.0,
                "grid": {"tau": [0.02, 0.05]},
                "random": {"samples": 2, "seed": 11, "parameters": {
                    "deadzone.b_r": {"distribution": "uniform", "low": -0.2, "high": 0.2,
                                     "mode": "relative"},
                    "plant_coefficients[K_m]": {"distribution": "normal", "mean": 0.0,
                                                "std": 0.1, "mode": "relative"}}}}
    document.update(changes)
    return document


def figures(rows) -> list[dict]:
    return [None if row is None else {k: v for k, v in row.items() if k not in TIMING}
            for row in rows]


def test_runs_expand_grid_and_draws_and_keys_are_stable(tmp_path):
    study = load_study(write_spec(tmp_path, small_study()))
    runs = study.runs()
    assert len(runs) == 1 * 2 * 2
    assert [r.coordinates["tau"] for r in runs] == [0.02, 0.02, 0.05, 0.05]
    # The same draw at every grid point; relative: nominal * (1 + delta), within +-20 %.
    assert runs[0].perturbed == runs[2].perturbed != runs[1].perturbed
    for run in runs:
        assert run.params["tau.offset"] == run.coordinates["tau"]
        assert run.params["tau.amplitude"] == 0.0          # 'tau' is a constant delay
        assert 1.6 <= run.params["deadzone.b_r"] <= 2.4
        assert run.params["plant_coefficients"][3] == run.perturbed["plant_coefficients[K_m]"]
        assert run.params["plant_coefficients"][:3] == [1.0, 1.0, 1.0]   # D, B, M nominal
        assert run.key == run_key(run.params)
    # Reading the file again gives the same keys; more samples keep the earlier draws.
    assert [r.key for r in load_study(write_spec(tmp_path, small_study())).runs()] == \
        [r.key for r in runs]
    more = small_study()
    more["random"]["samples"] = 3
    keys = {r.key for r in load_study(write_spec(tmp_path, more, "more.yaml")).runs()}
    assert {r.key for r in runs} < keys


@pytest.mark.parametrize("change, field", [
    ({"methods": ["nope"]}, "methods[0]"),
    ({"base": {"example": 3}}, "base.example"),
    ({"grid": {"tau": []}}, "grid.tau"),
    ({"grid": {"tau": [0.1, 0.1]}}, "grid.tau[1]"),
    ({"grid": {"no.such": [1.0]}}, "grid.no.such"),
    ({"grid": {"k": [1.0]}}, "grid.k[0]"),                   # an array needs lists
    ({"grid": {"deadzone.b_l": [0.5]}}, "deadzone.b_l"),     # the run's rule, named
    ({"grid": {"x0[7]": [0.1]}}, "grid.x0[7]"),
    ({"grid": {"tau": {"linspace": [0, 1]}}}, "grid.tau.linspace"),
    ({"duration": -1}, "duration"),
    ({"colour": "red"}, "colour"),
    ({"random": {"samples": 0, "seed": 1, "parameters": {}}}, "random.samples"),
    ({"random": {"samples": 2, "seed": 1, "parameters": {
        "deadzone.m": {"distribution": "cauchy", "mode": "relative"}}}},
     "random.parameters.deadzone.m.distribution"),
    ({"random": {"samples": 2, "seed": 1, "parameters": {
        "deadzone.m": {"distribution": "normal", "mean": 0, "std": 0, "mode": "relative"}}}},
     "random.parameters.deadzone.m.std"),
    ({"random": {"samples": 2, "seed": 1, "parameters": {
        "deadzone.m": {"distribution": "uniform", "low": 0, "high": 1, "mode": "times"}}}},
     "random.parameters.deadzone.m.mode"),
    ({"random": {"samples": 2, "seed": 1, "parameters": {
        "plant_coefficients[Q]": {"distribution": "uniform", "low": 0, "high": 1,
                                  "mode": "absolute"}}}},
     "random.parameters.plant_coefficients[Q]"),
    ({"random": {"samples": 2, "seed": 1, "parameters": {
        "plant": {"distribution": "uniform", "low": 0, "high": 1, "mode": "absolute"}}}},
     "random.parameters.plant"),
])
def test_invalid_study_files_are_refused_naming_the_field(tmp_path, capsys, change, field):
    spec = write_spec(tmp_path, small_study(**change))
    assert cli_main(["study", str(spec), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert f"error: {field}" in err, err
    assert not (tmp_path / "out").exists()


def test_a_rule_checked_when_the_controller_is_built_refuses_the_study_at_once(tmp_path,
                                                                             capsys):
    # The predictor's identification phase on Example 1, which is not open-loop stable.
    document = {"base": {"config": str(Path(__file__).parents[1] / "config" /
                                       "predictor_example2.yaml")},
                "methods": ["predictor"], "duration": 1.0,
                "grid": {"plant": ["example2", "example1"]}}
    spec = write_spec(tmp_path, document)
    assert cli_main(["study", str(spec), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "error: predictor.identification:" in err and "plant = example1" in err
    assert not (tmp_path / "out").exists()


def test_wilson_interval_matches_its_formula():
    low, high = wilson_interval(4, 8)
    z = 1.959963984540054
    p, n = 0.5, 8
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * (p * (1 - p) / n + z * z / (4 * n * n)) ** 0.5
    assert low == pytest.approx(centre - half, rel=1e-9)
    assert high == pytest.approx(centre + half, rel=1e-9)


@pytest.mark.slow
def test_local_cluster_gives_the_numbers_of_serial_runs_and_worst_cases_reproduce(tmp_path):
    study = load_study(write_spec(tmp_path, small_study()))
    (tmp_path / "pooled").mkdir()
    with Engine(jobs=2) as engine:
        assert not engine.in_process and engine.workers() == 2
        pooled, counts = run_study(study, tmp_path / "pooled", engine)
        # A call that raises on a worker is reported naming its task.
        with pytest.raises(TaskFailed, match="task root-2 failed: ValueError: math domain"):
            engine.run(math.sqrt, [4.0, 9.0, -1.0], keys=["root-0", "root-1", "root-2"])
    assert counts == {"runs": 4, "reused": 0, "ran": 4, "foreign": 0, "bad": 0}
    serial = []
    for run in study.runs():     # the same runs, serially, straight through the simulator
        outcome = execute((run.key, run.params, study.criterion.threshold))
        serial.append({**run.row(), **{k: v for k, v in outcome.items() if k != "key"}})
    assert figures(pooled) == figures(serial)
    # and each agrees with a plain simulate() of the run's parameters
    for row, run in zip(pooled, study.runs()):
        summary = summarise(simulate(run.params), run.params)
        assert row["rms_error_last10s"] == summary["rms_error_last10s"]
        assert row["max_abs_v"] == summary["max_abs_v"]


@pytest.mark.slow
def test_study_command_writes_results_and_a_worst_case_reproduces_bit_for_bit(tmp_path, capsys):
    spec = write_spec(tmp_path, small_study(worst=1))
    out = tmp_path / "out"
    assert cli_main(["study", str(spec), "--out", str(out), "--jobs", "1"]) == 0
    printed = capsys.readouterr().out
    assert "share tracked [95 % Wilson]" in printed
    frame = pd.read_parquet(out / "results.parquet")
    assert len(frame) == 4 and frame["key"].is_unique
    for column in ("tau", "deadzone.b_r", "plant_coefficients[K_m]", "verdict",
                   "rms_error_last10s", "finished", "diverged_at", "max_abs_v"):
        assert column in frame.columns
    csv = pd.read_csv(out / "results.csv")
    assert list(csv["key"]) == list(frame["key"])
    assert (out / "study.md").read_text().count("dosc-ros simulate --config") == 1
    (worst,) = sorted((out / "worst").glob("paper-1-*.yaml"))
    key = worst.stem.split("-")[-1]
    row = frame[frame["key"] == key].iloc[0]
    assert row["rms_error_last10s"] == frame["rms_error_last10s"].max()
    # The params file is the run: the same key, and simulate gives the same numbers.
    sim_out = tmp_path / "sim"
    assert cli_main(["simulate", "--config", str(worst), "--out", str(sim_out),
                     "--no-figures"]) == 0
    summary = json.loads((sim_out / "summary.json").read_text())
    assert summary["rms_error_last10s"] == row["rms_error_last10s"]
    assert summary["max_abs_v"] == row["max_abs_v"]
    assert run_key(load_suite_params(worst)) == key


@pytest.mark.slow
def test_two_axis_grid_draws_a_heat_map(tmp_path):
    document = small_study(grid={"tau": [0.02, 0.05], "deadzone.m": {"scale": [0.9, 1.1]}})
    del document["random"]
    out = tmp_path / "out"
    assert cli_main(["study", str(write_spec(tmp_path, document)), "--out", str(out),
                     "--jobs", "1"]) == 0
    assert (out / "heatmap_paper.png").stat().st_size > 0
    frame = pd.read_parquet(out / "results.parquet")
    # the scaled value itself is a column beside the scale
    assert sorted(frame["deadzone.m"].round(12)) == [2.25, 2.25, 2.75, 2.75]


@pytest.mark.slow
def test_an_interrupted_study_resumes_skipping_the_runs_it_has(tmp_path, capsys):
    spec = write_spec(tmp_path, small_study())
    out = tmp_path / "out"
    assert cli_main(["study", str(spec), "--out", str(out), "--jobs", "1"]) == 0
    first = pd.read_parquet(out / "results.parquet")
    journal = out / JOURNAL
    lines = journal.read_text().splitlines()
    assert len(lines) == 4
    # As if killed after two runs, in the middle of writing the third line.
    journal.write_text("\n".join(lines[:2]) + "\n" + lines[2][:25])
    capsys.readouterr()
    assert cli_main(["study", str(spec), "--out", str(out), "--jobs", "1"]) == 0
    assert "resumed: 2 runs taken" in capsys.readouterr().out
    again = pd.read_parquet(out / "results.parquet")
    assert again.drop(columns=list(TIMING)).equals(first.drop(columns=list(TIMING)))
    keys = [json.loads(line)["key"] for line in journal.read_text().splitlines()
            if line.startswith("{") and line.endswith("}")]
    assert sorted(keys) == sorted(first["key"])          # every run once in the journal
    # A third start runs nothing.
    assert cli_main(["study", str(spec), "--out", str(out), "--jobs", "1"]) == 0
    assert "resumed: 4 runs taken" in capsys.readouterr().out


# --- a real cluster: dask scheduler and dask worker processes on localhost -----------------

def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def dask_command(*args) -> list[str]:
    return [str(Path(sys.executable).parent / "dask"), *args]


def wait_for_workers(address: str, count: int, timeout: float = 60.0):
    from distributed import Client
    client = Client(address, timeout=timeout)
    client.wait_for_workers(count, timeout=timeout)
    return client


#: Seconds the cluster's processes get to exit on SIGTERM before they are killed.
TEARDOWN_GRACE = 1.0


@contextlib.contextmanager
def dask_cluster(log_path: Path):
    """A ``dask scheduler`` and a way to start ``dask worker`` processes; all stopped after."""
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    logs = open(log_path, "w")
    procs = []

    def start_worker(name):
        proc = subprocess.Popen(dask_command("worker", address, "--nthreads", "1",
                                             "--no-nanny", "--no-dashboard", "--host",
                                             "127.0.0.1", "--name", name),
                                stdout=logs, stderr=subprocess.STDOUT)
        procs.append(proc)
        return proc

    try:
        procs.append(subprocess.Popen(dask_command("scheduler", "--host", "127.0.0.1",
                                                   "--port", str(port), "--no-dashboard"),
                                      stdout=logs, stderr=subprocess.STDOUT))
        yield address, start_worker
    finally:
        # The test is over: nothing of the cluster's is to be kept, so it gets a short
        # grace (a dask worker on SIGTERM may spend 20 s trying to reach a scheduler that
        # is gone) and is then killed. The whole teardown is bounded by about 2 s.
        for proc in reversed(procs):
            if proc.poll() is None:
                proc.terminate()
        deadline = time.monotonic() + TEARDOWN_GRACE
        for proc in reversed(procs):
            try:
                proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)
        logs.close()


@pytest.fixture
def cluster(tmp_path):
    """A cluster of this test's own (it may kill its workers)."""
    with dask_cluster(tmp_path / "cluster.log") as made:
        yield made


@pytest.fixture(scope="module")
def two_workers(tmp_path_factory):
    """``(address, client)``: a scheduler with workers w1 and w2, shared by the tests that
    only send it work (their group keeps them on one xdist worker): its start-up (three
    processes importing distributed) is paid once."""
    with dask_cluster(tmp_path_factory.mktemp("cluster") / "cluster.log") as made:
        address, start_worker = made
        start_worker("w1"), start_worker("w2")
        client = wait_for_workers(address, 2)
        try:
            yield address, client
        finally:
            client.close()


@pytest.mark.slow
@pytest.mark.xdist_group("study_two_workers")
def test_study_through_a_running_scheduler_with_two_workers(tmp_path, two_workers, capsys):
    address, _ = two_workers
    spec = write_spec(tmp_path, small_study())
    out = tmp_path / "out"
    assert cli_main(["study", str(spec), "--out", str(out), "--scheduler", address]) == 0
    assert f"the cluster at {address} (2 workers)" in capsys.readouterr().out
    remote = pd.read_parquet(out / "results.parquet")
    # the same study in this process
    assert cli_main(["study", str(spec), "--out", str(tmp_path / "local"),
                     "--jobs", "1"]) == 0
    local = pd.read_parquet(tmp_path / "local" / "results.parquet")
    assert remote.drop(columns=list(TIMING)).equals(local.drop(columns=list(TIMING)))


def without_wall_time(rows: list[dict]) -> list[dict]:
    """``rows`` (of runs.csv or margin.json's runs) without the one timing column."""
    return [None if row is None else {k: v for k, v in row.items() if k not in TIMING}
            for row in rows]


@pytest.mark.slow
@pytest.mark.xdist_group("study_two_workers")
def test_sweep_and_margin_through_a_running_scheduler_equal_the_in_process_ones(
        tmp_path, two_workers, capsys):
    # Their tasks carry the full parameter set: the outputs are those of --jobs 1, bit for bit
    # (wall_s, the measured time of each run, aside).
    address, _ = two_workers
    sweep = ["sweep", "--example", "1", "--taus", "0.02,0.1", "--methods", "paper",
             "--duration", "1"]
    margin = ["margin", "--example", "1", "--methods", "paper", "--duration", "1",
              "--start", "0.05", "--max-tau", "0.2", "--resolution", "0.05",
              "--check-dt", "0.0005"]
    for where, option in (("remote", ["--scheduler", address]), ("local", ["--jobs", "1"])):
        assert cli_main(sweep + option + ["--out", str(tmp_path / where / "sweep")]) == 0
        assert cli_main(margin + option + ["--out", str(tmp_path / where / "margin")]) == 0
        if where == "remote":
            assert f"on the cluster at {address}" in capsys.readouterr().out
    remote, local = tmp_path / "remote", tmp_path / "local"
    for name in ("table.md", "table.csv", "error_vs_tau.png"):
        assert (remote / "sweep" / name).read_bytes() == (local / "sweep" / name).read_bytes()
    runs = [list(csv.DictReader((where / "sweep" / "runs.csv").open(newline="")))
            for where in (remote, local)]
    assert len(runs[0]) == 2 and without_wall_time(runs[0]) == without_wall_time(runs[1])
    assert (remote / "margin" / "margin.md").read_text() == \
        (local / "margin" / "margin.md").read_text()
    documents = [json.loads((where / "margin" / "margin.json").read_text())
                 for where in (remote, local)]
    for document in documents:
        for margin in document["margins"]:
            margin["runs"] = without_wall_time(margin["runs"])
            margin["last_pass"], margin["first_fail_run"] = without_wall_time(
                [margin["last_pass"], margin["first_fail_run"]])
        for row in document["dt_check"]:
            row["outcome"], row["base_outcome"] = without_wall_time(
                [row["outcome"], row["base_outcome"]])
    assert documents[0] == documents[1]
    assert len(documents[0]["margins"][0]["runs"]) >= 2 and documents[0]["dt_check"]


@pytest.mark.slow
def test_a_worker_killed_mid_study_loses_no_run(tmp_path, cluster):
    address, start_worker = cluster
    start_worker("w1")
    victim = start_worker("victim")
    client = wait_for_workers(address, 2)
    try:
        document = small_study(duration=3.0)
        document["random"]["samples"] = 4            # 8 runs of about a second each
        spec = write_spec(tmp_path, document)
        out = tmp_path / "out"
        study = subprocess.Popen([sys.executable, "-m", "dosc_ros.cli", "study", str(spec),
                                  "--out", str(out), "--scheduler", address],
                                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            victim_address = None
            deadline = time.monotonic() + 120
            # Kill the victim while it is running a task of the study, after a first result.
            while time.monotonic() < deadline and study.poll() is None:
                info = client.scheduler_info(n_workers=-1)["workers"]
                victim_address = next((a for a, w in info.items() if w.get("name") == "victim"),
                                      None)
                busy = client.processing().get(victim_address, ())
                journal = out / JOURNAL
                if busy and journal.exists() and journal.read_text().count("\n") >= 1:
                    os.kill(victim.pid, signal.SIGKILL)
                    break
                time.sleep(0.05)
            else:
                pytest.fail("the victim worker never ran a task while the study was going")
            output, _ = study.communicate(timeout=300)
        finally:
            if study.poll() is None:
                study.kill()
                study.wait(timeout=10)
        assert victim.wait(timeout=10) == -signal.SIGKILL
        assert study.returncode == 0, output
        frame = pd.read_parquet(out / "results.parquet")
        runs = load_study(spec).runs()
        assert len(frame) == len(runs) == 8
        assert sorted(frame["key"]) == sorted(run.key for run in runs)
        lines = (out / JOURNAL).read_text().splitlines()
        assert sorted(json.loads(line)["key"] for line in lines) == sorted(frame["key"])
    finally:
        client.close()


def test_plant_coefficients_parameter_changes_only_what_it_names():
    from dosc_ros.core.builders import make_plant_from_params
    from dosc_ros.core.config import example_config_path
    from dosc_ros.core.parameters import ConfigError as Refused
    from dosc_ros.core.plants import EXAMPLE1_COEFFICIENTS, example2_plant

    x = [0.3, -0.7, 0.2]
    nominal = load_suite_params(example_config_path(1), {})
    given = load_suite_params(example_config_path(1), {
        "plant_coefficients": list(EXAMPLE1_COEFFICIENTS.values())})
    assert make_plant_from_params(given).f(x) == make_plant_from_params(nominal).f(x)
    a = list(EXAMPLE1_COEFFICIENTS.values())
    a[5] = 0.2                                       # a6: f3 = a6 x1 x2 exp(-x3) + ...
    changed = make_plant_from_params(load_suite_params(example_config_path(1),
                                                       {"plant_coefficients": a}))
    base_f = make_plant_from_params(nominal).f(x)
    assert changed.f(x)[:2] == base_f[:2]
    assert changed.f(x)[2] - base_f[2] == pytest.approx(0.1 * x[0] * x[1] * 2.718281828 ** -x[2])
    robot = load_suite_params(example_config_path(2), {
        "plant_coefficients": [1.0, 1.5, 1.0, 8.0, 0.5, 10.0]})
    assert make_plant_from_params(robot).f(x) == example2_plant(B=1.5, K_m=8.0).f(x)
    for bad in ([1.0, 1.0], [1.0, 1.0, 1.0, 10.0, 0.5, 0.0]):
        with pytest.raises(Refused, match="plant_coefficients"):
            load_suite_params(example_config_path(2), {"plant_coefficients": bad})


def test_include_nominal_adds_the_unperturbed_run_at_each_grid_point(tmp_path):
    document = small_study()
    document["random"]["include_nominal"] = True
    runs = load_study(write_spec(tmp_path, document)).runs()
    assert len(runs) == 2 * 3 and [r.sample for r in runs[:3]] == [None, 0, 1]
    nominal = runs[0]
    assert nominal.row()["sample"] == -1
    assert nominal.perturbed == {"deadzone.b_r": 2.0, "plant_coefficients[K_m]": 10.0}
    assert nominal.params["plant_coefficients"] == []     # the model's own, untouched


@pytest.mark.slow
def test_a_study_stopped_by_ctrl_c_resumes_where_it_stopped(tmp_path):
    document = small_study(duration=1.0)
    document["random"]["samples"] = 3                 # 6 runs, in this process (--jobs 1)
    spec = write_spec(tmp_path, document)
    out = tmp_path / "out"
    command = [sys.executable, "-m", "dosc_ros.cli", "study", str(spec), "--out", str(out),
               "--jobs", "1"]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        journal = out / JOURNAL
        while time.monotonic() < deadline and proc.poll() is None:
            if journal.exists() and journal.read_text().count("\n") >= 1:
                proc.send_signal(signal.SIGINT)
                break
            time.sleep(0.02)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == 130, err
    assert "the same command resumes the study" in err
    kept = len(journal.read_text().splitlines())
    assert 1 <= kept < 6
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"resumed: {kept} runs taken" in done.stdout
    frame = pd.read_parquet(out / "results.parquet")
    assert len(frame) == 6 and frame["key"].is_unique
    assert len(journal.read_text().splitlines()) == 6


def test_the_plant_node_takes_plant_coefficients_from_a_params_file(ros_context, tmp_path):
    from dosc_ros.core.config import example_config_path, write_params_file
    from dosc_ros.nodes.plant_node import PlantNode

    coefficients = [1.0, 1.1, 0.9, 10.5, 0.5, 9.5]
    params = load_suite_params(example_config_path(2), {"plant_coefficients": coefficients})
    path = write_params_file(tmp_path / "run.yaml", params)
    plant = PlantNode(context=ros_context, cli_args=["--ros-args", "--params-file", str(path)])
    nominal = PlantNode(context=ros_context, cli_args=[
        "--ros-args", "--params-file", str(example_config_path(2)), "-r", "__ns:=/other"])
    try:
        assert plant.params["plant_coefficients"] == coefficients
        assert plant.plant.f([0.3, 0.2, 0.1]) == \
            make_plant_f(params)([0.3, 0.2, 0.1])
        assert nominal.params["plant_coefficients"] == []
    finally:
        plant.destroy_node()
        nominal.destroy_node()


def make_plant_f(params):
    from dosc_ros.core.builders import make_plant_from_params
    return make_plant_from_params(params).f


def test_an_unreachable_scheduler_is_one_line_naming_it(tmp_path, capsys):
    from dosc_ros.analysis.engine import EngineError
    address = f"tcp://127.0.0.1:{free_port()}"
    with pytest.raises(EngineError, match=f"--scheduler: cannot reach {address}"):
        Engine(scheduler=address, timeout=1.0).start()
    spec = write_spec(tmp_path, small_study())
    for command in (["study", str(spec)], ["sweep", "--example", "1"],
                    ["margin", "--example", "1"]):
        assert cli_main(command + ["--scheduler", "127.0.0.1:8786",
                                   "--out", str(tmp_path / command[0])]) == 2
        assert "--scheduler: expected tcp://HOST:PORT" in capsys.readouterr().err


@pytest.mark.parametrize("spec", sorted((Path(__file__).parents[1] / "config" / "studies")
                                        .glob("*.yaml")), ids=lambda p: p.stem)
def test_the_shipped_studies_are_valid(spec, capsys):
    assert cli_main(["study", str(spec), "--dry-run"]) == 0
    assert " runs (" in capsys.readouterr().out


@pytest.mark.slow
def test_a_three_axis_grid_draws_one_heat_map_per_value_of_the_first_axis(tmp_path):
    document = small_study(grid={"omega_init": ["zero", "alpha"], "tau": [0.02],
                                 "deadzone.m": [2.5]}, duration=0.5)
    del document["random"]
    out = tmp_path / "out"
    assert cli_main(["study", str(write_spec(tmp_path, document)), "--out", str(out),
                     "--jobs", "1"]) == 0
    assert sorted(p.name for p in out.glob("heatmap_*.png")) == [
        "heatmap_paper_alpha.png", "heatmap_paper_zero.png"]
    assert "| omega_init | tau | deadzone.m | paper |" in (out / "study.md").read_text()
