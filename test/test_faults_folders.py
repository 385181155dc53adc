"""Issue 22: output folders holding other people's files (symlinks at the lock, the
temporaries and the outputs), ``record`` into a used folder, misleading lines."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from dosc_ros.commands.outputs import LOCK_NAME, OutputError, claim_out_dir, release_out_dirs
from dosc_ros.core.config import example_config_path, load_suite_params

REPO = Path(__file__).resolve().parents[1]


def dosc_ros(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "dosc_ros.cli", *[str(a) for a in args]],
                          capture_output=True, text=True, timeout=timeout, cwd=REPO,
                          env={**os.environ, "MPLBACKEND": "Agg"})


def error_lines(proc):
    return [line for line in proc.stderr.splitlines() if line.strip()]


def users_file(tmp_path) -> Path:
    victim = tmp_path / "precious.txt"
    victim.write_text("the user's own data\n")
    return victim


# ------------------------------------------------------------------ item 2: symlinks
def test_a_symlinked_lock_is_refused_and_its_target_kept(tmp_path):
    victim = users_file(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / LOCK_NAME).symlink_to(victim)
    proc = dosc_ros("simulate", "--example", 1, "--duration", 0.01, "--out", out)
    assert proc.returncode == 2, proc.stderr
    lines = error_lines(proc)
    assert len(lines) == 1 and LOCK_NAME in lines[0] and "symlink" in lines[0], proc.stderr
    assert victim.read_text() == "the user's own data\n"
    assert (out / LOCK_NAME).is_symlink()            # left for the user to look at


def test_a_dangling_symlinked_lock_creates_nothing(tmp_path):
    target = tmp_path / "elsewhere" / "created-by-the-lock"
    target.parent.mkdir()
    out = tmp_path / "out"
    out.mkdir()
    (out / LOCK_NAME).symlink_to(target)
    with pytest.raises(OutputError, match="symlink"):
        claim_out_dir(out)
    release_out_dirs()
    assert not target.exists()


def test_symlinks_at_the_temporary_and_output_names_are_never_written_through(tmp_path):
    victim = users_file(tmp_path)
    dangling = tmp_path / "nowhere" / "made-by-a-write"
    dangling.parent.mkdir()
    out = tmp_path / "out"
    out.mkdir()
    for name in ("trajectory.csv.tmp", "summary.json.tmp", "tracking.png.tmp",
                 "ros_params.yaml.tmp", ".dosc-write-probe.tmp"):
        (out / name).symlink_to(victim)
    (out / "summary.json").symlink_to(dangling)       # a dangling link at an output name
    proc = dosc_ros("simulate", "--example", 1, "--duration", 0.02, "--out", out,
                    "--overwrite")   # the .tmp links count as an earlier run's leftovers
    assert proc.returncode == 0, proc.stderr
    assert victim.read_text() == "the user's own data\n"
    assert not dangling.exists()
    for name in ("trajectory.csv", "summary.json", "tracking.png"):
        assert (out / name).is_file() and not (out / name).is_symlink(), name
    assert json.loads((out / "summary.json").read_text())["steps"] == 20
    assert not list(out.glob("*.tmp"))


def test_each_writer_replaces_a_symlink_at_its_temporary_name_never_its_target(tmp_path):
    """Below the command's clean-up: the writers themselves (O_EXCL | O_NOFOLLOW)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dosc_ros.commands.outputs import PROBE_NAME, probe
    from dosc_ros.core.config import write_params_file
    from dosc_ros.core.recording import write_atomically
    from dosc_ros.plotting import save_png
    from dosc_ros.ros.processes import write_params_file as write_node_params

    victim = users_file(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    links = {"a.txt.tmp", "fig.png.tmp", "p.yaml.tmp", PROBE_NAME, "nodes.yaml"}
    for name in links:
        (out / name).symlink_to(victim)
    write_atomically(out / "a.txt", lambda stream: stream.write("new"))
    save_png(plt.figure(), out / "fig.png", dpi=10)
    write_params_file(out / "p.yaml", {"dt": 0.001})
    write_node_params(out / "nodes.yaml", load_suite_params(example_config_path(1), {}))
    probe(out)
    assert victim.read_text() == "the user's own data\n"
    assert (out / "a.txt").read_text() == "new"
    for name in ("a.txt", "fig.png", "p.yaml", "nodes.yaml"):
        assert (out / name).is_file() and not (out / name).is_symlink(), name
    assert not [p.name for p in out.iterdir() if p.is_symlink()]


# ------------------------------------------------------------------ item 6: record's folder
def old_run_folder(tmp_path) -> Path:
    out = tmp_path / "record"
    first = dosc_ros("simulate", "--example", 2, "--duration", 0.02, "--out", out)
    assert first.returncode == 0, first.stderr
    return out


@pytest.mark.ros
@pytest.mark.slow
def test_record_into_a_folder_of_another_run_is_refused_then_cleared_with_overwrite(tmp_path):
    from dosc_ros.plotting import RUN_FIGURES

    out = old_run_folder(tmp_path)
    before = (out / "trajectory.csv").read_bytes()
    refused = dosc_ros("record", "--out", out, "--timeout", 1)
    lines = error_lines(refused)
    assert refused.returncode == 2 and len(lines) == 1, refused.stderr
    assert "holds another run's files" in lines[0] and "--overwrite" in lines[0]
    assert (out / "trajectory.csv").read_bytes() == before
    assert all((out / name).is_file() for name in RUN_FIGURES)
    # --overwrite clears them before the suite is looked for (none runs here).
    cleared = dosc_ros("record", "--out", out, "--timeout", 1, "--overwrite")
    assert "removed 12 file(s) of the earlier run" in cleared.stderr, cleared.stderr
    assert "no parameter services of /dosc/plant" in cleared.stderr, cleared.stderr
    assert not any((out / name).exists() for name in RUN_FIGURES + ("trajectory.csv",))


def test_no_figures_keeps_no_room_for_figures_in_the_disk_check(tmp_path, monkeypatch):
    """Issue 22 item 13: with --no-figures the disk check reserved room for them anyway."""
    import collections

    from dosc_ros.commands import outputs

    usage = collections.namedtuple("usage", "total used free")
    monkeypatch.setattr(outputs.shutil, "disk_usage",
                        lambda path: usage(10 ** 9, 0, 1000 + 10))   # the trajectory's room
    with pytest.raises(OutputError, match="the figures about 0.4 MB"):
        outputs.check_disk(tmp_path, csv_bytes=1000)
    outputs.check_disk(tmp_path, csv_bytes=1000, figures=False)
    with pytest.raises(OutputError, match=r"\(no figures\)"):
        outputs.check_disk(tmp_path, csv_bytes=2000, figures=False)


def test_symlinks_at_the_bag_folders_are_replaced_not_followed(tmp_path):
    """The bag's staging folder and ``bag/`` itself planted as links to a user's folder."""
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "keep.txt").write_text("mine")
    out = tmp_path / "out"
    out.mkdir()
    (out / ".bag.writing").symlink_to(mine)
    (out / "bag").symlink_to(mine)
    proc = dosc_ros("simulate", "--example", 1, "--duration", 0.02, "--out", out,
                    "--no-figures")
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in mine.iterdir()) == ["keep.txt"]
    assert (out / "bag").is_dir() and not (out / "bag").is_symlink()
    assert (out / "bag" / "metadata.yaml").is_file()
