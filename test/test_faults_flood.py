"""A flood of another run's messages on the loop topics does not stall a lock-step run
(issue 22 item 4): a short ``bench flood`` (3 s of Example 1 under 2000 msg/s from another
process) finishes, its ``trajectory.csv`` byte for byte ``simulate``'s, and
``summary.json`` counts the flood's messages the recorder's watch saw (``foreign_seen``)
while the nodes, whose loop readers the run-id filter keeps them out of, count none."""

from __future__ import annotations

import argparse
import os

import pytest

pytest.importorskip("rclpy")

from dosc_ros.benchmarks import flood_bench  # noqa: E402
from dosc_ros.ros.run_filter import LOOP_TOPICS  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_a_run_under_a_flood_of_foreign_messages_finishes_equal_to_simulate(
        ros_domain, tmp_path):
    parser = argparse.ArgumentParser()
    flood_bench.add_arguments(parser)
    args = parser.parse_args(["--duration", "3", "--rate", "2000", "--flood-seconds", "120"])
    report = flood_bench.flood_run(args, tmp_path, dict(os.environ))
    summary, flood = report["summary"], report["flood"]
    assert report["exit"] == 0 and summary["outcome"] == "finished", report["run_err"]
    assert report["equal"], "trajectory.csv must be simulate's byte for byte"
    assert flood["sent"] >= 1000, flood   # the flood ran through the loop, not after it
    seen = summary["foreign_seen"]
    assert seen["filtered"] is True
    assert 0 < seen["total"] <= flood["sent"], (seen, flood)
    assert all(seen["by_topic"][topic] > 0 for topic in LOOP_TOPICS), seen
    assert all(not (counts or {}).get("foreign")
               for counts in summary["rejected"].values()), summary["rejected"]
