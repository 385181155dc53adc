"""`run`'s single cleanup path: each step of the sequence fails in turn, and every resource
entered before the failure is released (the folder lock, the records' staging folder, the
signal handlers, the rclpy context, the node processes and their Fast DDS shared memory),
while a Ctrl-C at any step keeps the data recorded so far.

The command runs in this process (``cli.main``), so the step can be patched to run and
then raise, and the run's state looked at when it fails.
"""

from __future__ import annotations

import json
import os
import signal
import sys
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from dosc_ros import cli  # noqa: E402
# node_parameters and record: the modules of `record`'s steps, imported in this process.
from dosc_ros.commands import node_parameters, outputs, record, session  # noqa: E402, F401
from dosc_ros.commands.suite_run import SuiteRun  # noqa: E402
from dosc_ros.ros import processes  # noqa: E402

pytestmark = pytest.mark.ros

#: The steps run_suite calls, in order.
STEPS = ("note_signals", "stage_records", "open_ros", "refuse_another_suite", "take_run_id",
         "write_params_file", "open_recorder", "start_nodes", "wait_for_discovery",
         "check_agreement", "start_loop", "supervise", "stop_nodes", "write_files")
#: The steps a Ctrl-C can interrupt (afterwards a signal is only noted, then deferred).
INTERRUPTIBLE = STEPS[:STEPS.index("supervise") + 1]
SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class Injected(RuntimeError):
    """The failure a patched step raises."""


def run_args(out: Path) -> list[str]:
    return ["run", "--example", "1", "--duration", "0.3", "--no-figures", "--out", str(out)]


def mapped_shm(pid: int) -> set[str]:
    """The Fast DDS participant segments (``/dev/shm/fastdds_<guid>``) process ``pid`` maps."""
    try:
        with open(f"/proc/{pid}/maps", encoding="utf-8", errors="replace") as maps:
            paths = {line.split(None, 5)[-1].strip() for line in maps}
    except OSError:
        return set()
    return {path for path in paths if path.startswith("/dev/shm/fastdds_")
            and "port" not in path and not path.endswith("(deleted)")}


class Failure:
    """Patches ``SuiteRun.<step>`` to run and then raise ``error``; notes the run's state
    (its children, the shared memory they and this process map) at that moment."""

    def __init__(self, monkeypatch, step: str, error: BaseException):
        self.run, self.pids, self.shm = None, {}, set()
        mapped_before = mapped_shm(os.getpid())      # of earlier runs, not this one's
        real = getattr(SuiteRun, step)

        def failing(run, *args, **kwargs):
            real(run, *args, **kwargs)
            self.run = run
            self.pids = dict(run.processes.pids) if run.processes is not None else {}
            for pid in (os.getpid(), *self.pids.values()):
                self.shm |= mapped_shm(pid) - mapped_before
            raise error

        monkeypatch.setattr(SuiteRun, step, failing)


def in_use(path: str) -> bool:
    """Whether another process maps ``path`` (this one keeps the segments it wrote to mapped
    after its context's shutdown: not a use)."""
    for entry in os.listdir("/proc"):
        if entry.isdigit() and int(entry) != os.getpid() and path in mapped_shm(int(entry)):
            return True
    return False


def assert_released(out: Path, failure: Failure, handlers: dict) -> None:
    run = failure.run
    assert run is not None, "the patched step never ran"
    assert not (out / outputs.LOCK_NAME).exists() and not outputs._LOCKS
    assert not list(out.glob(outputs.WORK_PREFIX + "*")), sorted(os.listdir(out))
    assert not (out / outputs.BAG_STAGING).exists()
    assert run.record_dir is None or not Path(run.record_dir).exists()
    assert {signum: signal.getsignal(signum) for signum in SIGNALS} == handlers
    assert run.context is None or not run.context.ok()
    for role, pid in failure.pids.items():
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)       # ended and reaped
    # The run's participants removed their segments (a killed one would leave its own).
    assert not [path for path in failure.shm if os.path.exists(path) and not in_use(path)]


@pytest.fixture
def handlers():
    return {signum: signal.getsignal(signum) for signum in SIGNALS}


def test_noted_signals_are_raised_between_spins_and_the_handlers_come_back(handlers):
    stop = session.StopRequest()
    with session.signals_noted(stop):
        assert signal.getsignal(signal.SIGTERM) is stop
        stop.check()                      # nothing noted: nothing raised
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.signum == signal.SIGTERM
        with pytest.raises(KeyboardInterrupt):
            stop.check()
    assert {signum: signal.getsignal(signum) for signum in SIGNALS} == handlers


def test_node_processes_that_fail_to_start_stop_those_already_started(tmp_path, monkeypatch):
    started = []

    def command(role, *args, **kwargs):
        if started:                        # the second child cannot be started
            return [str(tmp_path / "no-such-program")]
        started.append(role)
        return [sys.executable, "-c", "import time; time.sleep(120)"]

    monkeypatch.setattr(processes, "node_command", command)
    nodes = processes.NodeProcesses(tmp_path / "p.yaml", "/dosc", tmp_path / "logs")
    with pytest.raises(FileNotFoundError):
        with nodes:
            pass
    assert list(nodes.pids) == ["plant"]
    assert nodes.procs["plant"].poll() is not None       # ended and reaped
    assert nodes.stop() == {"plant": nodes.procs["plant"].returncode}   # a second stop


@pytest.mark.slow
def test_the_steps_are_the_sequence_and_a_whole_run_releases_everything(
        ros_domain, tmp_path, monkeypatch, handlers):
    called = []
    public = [name for name, value in vars(SuiteRun).items()
              if callable(value) and not name.startswith("_") and name != "say"]
    assert sorted(public) == sorted(STEPS + ("take_interrupt", "report"))
    for name in public:
        def spy(run, *args, _name=name, _real=getattr(SuiteRun, name), **kwargs):
            called.append(_name)
            return _real(run, *args, **kwargs)
        monkeypatch.setattr(SuiteRun, name, spy)
    failure = Failure(monkeypatch, "report", Injected("after the report"))
    out = tmp_path / "run"
    with pytest.raises(Injected):
        cli.main(run_args(out))
    assert called == list(STEPS) + ["report"]
    assert_released(out, failure, handlers)
    assert json.loads((out / "summary.json").read_text())["finished"] is True


@pytest.mark.slow
@pytest.mark.parametrize("step", STEPS)
def test_a_step_that_fails_leaves_nothing_behind(step, ros_domain, tmp_path, monkeypatch,
                                                 handlers):
    failure = Failure(monkeypatch, step, Injected(f"after {step}"))
    out = tmp_path / "run"
    with pytest.raises(Injected):
        cli.main(run_args(out))
    assert_released(out, failure, handlers)
    # The files are written by the last step only, and whole then.
    written = (out / "summary.json").exists()
    assert written == (step == "write_files")
    if written:
        assert (out / "trajectory.csv").exists() and (out / "bag" / "metadata.yaml").exists()


@pytest.mark.slow
@pytest.mark.parametrize("step", INTERRUPTIBLE)
def test_a_ctrl_c_at_any_step_keeps_the_data_so_far(step, ros_domain, tmp_path, monkeypatch,
                                                    handlers, capfd):
    failure = Failure(monkeypatch, step, KeyboardInterrupt())
    out = tmp_path / "run"
    code = cli.main(run_args(out))
    assert_released(out, failure, handlers)
    assert "dosc-ros run: interrupted; stopping the nodes" in capfd.readouterr().err
    if STEPS.index(step) < STEPS.index("open_recorder"):
        assert code == 130
        assert not (out / "summary.json").exists()     # nothing was recorded
        return
    summary = json.loads((out / "summary.json").read_text())
    assert (out / "trajectory.csv").exists() and (out / "bag" / "metadata.yaml").exists()
    if step == "supervise":       # the loop had ended: the run is whole
        assert code == 0 and summary["outcome"] == "finished"
    else:
        assert code == 130 and summary["outcome"] == "interrupted"
