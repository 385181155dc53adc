"""Outputs (issue 9): whole files whatever signal comes and whenever, a folder holding
another run's files refused or cleared, a full or read-only disk told in one line (exit 2)
before the run where it can be, summary.json without NaN or inf, and the chunked record
whose memory follows the rows held."""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import time
import types
from pathlib import Path

import numpy as np
import pytest

from dosc_ros.commands.outputs import (PROBE_NAME, OutputError, claim_out_dir,
                                       previous_run_files, release_out_dirs,
                                       write_run_outputs)
from dosc_ros.core.config import example_config_path, load_suite_params
from dosc_ros.core.chunked_rows import ChunkedRows
from dosc_ros.core.recording import finite_json, read_csv, write_summary
from dosc_ros.core.simulator import simulate
from dosc_ros.plotting import RUN_FIGURES
from run_process import read_until

REPO = Path(__file__).resolve().parents[1]


def command(*args):
    return [sys.executable, "-m", "dosc_ros.cli", *[str(a) for a in args]]


def dosc_ros(*args, timeout=300):
    return subprocess.run(command(*args), capture_output=True, text=True, timeout=timeout,
                          cwd=REPO, env={**os.environ, "MPLBACKEND": "Agg"})


def error_lines(proc):
    return [line for line in proc.stderr.splitlines() if line.strip()]


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob("*.tmp"))


@contextlib.contextmanager
def tmpfs(path: Path, size: str, read_only: bool = False):
    """A small tmpfs mounted at ``path`` (skips the test where mounting is not permitted)."""
    path.mkdir(parents=True, exist_ok=True)
    options = f"size={size}" + (",ro" if read_only else "")
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip() or done.returncode}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True)


def example1(**overrides):
    return load_suite_params(example_config_path(1), overrides)


# ------------------------------------------------------------------ the chunked record

def test_chunked_rows_hold_what_was_put_and_grow_by_chunks_only():
    record = ChunkedRows(3, chunk_rows=4)
    assert len(record) == 0 and record.nbytes == 0
    for k in range(6):
        record.append([k, 2 * k, 3 * k])
    assert len(record) == 6 and record.nbytes == 2 * 4 * 3 * 8       # two chunks of 4 rows
    assert record.to_array().tolist() == [[k, 2 * k, 3 * k] for k in range(6)]
    assert record.column(1).tolist() == [2 * k for k in range(6)]
    # Put by index, out of order and far ahead: only the chunk it lands in is allocated.
    sparse = ChunkedRows(2, chunk_rows=4)
    sparse.put(101, [1.0, 2.0])
    sparse.put(2, [3.0, 4.0])
    assert len(sparse) == 102 and sparse.nbytes == 2 * 4 * 2 * 8
    table = sparse.to_array()
    assert table[101].tolist() == [1.0, 2.0] and table[2].tolist() == [3.0, 4.0]
    assert np.isnan(table[0]).all() and np.isnan(table[50]).all()
    assert [start for start, _ in sparse.blocks(10)] == [0, 4, 8]
    assert sparse.row(2).tolist() == [3.0, 4.0] and np.isnan(sparse.row(60)).all()
    with pytest.raises(ValueError):
        sparse.put(-1, [0.0, 0.0])


def test_a_simulation_allocates_for_the_samples_it_ran_not_the_duration_asked():
    # Example 1 at its own tau = 1 s diverges at t = 1.85 s: asked 1000 s, it records
    # 1846 rows; the record holds one chunk (4096 rows), not 1e6 rows.
    result = simulate(example1(duration=1000.0))
    assert not result.finished and len(result.trajectory) == result.steps < 2000
    assert result.trajectory.record.nbytes == 4096 * len(result.trajectory.columns) * 8


# ------------------------------------------------------------------ summary.json

def test_summary_json_has_null_with_the_reason_instead_of_nan_or_inf(tmp_path):
    write_summary(tmp_path / "summary.json",
                  {"rms_error": math.inf, "max_abs_v": np.float64("nan"), "steps": 3,
                   "rejected": {"plant": {"x": -math.inf}}, "list": [1.0, math.nan]})
    text = (tmp_path / "summary.json").read_text()
    summary = json.loads(text)          # strict JSON: NaN/Infinity would not parse back
    assert "NaN" not in text and "Infinity" not in text
    assert summary["rms_error"] is None and summary["max_abs_v"] is None
    assert summary["rejected"]["plant"]["x"] is None and summary["list"] == [1.0, None]
    assert summary["null_reasons"] == {"rms_error": "inf (not finite)",
                                       "max_abs_v": "nan (not finite)",
                                       "rejected.plant.x": "-inf (not finite)",
                                       "list[1]": "nan (not finite)"}
    assert summary["steps"] == 3
    assert finite_json({"a": 1.0}) == {"a": 1.0}       # nothing added when all is finite


def test_a_run_whose_error_overflows_writes_null_rms_with_the_reason(tmp_path):
    # A bound of 1e300 lets the state grow until e**2 overflows in the rms: null + reason.
    config = tmp_path / "big.yaml"
    config.write_text("/**/plant:\n  ros__parameters:\n    divergence_bound: 1.0e+300\n"
                      "    x0: [1.0e+160, 0.0, 0.0]\n")
    out = tmp_path / "out"
    proc = dosc_ros("simulate", "--example", 1, "--config", config, "--duration", 0.01,
                    "--out", out, "--no-figures")
    assert "Traceback" not in proc.stderr, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["rms_error"] is None
    assert summary["null_reasons"]["rms_error"] == "inf (not finite)"
    assert leftovers(out) == []


# ------------------------------------------------------------------ the output folder

@pytest.mark.slow
def test_a_folder_with_another_runs_files_is_refused_then_cleared_with_overwrite(tmp_path):
    out = tmp_path / "out"
    first = dosc_ros("simulate", "--example", 2, "--duration", 0.05, "--out", out)
    assert first.returncode == 0, first.stderr
    assert all((out / name).is_file() for name in RUN_FIGURES)
    (out / "notes.txt").write_text("mine")
    before = (out / "trajectory.csv").read_bytes()
    refused = dosc_ros("simulate", "--example", 2, "--duration", 0.02, "--out", out,
                       "--no-figures")
    assert refused.returncode == 2
    lines = error_lines(refused)
    assert len(lines) == 1 and "holds another run's files" in lines[0] \
        and "--overwrite" in lines[0], refused.stderr
    assert (out / "trajectory.csv").read_bytes() == before        # untouched
    again = dosc_ros("simulate", "--example", 2, "--duration", 0.02, "--out", out,
                     "--no-figures", "--overwrite")
    assert again.returncode == 0, again.stderr
    # The older figures are gone, the user's own file stays, the data is the new run's.
    assert not any((out / name).exists() for name in RUN_FIGURES)
    assert (out / "notes.txt").read_text() == "mine"
    _, data = read_csv(out / "trajectory.csv")
    assert data.shape[0] == 20
    assert json.loads((out / "summary.json").read_text())["steps"] == 20
    # trajectory.csv and summary.json, 8 figures, the bag's metadata.yaml and bag.mcap
    assert "removed 12 file(s) of the earlier run" in again.stderr


def test_overwrite_removes_only_the_known_files_and_their_leftovers(tmp_path):
    for name in ("trajectory.csv", "summary.json.tmp", "ros_params.yaml", "tracking.png",
                 "mine.csv"):
        (tmp_path / name).write_text("x")
    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "plant.log").write_text("x")
    (tmp_path / "logs" / "other.log").write_text("x")
    assert sorted(p.name for p in previous_run_files(tmp_path)) == [
        "plant.log", "ros_params.yaml", "summary.json.tmp", "tracking.png", "trajectory.csv"]
    with pytest.raises(OutputError, match="holds another run's files"):
        claim_out_dir(tmp_path)
    claim_out_dir(tmp_path, overwrite=True)
    assert previous_run_files(tmp_path) == []        # the folder's lock file is not one
    release_out_dirs()                                # (a command ends: its lock file goes)
    assert sorted(p.name for p in tmp_path.rglob("*") if p.is_file()) == ["mine.csv",
                                                                          "other.log"]
    assert not (tmp_path / PROBE_NAME).exists()


@pytest.mark.parametrize("subcommand", ["simulate", "run"])
def test_a_file_where_the_folder_should_be_is_one_line_exit_2(tmp_path, subcommand):
    if subcommand == "run":
        pytest.importorskip("rclpy")
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for out in (blocker, blocker / "sub"):
        proc = dosc_ros(subcommand, "--example", 1, "--duration", 0.01, "--out", out)
        assert proc.returncode == 2
        lines = error_lines(proc)
        assert len(lines) == 1 and "--out" in lines[0] and "Traceback" not in proc.stderr


@pytest.mark.parametrize("subcommand", ["simulate", "run"])
def test_a_read_only_folder_is_refused_before_the_simulation(tmp_path, subcommand):
    if subcommand == "run":
        pytest.importorskip("rclpy")
    with tmpfs(tmp_path / "ro", "64k", read_only=True) as folder:
        started = time.monotonic()
        # 300 simulated seconds would take half a minute: refused at once instead (run:
        # before any node is started).
        proc = dosc_ros(subcommand, "--example", 1, "--tau", 0.1, "--duration", 300,
                        "--out", folder)
        elapsed = time.monotonic() - started
        assert proc.returncode == 2
        lines = error_lines(proc)
        assert len(lines) == 1 and "Read-only file system" in lines[0], proc.stderr
        assert elapsed < 15, elapsed


def test_a_disk_too_small_for_the_run_is_refused_before_the_simulation(tmp_path):
    with tmpfs(tmp_path / "small", "200k") as folder:
        proc = dosc_ros("simulate", "--example", 1, "--tau", 0.1, "--duration", 300,
                        "--out", folder)
        assert proc.returncode == 2
        lines = error_lines(proc)
        assert len(lines) == 1 and "MB free" in lines[0] and "needs about" in lines[0], \
            proc.stderr
        assert list(folder.iterdir()) == []


def fill(folder: Path, leave: int = 0) -> Path:
    """Fill the file system of ``folder`` up to ``leave`` bytes free (a file ``filler.bin``)."""
    filler = folder / "filler.bin"
    fd = os.open(filler, os.O_WRONLY | os.O_CREAT | os.O_APPEND)
    try:
        while True:
            room = os.statvfs(folder).f_bavail * os.statvfs(folder).f_frsize - leave
            if room <= 0:
                break
            try:
                os.write(fd, b"\0" * min(room, 4096))
            except OSError:
                break
    finally:
        os.close(fd)
    return filler


def test_a_full_disk_is_refused_by_the_write_probe(tmp_path):
    with tmpfs(tmp_path / "full", "200k") as folder:
        fill(folder)
        proc = dosc_ros("simulate", "--example", 1, "--duration", 0.01, "--out", folder,
                        "--no-figures")
        assert proc.returncode == 2
        lines = error_lines(proc)
        assert len(lines) == 1 and "No space left on device" in lines[0], proc.stderr
        assert sorted(p.name for p in folder.iterdir()) == ["filler.bin"]


@pytest.mark.parametrize("leave, kept", [
    (40_000, "no output file was written"),                       # the CSV does not fit
    (120_000, "kept trajectory.csv, summary.json, 0 of 8 figures (complete)"),  # no figure
])
def test_a_disk_that_fills_during_the_run_keeps_whole_files_and_no_partial_one(
        tmp_path, monkeypatch, capsys, leave, kept):
    # Another process fills the disk while the simulation runs (after the checks passed):
    # simulate, then fill the disk to `leave` bytes free, then let the command write
    # (1000k: room for the checks of the CSV, the bag, the working record and the figures).
    from dosc_ros import cli
    from dosc_ros.core import simulator

    real = simulator.simulate
    with tmpfs(tmp_path / "tight", "1000k") as folder:
        def simulate_then_fill(*args, **kwargs):
            result = real(*args, **kwargs)
            fill(folder, leave)
            return result
        monkeypatch.setattr(simulator, "simulate", simulate_then_fill)
        code = cli.main(["simulate", "--example", "1", "--tau", "0.1", "--duration", "0.2",
                         "--out", str(folder)])
        err = capsys.readouterr().err
        assert code == 2, err
        lines = [line for line in err.splitlines() if line.strip()]
        assert len(lines) == 1 and "disk full" in lines[0] and kept in lines[0], err
        assert leftovers(folder) == []
        if "kept" in kept:
            header, data = read_csv(folder / "trajectory.csv")
            summary = json.loads((folder / "summary.json").read_text())
            assert data.shape == (200, len(header)) and summary["steps"] == 200
        else:
            assert sorted(p.name for p in folder.iterdir()) == ["filler.bin"]


def test_write_run_outputs_removes_a_partial_trajectory(tmp_path):
    with tmpfs(tmp_path / "tiny", "16k") as folder:
        trajectory = simulate(example1(duration=0.2, **{"tau.offset": 0.1})).trajectory
        with pytest.raises(OutputError, match="writing trajectory.csv .* no output file"):
            write_run_outputs(folder, trajectory, {"steps": 200}, figures=False)
        assert list(folder.iterdir()) == []


# ------------------------------------------------------------------ signals

def hammer(proc, signals=(signal.SIGINT, signal.SIGTERM), period=0.05, limit=120.0):
    """Send ``signals`` in turn every ``period`` s until ``proc`` exits; the count sent."""
    sent = 0
    deadline = time.monotonic() + limit
    while proc.poll() is None and time.monotonic() < deadline:
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(signals[sent % len(signals)])
        sent += 1
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=period)
    return sent


@pytest.mark.slow
@pytest.mark.parametrize("first", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signals_while_simulate_writes_leave_whole_files_and_exit_130(tmp_path, first):
    out = tmp_path / "out"
    proc = subprocess.Popen(command("simulate", "--example", 1, "--tau", 0.1, "--duration",
                                    30, "--out", out),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=REPO, env={**os.environ, "MPLBACKEND": "Agg"})
    try:
        # The folder is claimed (the probe done) before the loop starts: then signal.
        deadline = time.monotonic() + 60
        while not out.is_dir() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)
        proc.send_signal(first)
        said = read_until(proc, "received", 30)
        sent = hammer(proc, period=0.02)   # SIGINT and SIGTERM all through the writing
        rest = proc.stderr.read()
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    stderr = said + rest
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and sent > 5, (sent, stderr)
    assert leftovers(out) == []
    summary = json.loads((out / "summary.json").read_text())
    header, data = read_csv(out / "trajectory.csv")
    assert data.shape == (summary["steps"], len(header)) and summary["steps"] > 0
    assert all((out / name).stat().st_size > 1000 for name in RUN_FIGURES)
    # simulate's run of the rows kept (its first rows are those of the 30 s run).
    reference = simulate(example1(duration=len(data) * 0.001,
                                  **{"tau.offset": 0.1})).trajectory.data
    assert np.array_equal(data, reference)
    if summary["steps"] < 30000:
        assert summary["outcome"] == "interrupted" and summary["finished"] is False


@pytest.mark.serial
@pytest.mark.parametrize("delay", [0.05, 0.1, 0.15, 0.2, 0.3, 0.5])
def test_ctrl_c_in_the_first_fraction_of_a_second_is_quiet(tmp_path, delay):
    exe = Path(sys.executable).parent / "dosc-ros"
    argv = [str(exe)] if exe.exists() else command()
    proc = subprocess.Popen(argv + ["simulate", "--example", "1", "--duration", "1",
                                    "--out", str(tmp_path / "out")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=REPO)
    try:
        time.sleep(delay)
        sent_at = time.time()
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    if "init_import_site" in stderr:
        # The signal came while the interpreter itself was starting (its site module,
        # before any line of this package ran): Python's own fatal error, not ours.
        pytest.skip(f"SIGINT at {delay} s landed in the interpreter's start-up")
    if "from dosc_ros.cli import main" in stderr and "/dosc_ros/" not in stderr:
        # Later, but still before any line of the package ran: the console script was
        # looking for dosc_ros.cli (no frame of dosc_ros/ in the traceback), where the
        # signal handler is installed first. (A fast start-up makes 0.05 s land here.)
        pytest.skip(f"SIGINT at {delay} s landed before dosc_ros.cli was imported")
    assert "Traceback" not in stderr, stderr
    out = tmp_path / "out"
    if proc.returncode == 0:
        # Right only for a run that had ended before the signal (a very fast machine): its
        # summary says finished and was written before the signal was sent. A signal lost
        # on the way (the run then finishes too, later) fails here.
        summary = json.loads((out / "summary.json").read_text())
        assert summary["finished"] is True, summary
        assert (out / "summary.json").stat().st_mtime <= sent_at, "exit 0 after a Ctrl-C"
        return
    # 130 from the command; -SIGINT only if the signal came before Python set its handler.
    assert proc.returncode in (130, -signal.SIGINT), (proc.returncode, stderr)
    assert len([line for line in stderr.splitlines() if line.strip()]) <= 2, stderr
    if (out / "summary.json").exists():     # the loop had started: the files are whole
        assert leftovers(out) == []
        summary = json.loads((out / "summary.json").read_text())
        assert read_csv(out / "trajectory.csv")[1].shape[0] == summary["steps"]


@pytest.mark.parametrize("how", ["wrapped", "unchained", "swallowed"])
def test_an_interrupt_a_library_wraps_or_swallows_is_still_exit_130(monkeypatch, capsys, how):
    # What an early Ctrl-C did inside numpy's import: a RuntimeError from __set_name__
    # with the KeyboardInterrupt as cause, an ImportError without it (a C extension's
    # import of datetime cut), or nothing at all (an error cleared by C code).
    from dosc_ros import cli

    def handler(args):
        try:
            cli._interrupt(signal.SIGTERM, None)   # what the signal runs, in-process
        except KeyboardInterrupt as exc:
            if how == "wrapped":
                raise RuntimeError("Error calling __set_name__") from exc
        if how == "unchained":
            raise ImportError('PyCapsule_Import could not import module "datetime"')
        return 0

    module = types.ModuleType("fake_command")
    module.__doc__ = "A command cut by a Ctrl-C."
    module.add_arguments = lambda parser: None
    module.main = handler
    monkeypatch.setitem(sys.modules, "fake_command", module)
    monkeypatch.setitem(cli.SUBCOMMANDS, "fake", "fake_command")
    assert cli.main(["fake"]) == 130
    assert capsys.readouterr().err == "dosc-ros fake: interrupted\n"
    module.main = lambda args: 0                   # no signal: 0 as ever
    assert cli.main(["fake"]) == 0


def test_a_long_series_is_drawn_from_its_envelope_keeping_every_peak():
    from dosc_ros.plotting import MAX_PLOTTED_SAMPLES, envelope

    rng = np.random.default_rng(1)
    y = rng.standard_normal(1_000_003)
    y[123_457] = 50.0                   # one spike
    y[777_777] = np.nan                 # a gap is skipped, never drawn as a peak
    t = np.arange(len(y)) * 0.001
    te, ye = envelope(t, y, buckets=2000)
    assert len(ye) == 2 * 2000 + len(y) % 2000
    assert np.all(np.diff(te) > 0)                       # time order kept
    assert np.nanmax(ye) == 50.0 and np.nanmin(ye) == np.nanmin(y)
    size = len(y) // 2000
    for b in (0, 61, 1999):                              # each bucket keeps its min and max
        run = y[b * size:(b + 1) * size]
        assert {ye[2 * b], ye[2 * b + 1]} == {np.nanmin(run), np.nanmax(run)}
    short = np.arange(MAX_PLOTTED_SAMPLES, dtype=float)
    assert envelope(short, short)[1] is short            # a run up to 100 s at 1 ms: as is


@pytest.mark.slow
def test_bench_soak_prints_rss_over_the_run(tmp_path, ros_domain):
    proc = dosc_ros("bench", "soak", "--command", "both", "--duration", 2, "--every", 1,
                    "--write", tmp_path / "soak")
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "load average" in out and "RSS MB" in out
    assert "peak RSS: simulate" in out and "peak RSS: run" in out and "controller" in out
    assert "trajectory.csv" in out and "bytes a sample" in out and "bag/bag.mcap" in out
    for name in ("simulate", "run"):
        assert (tmp_path / "soak" / name / "trajectory.csv").is_file()
