"""``scripts/main.sh`` and ``scripts/test.sh`` (issue 25, item 6): the first line names the
ROS domain (the one set, else a random one), and main.sh writes each delay to its own
folder (``main`` for the default, ``main-tau<tau>`` with ``--tau``)."""

from __future__ import annotations

import json
import os
import re
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def first_line(stderr: str) -> str:
    return next(line for line in stderr.splitlines() if line.strip())


@pytest.mark.slow
@pytest.mark.ros
def test_main_writes_each_tau_to_its_own_folder_and_names_the_domain(ros_domain, tmp_path):
    env = {**os.environ, "DOSC_RESULTS": str(tmp_path)}
    runs = {}
    for extra, folder in (([], "main"), (["--tau", "0.2"], "main-tau0.2")):
        done = subprocess.run(["bash", "scripts/main.sh", *extra, "--duration", "0.05",
                               "--no-figures", "--no-bag"], cwd=REPO, env=env,
                              capture_output=True, text=True, timeout=240)
        assert done.returncode == 0, done.stderr
        assert first_line(done.stderr) == (f"[main] ROS_DOMAIN_ID={ros_domain} (set in the "
                                           f"environment), writing {tmp_path}/{folder}")
        runs[folder] = json.loads((tmp_path / folder / "summary.json").read_text())
    assert runs["main"]["tau"] == 0.1 and runs["main-tau0.2"]["tau"] == 0.2
    assert all(summary["ros_domain_id"] == ros_domain for summary in runs.values())


@pytest.mark.slow
def test_test_script_says_a_random_domain_first(tmp_path):
    env = {key: value for key, value in os.environ.items() if key != "ROS_DOMAIN_ID"}
    done = subprocess.run(["bash", "scripts/test.sh", "--collect-only", "-q",
                           "test/test_layering.py"], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr
    match = re.fullmatch(r"\[test\] ROS_DOMAIN_ID=(\d+) \(random, none was set\) "
                         r"ROS_AUTOMATIC_DISCOVERY_RANGE=\w+", first_line(done.stderr))
    assert match and 1 <= int(match.group(1)) <= 100, done.stderr
