"""Starting the three nodes as child processes and ending every one of them.

Each child runs ``sys.executable -m dosc_ros.nodes.<role>_node --ros-args ...``
in its own process group (so a signal reaches it and anything it spawned),
with its output in ``<out>/logs/<role>.log``, and on Linux with a
parent-death signal so that even a killed entry script leaves no node
behind. :meth:`NodeProcesses.stop` sends SIGINT, waits, then SIGTERM, waits,
then SIGKILL, each wait bounded and shared by all children (a child still starting up,
which ignores SIGINT, gets SIGTERM at once): an early Ctrl-C ends them within a second
or two, not a grace period per child in turn.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import yaml

from ..core.config import node_params
from ..safe_files import open_new_file

from . import scheduling

ROLES = ("plant", "actuator", "controller")


def _die_with_parent() -> None:  # pragma: no cover - runs in the child before exec
    # SIGINT ignored until the node installs its own handler (run_node): a stop that comes
    # while the child still imports would otherwise end it with a KeyboardInterrupt
    # traceback; SIGTERM (sent next) still ends it then.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def node_command(role: str, params_file, namespace: str, extra_ros_args=(),
                 module: str | None = None) -> list[str]:
    """The command line of one node process (``module``: another node in the role's place,
    e.g. ``dosc_ros.nodes.mujoco_plant_node`` for the plant)."""
    args = [sys.executable, "-m", module or f"dosc_ros.nodes.{role}_node", "--ros-args",
            "--params-file", os.fspath(params_file), "-r", f"__ns:={namespace}"]
    if namespace.rstrip("/") != "/dosc":
        # Keep each suite's simulated clock to itself when several share a domain.
        args += ["-r", f"/clock:={namespace.rstrip('/')}/clock"]
    if role in ("plant", "suite"):
        args += ["-p", "autostart:=false"]
    return args + list(extra_ros_args)


def ignores_sigint(pid: int) -> bool:
    """Whether process ``pid`` ignores SIGINT (``SigIgn`` of ``/proc/<pid>/status``)."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("SigIgn:"):
                    return bool(int(line.split()[1], 16) & (1 << (signal.SIGINT - 1)))
    except (OSError, ValueError, IndexError):
        pass
    return False


class NodeProcesses:
    """The node processes of one run: a context manager that starts them and always stops
    them (those started before one that failed to start, too)."""

    def __init__(self, params_file, namespace: str, log_dir, env=None, extra_ros_args=(),
                 roles=ROLES, modules=None):
        self.params_file = Path(params_file)
        #: role -> the node module started in its place; such a node ends by itself after
        #: its run (exit 0 is its end, not a death).
        self.modules = dict(modules or {})
        self.namespace = namespace
        self.log_dir = Path(log_dir)
        self.env = env
        self.extra_ros_args = tuple(extra_ros_args)
        self.roles = tuple(roles)   # ("suite",): the composed suite, one process
        self.procs: dict[str, subprocess.Popen] = {}
        self._logs = []

    def start(self) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        for role in self.roles:
            log = open_new_file(self.log_dir / f"{role}.log", binary=True)
            self._logs.append(log)
            self.procs[role] = subprocess.Popen(
                node_command(role, self.params_file, self.namespace, self.extra_ros_args,
                             self.modules.get(role)),
                stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                env=self.env, start_new_session=True, preexec_fn=_die_with_parent)

    def to_default_class(self) -> None:
        """Every child's threads back in the default scheduling class (see
        :func:`dosc_ros.ros.scheduling.to_default_class`)."""
        for proc in self.procs.values():
            if proc.poll() is None:
                scheduling.to_default_class(proc.pid)

    @property
    def pids(self) -> dict[str, int]:
        return {role: proc.pid for role, proc in self.procs.items()}

    def ended(self):
        """``(role, message)`` of the first child that has exited, else None."""
        for role, proc in self.procs.items():
            code = proc.poll()
            if code == 0 and role in self.modules:
                continue       # a node that ends by itself after its run has ended
            if code is not None:
                how = (f"killed by signal {-code}" if code < 0 else f"exit status {code}")
                return role, f"{how} (log: {self.log_dir / (role + '.log')})"
        return None

    def wait_for(self, role: str, timeout: float) -> int | None:
        """Wait up to ``timeout`` s for the child of ``role`` to exit; its exit code or None."""
        try:
            return self.procs[role].wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, grace: float = 5.0) -> dict[str, int | None]:
        """End every child: SIGINT, then SIGTERM, then SIGKILL; return their exit codes.

        Each step signals all children at once and waits for them together, up to one
        deadline. A child that still ignores SIGINT (it has not installed its handler yet)
        is sent SIGTERM in the first step: it has nothing to finish. Once they have
        ended, a second call only returns the same codes.
        """
        for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
            running = [p for p in self.procs.values() if p.poll() is None]
            if not running:
                break
            for proc in running:
                first = sig
                if sig == signal.SIGINT and ignores_sigint(proc.pid):
                    first = signal.SIGTERM
                try:
                    os.killpg(proc.pid, first)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + wait
            for proc in running:
                try:
                    proc.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
        for log in self._logs:
            log.close()
        return {role: proc.poll() for role, proc in self.procs.items()}

    def __enter__(self):
        try:
            self.start()
        except BaseException:
            self.stop()       # the children started before the one that failed
            raise
        return self

    def __exit__(self, *exc):
        self.stop()
        return False


class _NoAliasDumper(yaml.SafeDumper):
    """A SafeDumper that writes a repeated object in full each time (no ``&id``/``*id``)."""

    def ignore_aliases(self, data):
        return True


def write_params_file(path, params: dict) -> Path:
    """A ROS 2 params file with each node's parameters (nested keys, ``/**/<role>`` blocks)."""
    document = {}
    for role in ROLES:
        tree: dict = {}
        for name, value in node_params(params, role).items():
            parts = name.split(".")
            here = tree
            for part in parts[:-1]:
                here = here.setdefault(part, {})
            # A copy per node: a value two nodes declare (plant_coefficients) would
            # otherwise be written once with a YAML alias, which rcl's parser refuses
            # ("Will not support aliasing"), and no node would start.
            here[parts[-1]] = list(value) if isinstance(value, list) else value
        document[f"/**/{role}"] = {"ros__parameters": tree}
    path = Path(path)
    with open_new_file(path) as stream:   # never through a symlink planted at the name
        stream.write("# Written by `dosc-ros run`: the validated parameters each node was "
                     "started with.\n")
        # No anchors: rcl's params-file parser refuses YAML aliases ("Will not support
        # aliasing"), which safe_dump writes for a value two roles share (an empty list).
        yaml.dump(document, stream, Dumper=_NoAliasDumper, sort_keys=True)
    return path
