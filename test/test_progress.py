"""Progress on a terminal: simulated time, rate and ETA; nothing when not a terminal.

The commands run as a user would start them, with stderr on a pseudo-terminal (the
bar) or on a pipe (no bar).
"""

from __future__ import annotations

import fcntl
import io
import os
import pty
import struct
import subprocess
import sys
import termios

import pytest

from dosc_ros.commands.progress import SimTimeProgress


def run_on_terminal(args, timeout=120):
    """Run ``args`` with stdout and stderr on a pseudo-terminal; return (code, screen text)."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))   # 100 columns
    proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=slave, stderr=slave)
    os.close(slave)
    chunks = []
    try:
        while True:
            try:
                data = os.read(master, 65536)
            except OSError:   # EIO: the child closed the terminal
                break
            if not data:
                break
            chunks.append(data)
        code = proc.wait(timeout=timeout)
    finally:
        os.close(master)
        if proc.poll() is None:
            proc.kill()
    return code, b"".join(chunks).decode(errors="replace")


SIMULATE = [sys.executable, "-m", "dosc_ros.cli", "simulate", "--example", "1", "--tau", "0.1",
            "--duration", "3", "--no-figures", "--no-bag"]


def test_simulate_on_a_terminal_shows_simulated_time_rate_and_eta(tmp_path):
    code, screen = run_on_terminal([*SIMULATE, "--out", str(tmp_path)])
    assert code == 0, screen
    assert "simulate example 1:" in screen and "/3.0 sim-s" in screen, screen
    assert "sim-s/s]" in screen and "<" in screen, screen   # rate and [elapsed<remaining]
    assert "100%" in screen


def test_simulate_into_a_pipe_shows_no_bar(tmp_path):
    done = subprocess.run([*SIMULATE, "--out", str(tmp_path)], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert "sim-s" not in done.stderr + done.stdout


def test_the_bar_counts_simulated_seconds():
    stream = io.StringIO()
    progress = SimTimeProgress("x", duration=2.0, dt=0.001, stream=stream, force=True)
    for k in range(0, 2001, 100):
        progress(k, 2000)
    progress.close()
    assert "2.0/2.0 sim-s" in stream.getvalue()
    quiet = io.StringIO()
    silent = SimTimeProgress("x", duration=2.0, dt=0.001, stream=quiet)   # not a terminal
    silent(1000, 2000)
    silent.close()
    assert quiet.getvalue() == ""


@pytest.mark.slow
@pytest.mark.ros
def test_run_on_a_terminal_shows_the_bar(ros_domain, tmp_path):
    pytest.importorskip("rclpy")
    code, screen = run_on_terminal([sys.executable, "-m", "dosc_ros.cli", "run", "--example",
                                    "1", "--tau", "0.1", "--duration", "0.5", "--no-figures",
                                    "--no-bag", "--out", str(tmp_path)], timeout=180)
    assert code == 0, screen
    assert "run lockstep:" in screen and "/0.5 sim-s" in screen, screen
