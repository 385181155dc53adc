"""The two-host commands of docs/ros.md ("Across machines"), run exactly as written, one
host per network namespace (issue 22 item 8).

The namespaces get the docs' own addresses (10.0.0.1, 10.0.0.2) on a private veth pair,
so the ``export`` lines hold as written; ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4`` keeps the
"hosts" from sharing memory (two machines could not). Needs root and ``ip netns``.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")

from dosc_ros.core.config import example_config_path, load_suite_params  # noqa: E402
from dosc_ros.core.recording import read_csv  # noqa: E402
from dosc_ros.core.simulator import simulate  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]
DOCS = Path(__file__).resolve().parents[1] / "docs" / "ros.md"


def ip(*args, netns=None):
    command = ["ip", *(["netns", "exec", netns, "ip"] if netns else []), *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=30)


def documented_hosts() -> dict:
    """``{"A": (address, [lines]), "B": ...}``: the first sh block of "Across machines"."""
    text = DOCS.read_text(encoding="utf-8").split("## Across machines", 1)[1]
    block = re.search(r"```sh\n(.*?)```", text, re.S).group(1)
    hosts, current = {}, None
    for line in block.splitlines():
        heading = re.match(r"# host (\w) \(([\d.]+)\)", line)
        if heading:
            current = heading.group(1)
            hosts[current] = (heading.group(2), [])
        elif line.strip() and current is not None:
            hosts[current][1].append(line)
    assert set(hosts) == {"A", "B"}, block
    return hosts


@pytest.fixture
def docs_hosts():
    if shutil.which("ip") is None:
        pytest.skip("no `ip` command")
    hosts = documented_hosts()
    tag = f"{os.getpid() % 100000}"
    names = {side: (f"doscd{side.lower()}{tag}", address, f"vd{side.lower()}{tag}")
             for side, (address, _) in hosts.items()}
    made = []
    try:
        for netns, _, _ in names.values():
            done = ip("netns", "add", netns)
            if done.returncode != 0:
                pytest.skip(f"`ip netns add` not permitted here: {done.stderr.strip()}")
            made.append(netns)
        steps = [ip("link", "add", names["A"][2], "type", "veth", "peer", "name",
                    names["B"][2])]
        for netns, address, veth in names.values():
            steps += [ip("link", "set", veth, "netns", netns),
                      ip("addr", "add", f"{address}/30", "dev", veth, netns=netns),
                      ip("link", "set", veth, "up", netns=netns),
                      ip("link", "set", "lo", "up", netns=netns),
                      ip("route", "add", "224.0.0.0/4", "dev", veth, netns=netns)]
        failed = [s for s in steps if s.returncode != 0]
        assert not failed, [(s.args, s.stderr) for s in failed]
        yield {side: (names[side][0], lines) for side, (_, lines) in hosts.items()}
    finally:
        for netns in made:
            ip("netns", "del", netns)


def test_the_documented_two_host_commands_work_as_written(docs_hosts, tmp_path):
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}",
           "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4", "MPLBACKEND": "Agg"}
    procs = {}
    try:
        for side, (netns, lines) in docs_hosts.items():
            procs[side] = subprocess.Popen(
                ["ip", "netns", "exec", netns, "bash", "-e", "-c", "\n".join(lines)],
                cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                text=True)
        said = {side: proc.communicate(timeout=560) for side, proc in procs.items()}
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.communicate(timeout=30)
    for side, proc in procs.items():
        assert proc.returncode == 0, (side, said[side][1][-3000:])
    outs = {side: tmp_path / "results" / f"host_{side.lower()}" for side in procs}
    run_ids = {json.loads((out / "summary.json").read_text())["run_id"]
               for out in outs.values()}
    assert len(run_ids) == 1, run_ids
    command = " ".join(docs_hosts["A"][1][-1].split()[1:])
    assert "--example 1 --tau 0.1" in command    # what the reference below simulates
    reference = simulate(load_suite_params(example_config_path(1),
                                           {"tau.offset": 0.1})).trajectory.data
    for side, out in outs.items():
        _, data = read_csv(out / "trajectory.csv")
        assert np.array_equal(data, reference), side
    print("docs two hosts: " + "; ".join(
        f"{side}: {said[side][0].strip().splitlines()[-1]}" for side in procs))
