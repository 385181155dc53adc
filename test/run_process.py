"""Helpers of the tests that drive a ``dosc-ros run`` process: its stderr read up to a line,
its nodes' pids, and a real-time run with one node stalled.

A stall is the node's process stopped (``SIGSTOP``) for a while, then resumed
(``SIGCONT``), as a machine that does not schedule it would do: ``test_faults_stops.py``
checks the run's warning and quality after one, ``test_bag.py`` what its bag holds.
:func:`read_until` serves the signal tests of ``test_outputs.py`` too.
"""

from __future__ import annotations

import contextlib
import os
import re
import selectors
import signal
import subprocess
import sys
import time


def read_until(proc, needle: str, timeout: float) -> str:
    """``proc``'s stderr lines until one holds ``needle`` (or ``timeout`` s, or its end)."""
    selector = selectors.DefaultSelector()
    selector.register(proc.stderr, selectors.EVENT_READ)
    seen = ""
    deadline = time.monotonic() + timeout
    try:
        while needle not in seen and time.monotonic() < deadline and proc.poll() is None:
            if selector.select(timeout=0.5):
                line = proc.stderr.readline()
                if not line:
                    break
                seen += line
    finally:
        selector.close()
    return seen


def node_pids(said: str) -> dict[str, int]:
    """``{role: pid}`` of the nodes named by a run's ``started ... (pids {...})`` line."""
    return {role: int(pid) for role, pid in re.findall(r"'(\w+)': (\d+)", said)}


def run_with_a_stall(out, *, duration: float, stall: float, after: float = 0.0,
                     role: str = "actuator", options=()) -> tuple[int, str]:
    """Run Example 1 in real time (tau = 0.1 s, ``duration`` s, no figures, ``options``)
    into ``out``; ``after`` s past its ``loop started``, stop the node ``role`` for ``stall``
    s and resume it. Returns the run's exit code and its whole stderr.

    Every wait is bounded (90 s to start, 120 s to end); the node is resumed and the run
    killed on the way out whatever happened.
    """
    command = [sys.executable, "-m", "dosc_ros.cli", "run", "--example", "1", "--tau", "0.1",
               "--mode", "realtime", "--duration", str(duration), "--no-figures", *options,
               "--out", str(out)]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    pid = None
    try:
        said = read_until(proc, "loop started", 90.0)
        assert "loop started" in said, said
        pid = node_pids(said)[role]
        time.sleep(after)          # into the run (the fault's place, not a wait for a state)
        os.kill(pid, signal.SIGSTOP)
        time.sleep(stall)          # the fault itself: a stall of the node
        os.kill(pid, signal.SIGCONT)
        _, rest = proc.communicate(timeout=120)
    finally:
        if pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGCONT)
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=30)
    return proc.returncode, said + rest
