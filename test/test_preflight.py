"""How `run` finds another suite on its ROS domain and namespace before it starts nodes.

On this host, the suite lock (``commands/suite_lock.py``): certain and instant, however
slow DDS discovery is (a look at the graph of a fixed second missed a running suite in a
CI run). Another host's suite: the look at the graph (``commands/preflight.py``).
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from dosc_ros.commands import suite_lock as lock_module

rclpy = pytest.importorskip("rclpy")

from rclpy.node import Node  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from dosc_ros.commands.preflight import preflight  # noqa: E402
from dosc_ros.commands.session import ros_context as new_context  # noqa: E402

HOLD = """
import sys
from pathlib import Path
from dosc_ros.commands import suite_lock as lock_module
lock_module.LOCK_DIR = Path(sys.argv[3])
with lock_module.suite_lock(sys.argv[1], sys.argv[2], "held by a test") as holder:
    print("held" if holder is None else "refused " + holder, flush=True)
    sys.stdin.read()
"""


@pytest.fixture
def lock_dir(tmp_path, monkeypatch):
    folder = tmp_path / "locks"
    monkeypatch.setattr(lock_module, "LOCK_DIR", folder)
    return folder


def test_the_second_holder_of_a_domain_and_namespace_is_told_the_first(lock_dir):
    with lock_module.suite_lock("7", "/dosc", "run id a") as first:
        assert first is None
        with lock_module.suite_lock("7", "/dosc", "run id b") as second:
            assert second == f"pid {os.getpid()}, run id a"
        # Another domain or namespace is another suite's lock.
        with lock_module.suite_lock("8", "/dosc", "c") as other_domain, \
                lock_module.suite_lock("7", "/lab", "d") as other_namespace:
            assert other_domain is None and other_namespace is None
    with lock_module.suite_lock("7", "/dosc", "run id e") as after:
        assert after is None, "the lock was not released"
    assert oct(lock_dir.stat().st_mode & 0o7777) == oct(0o1777)


def test_a_lock_is_dropped_when_its_holder_is_killed(lock_dir):
    holder = subprocess.Popen([sys.executable, "-c", HOLD, "3", "/dosc", str(lock_dir)],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with lock_module.suite_lock("3", "/dosc", "x") as taken:
            assert taken == f"pid {holder.pid}, held by a test"
        holder.kill()
        holder.wait(10)
        with lock_module.suite_lock("3", "/dosc", "x") as taken:
            assert taken is None
    finally:
        holder.kill()
        holder.wait(10)


def test_a_symlink_in_the_lock_folder_is_not_followed(lock_dir, tmp_path):
    lock_dir.mkdir(mode=0o1777)
    target = tmp_path / "users_file"
    target.write_text("keep me\n")
    path = lock_module.lock_path("4", "/dosc")
    (lock_dir / path.name).symlink_to(target)
    with pytest.raises(lock_module.SuiteLockUnavailable):
        with lock_module.suite_lock("4", "/dosc", "x"):
            pass
    assert target.read_text() == "keep me\n"


@pytest.mark.ros
def test_the_graph_look_finds_a_suite_node_or_a_publisher_on_a_suite_topic(
        ros_context, ros_executor):
    with new_context() as other:        # a DDS participant of its own, as another host's
        plant = Node("plant", namespace="/dosc", context=other)
        stranger = Node("stranger", namespace="/elsewhere", context=other)
        publisher = stranger.create_publisher(Float64MultiArray, "/lab/plant/state", 1)
        try:
            assert "node /dosc/plant" in preflight(ros_context, ros_executor, "/dosc", "a")
            assert preflight(ros_context, ros_executor, "/lab", "b") \
                == ["a publisher on /lab/plant/state"]
            # Another namespace of the same domain is not another suite of this one's.
            assert preflight(ros_context, ros_executor, "/other", "c") == []
        finally:
            stranger.destroy_publisher(publisher)
            stranger.destroy_node()
            plant.destroy_node()
