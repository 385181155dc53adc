"""``scripts/test.sh``'s two passes (``conftest.py``): ``DOSC_TEST_PASS`` splits the tests
into those marked ``serial`` and the rest, the passes gather the modules they imported,
and an xdist worker holds a ROS domain of its own."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import conftest
import pytest

HERE = Path(__file__).resolve().parent


def _collected(which: str | None, *args) -> subprocess.CompletedProcess:
    # A pytest of its own: not a pass of scripts/test.sh, nor an xdist worker.
    env = {k: v for k, v in os.environ.items()
           if k not in (conftest.PASS_ENV, conftest.IMPORTS_ENV)
           and not k.startswith("PYTEST_XDIST_")}
    if which is not None:
        env[conftest.PASS_ENV] = which
    return subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q",
                           "-p", "no:cacheprovider", *args], cwd=HERE.parent, env=env,
                          capture_output=True, text=True, timeout=120)


def _ids(done: subprocess.CompletedProcess) -> set[str]:
    return {line for line in done.stdout.splitlines() if "::" in line}


def test_the_passes_split_the_tests_by_the_serial_mark():
    target = str(HERE / "test_machine.py")
    every, parallel, serial = (_ids(_collected(which, target))
                               for which in (None, "parallel", "serial"))
    assert serial == {"test/test_machine.py::"
                      "test_the_probes_run_one_per_cpu_and_report_their_wakeups"}, serial
    assert parallel and not parallel & serial and parallel | serial == every


def test_an_unknown_pass_is_refused_naming_the_variable():
    done = _collected("both", str(HERE / "test_machine.py"))
    assert done.returncode == pytest.ExitCode.USAGE_ERROR, done.stdout + done.stderr
    assert "DOSC_TEST_PASS: expected one of parallel, serial, got 'both'" in done.stderr


def test_the_serial_pass_checks_the_union_of_both_passes_imports(tmp_path):
    path = str(tmp_path / "imports.json")
    first = {"dosc_ros", "dosc_ros.core.plants"}
    # The parallel pass records and leaves the check to the serial pass.
    assert not conftest._gather_passes(SimpleNamespace(testscollected=40), first,
                                       "parallel", path)
    second = {"dosc_ros", "dosc_ros.cli"}
    # The serial pass (even one that selected no test) checks the union.
    assert conftest._gather_passes(SimpleNamespace(testscollected=0), second, "serial", path)
    assert second == {"dosc_ros", "dosc_ros.cli", "dosc_ros.core.plants"}
    gathered = json.loads(Path(path).read_text())
    assert gathered["collected"] == {"parallel": 40, "serial": 0}
    assert isinstance(gathered["serial_files"], list)   # the parallel pass's, kept
    # Without a parallel pass over the whole folder before it, nothing is checked.
    assert not conftest._gather_passes(SimpleNamespace(testscollected=3), set(), "serial",
                                       str(tmp_path / "none.json"))


def test_an_xdist_worker_holds_a_domain_of_its_own_for_its_life():
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        assert conftest._worker_domain == []
        return
    domain_id, _ = conftest._worker_domain
    assert os.environ["ROS_DOMAIN_ID"] == str(domain_id) and domain_id in conftest.DOMAIN_IDS
    with pytest.raises(RuntimeError, match="no free ROS_DOMAIN_ID"):
        conftest.claim_domain_id([domain_id])      # held: no other claim gets it
