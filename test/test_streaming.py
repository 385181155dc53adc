"""Issue 9: memory bounded by a constant working set (the record spilled to disk, every
output written block by block with the same numbers), and one command per output folder
(an advisory lock)."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from dosc_ros.commands.outputs import (LOCK_NAME, PROBE_NAME, FolderLock, OutputError,
                                       claim_out_dir, previous_run_files, release_out_dirs)
from dosc_ros.core.chunked_rows import CHUNK_ROWS, RESIDENT_CHUNKS, ChunkedRows
from dosc_ros.core.error_metrics import PairwiseSum, error_metrics
from dosc_ros.core.recording import BlockTrajectory, trajectory_metrics
from dosc_ros.plotting import Envelopes, envelope

from test_outputs import REPO, command, dosc_ros, error_lines


def pieces(rng, total, largest):
    """Random cut points of ``0..total``."""
    cuts, at = [0], 0
    while at < total:
        at = min(total, at + int(rng.integers(1, largest + 1)))
        cuts.append(at)
    return list(zip(cuts[:-1], cuts[1:]))


# ------------------------------------------------------------------ the spilled record

def test_a_spilled_record_reads_back_bit_for_bit_holding_a_few_chunks(tmp_path):
    rng = np.random.default_rng(7)
    rows, width = 10 * 64 + 5, 3
    values = rng.standard_normal((rows, width)) * 10.0 ** rng.integers(-300, 300, (rows, 1))
    spilled = ChunkedRows(width, chunk_rows=64, spill=tmp_path, resident=2)
    memory = ChunkedRows(width, chunk_rows=64)
    for k in range(rows):
        spilled.append(values[k])
        memory.append(values[k])
    # Puts in any order, into chunks on disk and in memory, as a recorder does.
    for k in rng.permutation(rows)[:200]:
        spilled.put(int(k), -values[k])
        memory.put(int(k), -values[k])
    spilled.put(2000, values[0])
    memory.put(2000, values[0])
    assert spilled.nbytes <= 2 * 64 * width * 8            # at most two chunks in memory
    assert spilled.disk_bytes >= 10 * 64 * width * 8
    assert np.array_equal(spilled.to_array(), memory.to_array(), equal_nan=True)
    assert [s for s, _ in spilled.blocks()] == [s for s, _ in memory.blocks()]
    assert spilled.row(5).tobytes() == memory.row(5).tobytes()
    assert spilled.present() == memory.present() == rows + 1
    assert spilled.present(100) == 100 and spilled.present(1000) == rows
    assert list(tmp_path.iterdir()) == []     # an unnamed file: nothing to leave behind
    spilled.close()


# ------------------------------------------------------------------ the same numbers

def test_a_sum_in_pieces_equals_numpys_sum_of_the_whole_array_bit_for_bit():
    rng = np.random.default_rng(3)
    for n in (0, 1, 7, 8, 9, 127, 128, 129, 1000, 8192, 8193, 100_001, 1_000_003):
        values = rng.standard_normal(n) * 10.0 ** rng.uniform(-8, 8, n)
        for largest in (1, 97, 4096, n or 1):
            total = PairwiseSum(n)
            for start, stop in pieces(rng, n, largest) if largest > 1 or n < 2000 else \
                    [(0, n)]:
                total.add(values[start:stop])
            assert total.value() == np.add.reduce(values), (n, largest)


def test_the_metrics_from_blocks_equal_numpy_over_the_whole_columns():
    rng = np.random.default_rng(5)
    for rows, duration in ((50, 30.0), (30_000, 30.0), (123_457, 123.457), (5000, 100.0)):
        t = np.arange(rows) * 0.001
        e = rng.standard_normal(rows) * 0.1
        v = rng.standard_normal(rows) * 1e3
        window = t >= duration - 10.0 - 1e-9
        want = {   # the definitions of summary.json (before the streaming)
            "rms_error": float(math.sqrt(np.mean(e ** 2))),
            "rms_error_last10s": (float(math.sqrt(np.mean(e[window] ** 2)))
                                  if window.any() else None),
            "max_abs_error_last10s": (float(np.max(np.abs(e[window])))
                                      if window.any() else None),
            "max_abs_v": float(np.max(np.abs(v))),
        }
        assert error_metrics(t, e, v, duration) == want
        columns = ["t", "e", "v"]
        data = np.column_stack([t, e, v])
        cuts = pieces(rng, rows, 5000)
        trajectory = BlockTrajectory(1, rows, lambda: ((a, data[a:b]) for a, b in cuts))
        trajectory.columns = columns
        assert trajectory_metrics(trajectory, duration) == want


def reference_envelope(t, y, buckets=2000, limit=100_000):
    """The envelope as drawn before the figures were streamed (the whole series at once)."""
    count = len(y)
    if count <= max(limit, 2 * buckets):
        return t, y
    size = count // buckets
    whole = buckets * size
    runs = y[:whole].reshape(buckets, size)
    finite = ~np.isnan(runs)
    low = np.where(finite, runs, np.inf).argmin(axis=1)
    high = np.where(finite, runs, -np.inf).argmax(axis=1)
    first, second = np.minimum(low, high), np.maximum(low, high)
    starts = np.arange(buckets) * size
    index = np.concatenate([np.stack([starts + first, starts + second], axis=1).ravel(),
                            np.arange(whole, count)])
    return t[index], y[index]


def test_the_figures_points_from_blocks_equal_the_envelope_of_the_whole_series():
    rng = np.random.default_rng(0)
    for count in (50, 100_001, 250_007):
        data = rng.standard_normal((count, 4))
        data[:, 0] = np.arange(count) * 0.001
        data[rng.integers(0, count, 50), 1] = np.nan       # gaps
        data[1000:5000, 2] = np.nan                        # a bucket of NaN only
        data[:, 3] = np.round(data[:, 3])                  # ties: the first one is kept
        for largest in (count, 4096, 3000):
            series = Envelopes(count, 4)
            for start, stop in pieces(rng, count, largest):
                series.add(start, data[start:stop])
            for j in (1, 2, 3):
                want = reference_envelope(data[:, 0], data[:, j])
                got = series.points(j)
                assert np.array_equal(got[0], want[0], equal_nan=True)
                assert np.array_equal(got[1], want[1], equal_nan=True), (count, largest, j)
                assert np.array_equal(envelope(data[:, 0], data[:, j])[1], want[1],
                                      equal_nan=True)


def reference_filled(x, applied, internals, truth):
    """The real-time gap filling as the recorder did it row by row before (whole arrays);
    the truth, which may be absent, is carried forward without counting as a gap."""
    x, applied, internals, truth = x.copy(), applied.copy(), internals.copy(), truth.copy()
    rows, gaps, first_gap = len(x), 0, None
    for k in range(rows):
        missing = False
        if k > 0 and np.isnan(truth[k]).any():
            truth[k] = truth[k - 1]
        for table in (x, applied, internals):
            if np.isnan(table[k]).any():
                missing = True
                if k > 0:
                    table[k] = table[k - 1]
        gaps += missing
        if missing and first_gap is None:
            first_gap = k
    first = [np.flatnonzero(~np.isnan(t).any(axis=1)) for t in (x, applied, internals)]
    start = max(int(f[0]) for f in first)
    for table in (x, applied, internals, truth):
        table[:start] = table[start]
    return x, applied, internals, truth, gaps, first_gap


@pytest.mark.slow
@pytest.mark.parametrize("spill", [False, True])
def test_the_recorders_trajectory_joins_and_fills_its_tables_as_before(tmp_path, ros_context,
                                                                       spill):
    from dosc_ros.ros.messages import applied_fields, internals_fields, make_array_message
    from dosc_ros.ros.recorder import Recorder

    n, rows, dt = 3, 3 * CHUNK_ROWS + 17, 0.001
    rng = np.random.default_rng(11)

    def truth_of(t, x, v, u):   # any function of the sample: the recorder computes it
        return [t + x[0], v * u, x[2] - v]

    recorder = Recorder(n, rows, "realtime", dt=dt, context=ros_context,
                        node_name="fill_recorder", spill=tmp_path if spill else None,
                        truth_of=truth_of)
    labels = internals_fields(n)
    truth = make_array_message(applied_fields(n))
    internals = make_array_message(labels)
    lost_truth = set(rng.integers(0, rows, 300).tolist()) | set(range(0, 40))
    lost_internals = set(rng.integers(0, rows, 300).tolist()) | set(range(5000, 5100))
    try:
        for k in range(rows):
            if k not in lost_truth:
                truth.data = [float(k), k * dt] + rng.standard_normal(n + 1).tolist()
                recorder.on_applied(truth)
            if k not in lost_internals:
                internals.data = [float(k), k * dt] + rng.standard_normal(
                    len(labels) - 2).tolist()
                recorder.on_internals(internals)
        got, gaps = recorder.trajectory(rows, dt, fill_gaps=True)
        x, applied, inner, tr, want_gaps, want_first = reference_filled(
            recorder.x.to_array(rows), recorder.applied.to_array(rows),
            recorder.internals.to_array(rows), recorder.truth.to_array(rows))
        v_at = labels.index("v")
        for k in set(range(rows)) - lost_truth - lost_internals:   # computed where both came
            assert recorder.truth.row(k).tolist() == truth_of(
                k * dt, recorder.x.row(k).tolist(), recorder.internals.row(k)[v_at],
                recorder.applied.row(k)[0])
        col = {name: i for i, name in enumerate(labels)}

        def part(stem):
            return inner[:, [col[f"{stem}{i}"] for i in range(1, n + 1)]]
        want = np.array([[k * dt, *x[k], inner[k, col["yd"]], x[k][0] - inner[k, col["yd"]],
                          inner[k, col["v"]], applied[k, 0], *part("mu")[k], *part("z")[k],
                          *part("Dhat")[k], *tr[k], *part("Wnorm")[k]]
                         for k in range(rows)])
        assert gaps == want_gaps and recorder.first_gap == want_first == 0
        assert got.data.tobytes() == want.tobytes()
        lockstep, _ = recorder.trajectory(30, dt)
        assert len(lockstep) == 30
    finally:
        recorder.close_records()
        recorder.destroy_node()


# ------------------------------------------------------------------ memory and duration

@pytest.mark.slow
def test_the_peak_memory_of_simulate_does_not_grow_with_the_duration(tmp_path):
    # Example 1 at tau = 0.1 s and dt = 2 ms: 60 s (30000 samples, within the figures'
    # sample-by-sample limit) and 600 s (300000 samples), each with its CSV, figures and
    # bag. Before the streaming, the 600 s run held its record twice (for the figures):
    # about 300000 * 184 * 2 = 110 MB more than the short one, a ratio near 1.9 over a
    # base of ~120 MB. The bound below (1.25) is generous and still far under that.
    peaks = {}
    for duration in (60, 600):
        out = tmp_path / f"run{duration}"
        args = ("simulate", "--example", 1, "--tau", 0.1, "--dt", 0.002,
                "--duration", duration, "--out", out)
        proc = subprocess.Popen(command(*args), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, cwd=REPO,
                                env={**os.environ, "MPLBACKEND": "Agg"})
        try:
            _, status, usage = os.wait4(proc.pid, 0)
        finally:
            if proc.returncode is None and os.path.exists(f"/proc/{proc.pid}"):
                proc.kill()
        stderr = proc.stderr.read().decode()
        proc.stdout.close()
        proc.stderr.close()
        assert os.waitstatus_to_exitcode(status) == 0, stderr
        assert (out / "bag" / "bag.mcap").is_file() and (out / "tracking.png").is_file()
        peaks[duration] = usage.ru_maxrss * 1024
    print(f"peak RSS: 60 s {peaks[60] / 1e6:.1f} MB, 600 s {peaks[600] / 1e6:.1f} MB, "
          f"ratio {peaks[600] / peaks[60]:.3f}")
    assert peaks[600] < 1.25 * peaks[60], peaks


def test_the_memory_check_is_of_the_working_set_and_the_disk_check_of_every_file(tmp_path):
    from dosc_ros.commands.outputs import disk_needs, working_set_bytes
    from dosc_ros.commands.run import record_bytes_per_sample

    # A working set of under a gigabyte, whatever the duration: nothing per sample.
    assert working_set_bytes(25) < 1e9
    assert working_set_bytes(25, figures=False) == 4 * RESIDENT_CHUNKS * CHUNK_ROWS * 8 * 25
    day = 86_400_000
    needs = disk_needs(day, 3)
    assert needs["the working record"] == day * 8 * 23
    assert disk_needs(day, 3, records=record_bytes_per_sample(3))["the working record"] \
        == day * record_bytes_per_sample(3)
    with pytest.raises(OutputError, match="needs about .* the bag about .* the working "
                                          "record about"):
        claim_out_dir(tmp_path / "big", csv_bytes=10 ** 15, other_bytes=needs)
    release_out_dirs()


# ------------------------------------------------------------------ one command per folder

def held_open(folder: Path):
    """A ``simulate`` into ``folder`` that runs for a while, once it holds the folder's lock."""
    proc = subprocess.Popen(command("simulate", "--example", 1, "--tau", 0.1, "--duration",
                                    600, "--no-bag", "--out", folder),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=REPO, env={**os.environ, "MPLBACKEND": "Agg"})
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        lock = folder / LOCK_NAME
        if lock.is_file() and lock.read_text().startswith(str(proc.pid)):
            return proc
        time.sleep(0.05)
    proc.kill()
    proc.communicate()
    pytest.fail("simulate did not take the folder's lock within 60 s")


@pytest.mark.slow
def test_a_second_command_into_a_folder_in_use_is_refused_and_touches_nothing(tmp_path,
                                                                              ros_domain):
    folder = tmp_path / "out"
    first = held_open(folder)
    try:
        # Stopped while the others try: it holds its lock all the same (a process, alive,
        # with the folder's lock file locked), and burns no core for the test's length.
        first.send_signal(signal.SIGSTOP)
        # The first command's own write probe comes and goes while it starts: not the
        # second command's doing, so it is left out of both listings.
        def listing():
            return sorted(p.name for p in folder.iterdir() if p.name != PROBE_NAME)
        before = listing()
        for args in (("simulate", "--example", 2, "--duration", 0.05, "--overwrite"),
                     ("run", "--example", 2, "--duration", 0.05, "--overwrite"),
                     ("sweep", "--example", 2, "--duration", 0.05, "--taus", 0.1, "--jobs", 1)):
            proc = dosc_ros(*args, "--out", folder, timeout=120)
            lines = error_lines(proc)
            assert proc.returncode == 2, proc.stderr
            assert len(lines) == 1 and str(folder) in lines[0], proc.stderr
            assert f"in use by another dosc-ros command (pid {first.pid}, dosc-ros " \
                   f"simulate)" in lines[0], lines
            assert listing() == before
        assert first.poll() is None            # the first is still there, not ended
    finally:
        first.send_signal(signal.SIGCONT)
        first.send_signal(signal.SIGINT)
        out, err = first.communicate(timeout=120)
    assert first.returncode == 130, err
    assert not (folder / LOCK_NAME).exists()    # removed when the command ended
    again = dosc_ros("simulate", "--example", 2, "--duration", 0.05, "--overwrite",
                     "--no-bag", "--out", folder)
    assert again.returncode == 0, again.stderr
    assert not (folder / LOCK_NAME).exists()


@pytest.mark.slow
def test_a_lock_held_by_another_process_refuses_then_a_stale_lock_file_is_taken_over(tmp_path):
    folder = tmp_path / "out"
    folder.mkdir()
    holder = FolderLock(folder, "a test")
    holder.acquire()
    try:
        proc = dosc_ros("simulate", "--example", 2, "--duration", 0.05, "--out", folder)
        assert proc.returncode == 2
        assert error_lines(proc) == [
            f"dosc-ros simulate: error: --out: '{folder}' is in use by another dosc-ros "
            f"command (pid {os.getpid()}, a test); wait until it ends or choose another "
            "folder"]
        assert sorted(p.name for p in folder.iterdir()) == [LOCK_NAME]
    finally:
        holder.release()
    # A killed command leaves its lock file, unlocked: not another run's file, taken over.
    # So do its scratch folders (run's node records, a bag being written): removed.
    (folder / LOCK_NAME).write_text("999999999 dosc-ros simulate\n")
    (folder / ".dosc-work-abc").mkdir()
    (folder / ".dosc-work-abc" / "internals.f64").write_bytes(b"\0" * 64)
    (folder / ".bag.writing").mkdir()
    assert previous_run_files(folder) == []
    proc = dosc_ros("simulate", "--example", 2, "--duration", 0.05, "--no-bag",
                    "--out", folder)
    assert proc.returncode == 0, proc.stderr
    assert not (folder / LOCK_NAME).exists()
    assert not (folder / ".dosc-work-abc").exists() and not (folder / ".bag.writing").exists()
