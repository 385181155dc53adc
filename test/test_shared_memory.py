"""Stale Fast DDS shared-memory files: found only when unused and old, removed on request."""

from __future__ import annotations

import mmap
import os
import subprocess
import sys

import pytest

from dosc_ros.commands import preflight
from dosc_ros.ros.shared_memory import (
    SHM_DIR, StaleFiles, file_key, files_in_use, remove, stale_files)

OLD = 3600.0


def make(directory, name, age=OLD, size=16):
    path = directory / name
    path.write_bytes(b"\0" * size)
    when = path.stat().st_mtime - age
    os.utime(path, (when, when))
    return path


def test_only_old_fast_dds_files_that_no_process_uses_are_stale(tmp_path):
    stale = make(tmp_path, "fastdds_0011aabb", size=100)
    stale_el = make(tmp_path, "fastdds_0011aabb_el", size=4)
    make(tmp_path, "fastdds_young", age=0.0)                 # a participant starting up
    opened = make(tmp_path, "sem.fastdds_port7411_mutex")    # held open below
    mapped = make(tmp_path, "fastdds_port7413", size=4096)   # mapped below
    make(tmp_path, "other_program_segment")                  # not Fast DDS's
    with open(opened, "rb"), open(mapped, "r+b") as stream:
        view = mmap.mmap(stream.fileno(), 4096)
        try:
            in_use = files_in_use()
            assert file_key(opened) in in_use and file_key(mapped) in in_use
            found = stale_files(tmp_path, min_age=60.0)
        finally:
            view.close()
    assert found.paths == (stale, stale_el)
    assert found.size == 104
    assert remove(found) == 2
    assert not stale.exists() and not stale_el.exists()
    assert remove(found) == 0      # already gone: skipped
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "fastdds_port7413", "fastdds_young", "other_program_segment",
        "sem.fastdds_port7411_mutex"]


@pytest.mark.ros
@pytest.mark.skipif(not SHM_DIR.is_dir(), reason="no /dev/shm")
def test_files_of_a_live_participant_are_in_use_by_every_spelling_of_the_folder(
        ros_context, tmp_path, monkeypatch):
    """Issue 22 item 3: through a symlink to /dev/shm, or relative to /dev, live files
    were listed as stale (paths compared as spelled); now by device and inode."""
    import rclpy
    from std_msgs.msg import Float64

    from dosc_ros.ros.executors import make_executor, spin_until

    node = rclpy.create_node("shm_probe", context=ros_context)
    executor = make_executor(ros_context)
    try:
        publisher = node.create_publisher(Float64, "shm_probe", 10)
        node.create_subscription(Float64, "shm_probe", lambda msg: None, 10)
        executor.add_node(node)
        spin_until(executor, lambda: publisher.get_subscription_count() > 0, 5.0)
        only_self = tmp_path / "proc"
        only_self.mkdir()
        (only_self / str(os.getpid())).symlink_to(f"/proc/{os.getpid()}")
        ours = files_in_use(only_self)          # what this process's participant maps
        live = {name for name in os.listdir(SHM_DIR)
                if name.startswith(("fastdds_", "sem.fastdds_"))
                and file_key(SHM_DIR / name) in ours}
        if not live:
            pytest.skip("the middleware made no shared-memory files here")
        link = tmp_path / "shm_link"
        link.symlink_to(SHM_DIR)
        monkeypatch.chdir(SHM_DIR.parent)
        stale = {spelling: {path.name for path in stale_files(spelling, min_age=0.0).paths}
                 for spelling in (SHM_DIR, link, type(SHM_DIR)("shm"))}
        # A file this participant maps only for a while (another's port it sent to) may be
        # let go between two looks: judge the files it mapped before and after them all.
        ours = files_in_use(only_self)
        live = {name for name in live if file_key(SHM_DIR / name) in ours}
        assert live, "the participant let go of its own segment while it was alive"
        for spelling, names in stale.items():
            assert not names & live, (spelling, sorted(names & live))
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()


def test_a_symlink_named_like_a_fast_dds_file_is_not_stale(tmp_path):
    victim = make(tmp_path, "users_file")
    (tmp_path / "fastdds_link").symlink_to(victim)
    assert stale_files(tmp_path, min_age=0.0).paths == ()


def test_min_age_is_checked():
    with pytest.raises(ValueError, match="min_age"):
        stale_files(min_age=-1.0)
    with pytest.raises(ValueError, match="min_age"):
        stale_files(min_age=float("nan"))


def test_the_command_lists_then_removes(tmp_path):
    make(tmp_path, "fastdds_dead")
    command = [sys.executable, "-m", "dosc_ros.cli", "clean-shm", "--dir", str(tmp_path)]
    listed = subprocess.run(command + ["--dry-run"], capture_output=True, text=True,
                            timeout=60)
    assert listed.returncode == 0, listed.stderr
    assert str(tmp_path / "fastdds_dead") in listed.stdout
    assert "1 stale Fast DDS files" in listed.stdout and "nothing removed" in listed.stdout
    assert (tmp_path / "fastdds_dead").exists()
    done = subprocess.run(command, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and "removed 1 stale Fast DDS files" in done.stdout
    assert not (tmp_path / "fastdds_dead").exists()
    bad = subprocess.run(command + ["--min-age", "-5"], capture_output=True, text=True,
                         timeout=60)
    assert bad.returncode == 2 and "--min-age" in bad.stderr


def test_a_run_whose_discovery_fails_points_at_stale_files(monkeypatch, tmp_path):
    found = StaleFiles((tmp_path / "fastdds_a", tmp_path / "fastdds_b"), 3 * 2**20)
    monkeypatch.setattr(preflight, "stale_files", lambda: found)
    hint = preflight.stale_shared_memory_hint("discovery incomplete after 30 s: plant/state")
    assert "2 stale Fast DDS shared-memory files in /dev/shm, 3 MiB" in hint
    assert "`dosc-ros clean-shm`" in hint
    assert preflight.stale_shared_memory_hint("controller node exited during start-up: 1") == ""
    monkeypatch.setattr(preflight, "stale_files", lambda: StaleFiles((), 0))
    assert preflight.stale_shared_memory_hint("discovery incomplete after 30 s: x") == ""
