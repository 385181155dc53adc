"""Shared pytest fixtures: a private ROS domain, a private rclpy context and executor.

``ros_domain`` gives each test a ``ROS_DOMAIN_ID`` no other pytest process on
this machine holds at the same time: ids of ``DOSC_TEST_DOMAINS`` (e.g. ``10-40`` or
``5,7,20-29``; by default 1..100 without the ``ROS_DOMAIN_ID`` the tests were started
with, so a user's own run on that domain is not landed on) are claimed with an exclusive
``fcntl`` lock on ``/tmp/dosc_ros_domain_<id>.lock`` (released when the test
ends or its process dies), and the test's ``os.environ`` gets
``ROS_DOMAIN_ID`` and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (child
processes inherit them). ``ros_context`` is an initialised ``rclpy.Context``
on that domain, ``ros_executor`` an executor on it; both are torn down in
``finally`` blocks.

Under pytest-xdist each worker also holds a domain of its own, and the every-module check
at the end counts the imports of every worker and of both passes of ``scripts/test.sh``
(``DOSC_TEST_PASS``: the parallel one, then the tests marked ``serial``);
docs/development.md describes the passes.
"""

from __future__ import annotations

import fcntl
import os
import random

import pytest

#: The environment variable naming the ROS domain ids the tests may take.
DOMAINS_ENV = "DOSC_TEST_DOMAINS"
#: ROS 2's domain ids (0..232 keep every participant's ports valid).
MAX_DOMAIN_ID = 232
LOCK_DIR = "/tmp"


def parse_domain_ids(text: str | None, own: str | None = None) -> list[int]:
    """The domain ids the tests may take: ``text`` (``DOSC_TEST_DOMAINS``: ids and
    ``first-last`` ranges, comma-separated), else 1..100 without ``own`` (the
    ``ROS_DOMAIN_ID`` the tests were started with, if any).

    Raises ``ValueError`` naming ``DOSC_TEST_DOMAINS`` on a malformed or empty set.
    """
    if text is None or not text.strip():
        ids = list(range(1, 101))
        if own is not None and own.strip().isdigit() and int(own) in ids:
            ids.remove(int(own))
        return ids
    ids = []
    for part in text.split(","):
        first, _, last = part.strip().partition("-")
        try:
            low, high = int(first), int(last or first)
        except ValueError:
            raise ValueError(f"{DOMAINS_ENV}: expected ids or ranges such as '10-40', got "
                             f"{text!r}") from None
        if not 0 <= low <= high <= MAX_DOMAIN_ID:
            raise ValueError(f"{DOMAINS_ENV}: {part.strip()!r} is not a range within "
                             f"0..{MAX_DOMAIN_ID}")
        ids.extend(i for i in range(low, high + 1) if i not in ids)
    return ids


#: Read once, before any test sets ROS_DOMAIN_ID for itself (checked in pytest_configure).
try:
    DOMAIN_IDS = parse_domain_ids(os.environ.get(DOMAINS_ENV), os.environ.get("ROS_DOMAIN_ID"))
    _DOMAINS_ERROR = None
except ValueError as exc:
    DOMAIN_IDS, _DOMAINS_ERROR = [], str(exc)


#: An xdist worker's own domain (id, lock), held for the worker's life: see pytest_configure.
_worker_domain = []


def pytest_configure(config):
    """A malformed ``DOSC_TEST_DOMAINS`` stops the run with one line, before any test.

    An xdist worker (``pytest -n``) also claims a domain of its own for its whole life and
    makes it its ``ROS_DOMAIN_ID``: a test that starts ROS processes without the
    ``ros_domain`` fixture then shares its domain with no test of another worker.
    """
    if _DOMAINS_ERROR is not None:
        raise pytest.UsageError(_DOMAINS_ERROR)
    if os.environ.get("PYTEST_XDIST_WORKER"):
        domain_id, handle = claim_domain_id()
        _worker_domain[:] = [domain_id, handle]
        os.environ["ROS_DOMAIN_ID"] = str(domain_id)


_claims = [0]


def claim_domain_id(domain_ids=None):
    """``(domain_id, lock_file)``: the first free id of ``domain_ids`` (default
    :data:`DOMAIN_IDS`), starting at a random one.

    The starting point moves on with every claim, so consecutive tests in one process
    get different domains: DDS state a finished test leaves behind (a participant still
    being torn down, a TRANSIENT_LOCAL sample such as a ``plant/start``) cannot reach
    the next test.
    """
    ids = list(DOMAIN_IDS if domain_ids is None else domain_ids)
    start = (random.Random(os.getpid()).randrange(len(ids)) + 7 * _claims[0]) % len(ids)
    _claims[0] += 1
    for domain_id in ids[start:] + ids[:start]:
        path = os.path.join(LOCK_DIR, f"dosc_ros_domain_{domain_id}.lock")
        handle = open(path, "a+")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        return domain_id, handle
    raise RuntimeError(f"no free ROS_DOMAIN_ID among {DOMAINS_ENV} ids {ids[0]}..{ids[-1]} "
                       f"({len(ids)} ids; all held by other test processes)")


@pytest.fixture
def ros_domain(monkeypatch):
    """A ROS_DOMAIN_ID held by this test alone; set in os.environ with localhost discovery."""
    domain_id, handle = claim_domain_id()
    try:
        monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))
        monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        yield domain_id
    finally:
        fcntl.flock(handle, fcntl.LOCK_UN)
        handle.close()


@pytest.fixture
def ros_context(ros_domain):
    """An initialised private ``rclpy.Context`` on the test's domain."""
    rclpy = pytest.importorskip("rclpy")
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


@pytest.fixture
def ros_executor(ros_context):
    """An executor (EventsExecutor if available) on ``ros_context``."""
    from dosc_ros.ros.executors import make_executor

    executor = make_executor(ros_context)
    try:
        yield executor
    finally:
        executor.shutdown(timeout_sec=1.0)


def spin_until(executor, predicate, timeout: float = 5.0) -> bool:
    """Spin ``executor`` until ``predicate()`` or ``timeout`` s; True if it came true."""
    from dosc_ros.ros.executors import spin_until as _spin_until
    return _spin_until(executor, predicate, timeout)


class TopicProbe:
    """A helper node on ``/dosc`` for node-level tests: publishers and collecting subscriptions.

    With ``wait_for_match`` every publisher is returned only once a subscriber has
    matched it (asserted, bounded); otherwise call :meth:`matched` when it matters.
    """

    def __init__(self, context, executor, name: str = "probe", wait_for_match: bool = False):
        import rclpy

        self.node = rclpy.create_node(name, namespace="/dosc", context=context)
        executor.add_node(self.node)
        self.executor = executor
        self.wait_for_match = wait_for_match
        self.got = {}

    @staticmethod
    def _topic(key):
        from dosc_ros.ros.messages import TOPICS
        return TOPICS[key]

    def listen(self, key, qos, kind=None):
        from std_msgs.msg import Float64MultiArray
        self.got[key] = []
        self.node.create_subscription(kind or Float64MultiArray, self._topic(key),
                                      lambda m: self.got[key].append(m), qos)

    def publisher(self, key, qos, kind=None):
        from std_msgs.msg import Float64MultiArray
        pub = self.node.create_publisher(kind or Float64MultiArray, self._topic(key), qos)
        if self.wait_for_match:
            assert self.matched(pub), key
        return pub

    def send(self, pub, values):
        import array

        from std_msgs.msg import Float64MultiArray
        msg = Float64MultiArray()
        msg.data = array.array("d", values)
        pub.publish(msg)

    def matched(self, pub, count=1):
        return spin_until(self.executor, lambda: pub.get_subscription_count() >= count, 10.0)

    def wait(self, key, count, timeout=5.0):
        return spin_until(self.executor, lambda: len(self.got[key]) >= count, timeout)

    def last_status(self, key):
        import json
        return json.loads(self.got[key][-1].data) if self.got[key] else {}


class LiveTuning:
    """A controller node that has answered state 0, with a parameter client on it: the
    live-tuning tests of every method share this set-up (Example 1's x0, dt = 1 ms)."""

    FIRST = [0, 0.0, 0.5, 0.0, 0.0, 0.0]    # k, t, x1..x3, u
    SECOND = [1, 0.001, 0.49, 0.01, 0.0, 0.0]

    def __init__(self, params: dict, ros_context, ros_executor):
        from rclpy.parameter_client import AsyncParameterClient

        from dosc_ros.nodes.controller_node import ControllerNode
        from dosc_ros.ros.qos import command_qos, loop_qos

        self.params = params
        self.executor = ros_executor
        self.controller = ControllerNode(params, context=ros_context)
        ros_executor.add_node(self.controller)
        self.probe = TopicProbe(ros_context, ros_executor)
        self.client = AsyncParameterClient(self.probe.node, "/dosc/controller")
        assert spin_until(ros_executor, lambda: self.client.services_are_ready(), 10.0)
        self.state = self.probe.publisher("state", loop_qos())
        self.probe.listen("command", command_qos())
        assert self.probe.matched(self.state)
        self.probe.send(self.state, self.FIRST)
        assert spin_until(ros_executor, lambda: len(self.probe.got["command"]) == 1)

    def set(self, parameters) -> list:
        """The results of setting ``parameters`` through the standard service."""
        future = self.client.set_parameters(parameters)
        assert spin_until(self.executor, future.done, 10.0)
        return future.result().results

    def second_commands(self, change: dict) -> tuple[float, float]:
        """Send state 1; the node's command v and a core controller's, ``change`` made
        between the two samples (they must be equal)."""
        from dosc_ros.core.builders import make_controller_from_params

        self.probe.send(self.state, self.SECOND)
        assert spin_until(self.executor, lambda: len(self.probe.got["command"]) == 2)
        core = make_controller_from_params(self.params)
        core.update(0.0, self.FIRST[2:-1], 0.001)
        core.set_parameters({**self.params, **change})
        return self.probe.got["command"][1].data[2], core.command(0.001, self.SECOND[2:-1]).v


def sweep_and_margin(tmp_path, method: str, sweep_args: list, margin_args: list):
    """``sweep`` then ``margin`` of ``method`` (short runs, one job) through the CLI; the
    sweep's ``table.md`` text and the margin's report (both commands must exit 0)."""
    import json

    from dosc_ros.cli import main as cli_main

    common = ["--methods", method, "--duration", "0.3", "--jobs", "1"]
    assert cli_main(["sweep", *map(str, sweep_args), *common,
                     "--out", str(tmp_path / "sweep")]) == 0
    assert cli_main(["margin", *map(str, margin_args), *common,
                     "--out", str(tmp_path / "margin")]) == 0
    return ((tmp_path / "sweep" / "table.md").read_text(),
            json.loads((tmp_path / "margin" / "margin.json").read_text()))


def topics_of_two_states(params: dict, states, ros_context, ros_executor):
    """A controller node of ``params`` answers two states (x at k = 0 and 1) with the
    estimates and internals topics read: the second estimates message, the second internals
    row (name -> value) and a core controller's outputs for the same two samples."""
    from dosc_ros.core.builders import make_controller_from_params
    from dosc_ros.nodes.controller_node import ControllerNode
    from dosc_ros.ros.messages import labels
    from dosc_ros.ros.qos import loop_qos, record_qos

    controller = ControllerNode(params, context=ros_context)
    ros_executor.add_node(controller)
    probe = TopicProbe(ros_context, ros_executor)
    for key in ("estimates", "internals"):
        probe.listen(key, record_qos())
    state = probe.publisher("state", loop_qos())
    assert probe.matched(state)
    assert spin_until(ros_executor,
                      lambda: controller.internals_pub.get_subscription_count() >= 1
                      and controller.estimates_pub.get_subscription_count() >= 1, 10)
    for k, xk in enumerate(states):
        probe.send(state, [k, k * 0.001, *xk, 0.0])
    assert spin_until(ros_executor, lambda: len(probe.got["internals"]) == 2
                      and len(probe.got["estimates"]) == 2)
    core = make_controller_from_params(params)
    expected = [core.update(k * 0.001, xk, 0.001) for k, xk in enumerate(states)]
    internals = probe.got["internals"][1]
    return probe.got["estimates"][1], dict(zip(labels(internals), internals.data)), expected


# --- every module of the package is imported by the lane that ran --------------------------

def package_modules() -> list[str]:
    """Every module of ``dosc_ros`` by its file (``dosc_ros.core.plants``, ...)."""
    import dosc_ros

    root = os.path.dirname(os.path.abspath(dosc_ros.__file__))
    names = []
    for folder, _, files in os.walk(root):
        relative = os.path.relpath(folder, root)
        package = "dosc_ros" if relative == "." else "dosc_ros." + relative.replace(os.sep, ".")
        if os.path.basename(folder) == "__pycache__":
            continue
        for name in files:
            if name.endswith(".py"):
                stem = name[:-3]
                names.append(package if stem == "__init__" else f"{package}.{stem}")
    return sorted(names)


def _ran_every_test_file(session, exitstatus) -> bool:
    """True for a run of the whole test folder (any ``-m`` lane), without ``-k`` and not
    stopped early: only then must it have imported every module."""
    config = session.config
    folder = os.path.join(str(config.rootpath), "test")
    given = [os.path.abspath(arg) for arg in config.args]
    return (given == [folder] and not config.option.keyword and not session.shouldstop
            and not session.shouldfail and exitstatus != pytest.ExitCode.INTERRUPTED)


def _imported_modules() -> set[str]:
    import sys
    return {name for name in sys.modules if name == "dosc_ros" or name.startswith("dosc_ros.")}


# --- scripts/test.sh's two passes: in parallel, then the timing-sensitive tests alone -------

#: ``parallel``: the tests not marked ``serial`` (run under ``pytest -n``); ``serial``: only
#: those (one at a time, on an otherwise idle pytest). Unset: every test.
PASS_ENV = "DOSC_TEST_PASS"
#: A JSON file in which the passes of one ``scripts/test.sh`` run gather the modules they
#: imported: the every-module check of the last pass is over their union.
IMPORTS_ENV = "DOSC_TEST_IMPORTS"
PASSES = ("parallel", "serial")

#: The dosc_ros modules the xdist workers of this run imported (each reports its own).
_worker_modules: set[str] = set()
#: The test files holding the tests the parallel pass left to the serial one: the serial
#: pass collects only these (sparing the import of every other test file).
_serial_files: set[str] = set()


def pytest_collection_modifyitems(config, items):
    """Under ``DOSC_TEST_PASS``, keep only the tests of that pass (the others deselected)."""
    which = os.environ.get(PASS_ENV)
    if not which:
        return
    if which not in PASSES:
        raise pytest.UsageError(f"{PASS_ENV}: expected one of {', '.join(PASSES)}, got "
                                f"{which!r}")
    keep, drop = [], []
    for item in items:
        serial = item.get_closest_marker("serial") is not None
        (keep if serial == (which == "serial") else drop).append(item)
        if serial and which == "parallel":
            _serial_files.add(str(item.path))
    if drop:
        config.hook.pytest_deselected(items=drop)
        items[:] = keep
    if which == "parallel":
        # The long (slow) tests first, the short ones after: the workers hand out tests in
        # this order, so the short ones fill the gaps at the end instead of a long test
        # running alone there. (A stable sort: the same order in every worker.)
        items.sort(key=lambda item: item.get_closest_marker("slow") is None)


@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node, error):
    """pytest-xdist, in the controller: a worker is done; its imports count for the lane."""
    output = getattr(node, "workeroutput", {})
    _worker_modules.update(output.get("dosc_modules", ()))
    _serial_files.update(output.get("dosc_serial_files", ()))


def _gathered() -> dict:
    """What the passes before this one wrote to ``DOSC_TEST_IMPORTS`` ({} if nothing)."""
    import json

    try:
        with open(os.environ.get(IMPORTS_ENV, "")) as handle:
            return json.load(handle)
    except (OSError, ValueError):
        return {}


def pytest_ignore_collect(collection_path, config):
    """The serial pass after a parallel pass over the whole folder collects only the test
    files that hold serial tests (the parallel pass listed them)."""
    if os.environ.get(PASS_ENV) != "serial" or not collection_path.name.startswith("test_") \
            or collection_path.suffix != ".py":
        return None
    if "files" not in _serial_pass:
        _serial_pass["files"] = _gathered().get("serial_files")
    files = _serial_pass["files"]
    return True if files is not None and str(collection_path) not in files else None


#: The serial pass's test files, read once from DOSC_TEST_IMPORTS (None: collect all).
_serial_pass: dict = {}


def _gather_passes(session, imported: set[str], which: str, path: str) -> bool:
    """Add this pass's modules and test count to the file at ``path``; ``imported`` becomes
    the union over the passes so far. True if the lane is to be checked now (the serial
    pass, last, after a parallel pass over the whole folder)."""
    import json

    try:
        with open(path) as handle:
            gathered = json.load(handle)
    except (OSError, ValueError):
        gathered = {}
    imported |= set(gathered.get("modules", ()))
    collected = {**gathered.get("collected", {}), which: session.testscollected}
    serial_files = sorted(_serial_files) if which == "parallel" \
        else gathered.get("serial_files")
    with open(path, "w") as handle:
        json.dump({"modules": sorted(imported), "collected": collected,
                   "serial_files": serial_files}, handle)
    return which == "serial" and "parallel" in collected and sum(collected.values()) > 0


def pytest_sessionfinish(session, exitstatus):
    """A lane over the whole test folder (the fast one is ``-m "not slow"``) must import
    every ``dosc_ros`` module, by its tests or the test files holding them: a module no
    test of the lane touches fails the run, named. Counted: this process's imports, its
    xdist workers' (each sends its own in ``workeroutput``) and, in ``scripts/test.sh``'s
    serial pass, the parallel pass's before it (gathered in ``DOSC_TEST_IMPORTS``)."""
    worker_output = getattr(session.config, "workeroutput", None)
    if worker_output is not None:       # an xdist worker: its controller checks
        worker_output["dosc_modules"] = sorted(_imported_modules())
        worker_output["dosc_serial_files"] = sorted(_serial_files)
        return
    if not _ran_every_test_file(session, exitstatus):
        return
    imported = _imported_modules() | _worker_modules
    which, path = os.environ.get(PASS_ENV), os.environ.get(IMPORTS_ENV)
    if which and path:
        if not _gather_passes(session, imported, which, path):
            return
    elif session.testscollected == 0:
        return
    missing = [name for name in package_modules() if name not in imported]
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    lane = session.config.option.markexpr or "all tests"
    if missing:
        if reporter is not None:
            reporter.write_line(f"no test of the lane {lane!r} imported these dosc_ros modules: "
                                f"{', '.join(missing)}", red=True)
        if session.exitstatus in (pytest.ExitCode.OK, pytest.ExitCode.NO_TESTS_COLLECTED):
            session.exitstatus = pytest.ExitCode.TESTS_FAILED
    elif reporter is not None:
        passes = " (both passes)" if which else ""
        reporter.write_line(f"lane {lane!r}{passes}: every one of the "
                            f"{len(package_modules())} dosc_ros modules was imported by its "
                            "tests")


# --- optional: each test's CPU time (DOSC_TEST_CPU=FILE) -------------------------------------

#: A file to which every test appends ``cpu_s wall_s worker nodeid`` (its set-up, call and
#: teardown; CPU of the test process and of the children it waited for). Unset: nothing.
CPU_ENV = "DOSC_TEST_CPU"


def _cpu_seconds() -> float:
    import resource

    total = 0.0
    for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN):
        usage = resource.getrusage(who)
        total += usage.ru_utime + usage.ru_stime
    return total


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """Under ``DOSC_TEST_CPU``, append the test's CPU and wall seconds to that file."""
    path = os.environ.get(CPU_ENV)
    if not path:
        yield
        return
    import time

    cpu, wall = _cpu_seconds(), time.monotonic()
    yield
    line = (f"{_cpu_seconds() - cpu:.2f} {time.monotonic() - wall:.2f} "
            f"{os.environ.get('PYTEST_XDIST_WORKER', '-')} {item.nodeid}\n")
    with open(path, "a") as handle:
        handle.write(line)
