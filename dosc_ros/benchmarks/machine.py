"""The machine under a benchmark: load, steal time, and how late it wakes a sleeper.

A real-time loop can only be as punctual as the machine. ``bench machine`` (and
``bench ros`` / ``bench predictor realtime`` beside their real-time runs) start
one stall probe per CPU: a process pinned to that CPU, in SCHED_FIFO at the
highest priority where permitted (else in the default class, said so), that
sleeps 1 ms at a time and logs every wake-up later than ``threshold``. At that
priority nothing in the guest's user space can delay it; a wake-up tens of
milliseconds late on every CPU at once is the machine itself stopping (on a
virtual machine, the hypervisor not running the vCPUs). The late samples of a
real-time run are then set against those stalls (:func:`attribute_slips`).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import CommandLineError

#: The probe's sleep (s) and the lateness (s) from which a wake-up is logged as a stall.
PROBE_PERIOD = 0.001
#: Seconds a probe may take to start before the watched block starts without it.
PROBE_START_TIMEOUT = 30.0
STALL_THRESHOLD = 0.002
#: This much stalled time (s) on one CPU, within tau of a slip, explains it (attribute_slips).
ATTRIBUTION_STALL = 0.005


def cpu_times() -> list[int] | None:
    """The machine's cumulative CPU times (``/proc/stat``, Linux), or None elsewhere."""
    try:
        with open("/proc/stat", encoding="ascii") as stream:
            return [int(v) for v in stream.readline().split()[1:]]
    except (OSError, ValueError):
        return None


def steal_share(before, after) -> float | None:
    """Share of CPU time the hypervisor gave to other guests between two readings.

    On a virtual machine a real-time loop misses deadlines when its vCPUs are not
    running at all; the load average does not show it, the steal time does (in part:
    a stall shorter than the kernel's tick is not always counted).
    """
    if not before or not after or len(before) < 8:
        return None
    delta = [b - a for a, b in zip(before, after)]
    total = sum(delta[:8])
    return delta[7] / total if total > 0 else None


def load_average() -> float | None:
    """The 1-minute load average, or None where the platform has none."""
    try:
        return float(os.getloadavg()[0])
    except (OSError, AttributeError):
        return None


# -- the probe process ---------------------------------------------------------------
def probe(cpu: int, out: Path, threshold: float = STALL_THRESHOLD,
          period: float = PROBE_PERIOD) -> int:
    """Sleep ``period`` at a time on ``cpu`` until SIGTERM; write what was late to ``out``.

    The record (JSON): ``cpu``, ``fifo`` (whether SCHED_FIFO was granted) and
    ``fifo_refusal``, ``wakeups``, ``lateness_max_s``, ``lateness_p99_s`` (from a
    histogram in 0.1 ms bins) and ``stalls``: ``[start, length]`` pairs in
    CLOCK_MONOTONIC seconds (system-wide, so comparable with the nodes' clocks) of
    each wake-up later than ``threshold``: when it was due and how late it came.
    """
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(True))
    signal.signal(signal.SIGINT, lambda *_: stop.append(True))
    refusal = None
    try:
        os.sched_setaffinity(0, {cpu})
    except (OSError, AttributeError) as exc:
        refusal = f"affinity: {exc}"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(os.sched_get_priority_max(
            os.SCHED_FIFO)))
        fifo = True
    except (OSError, AttributeError) as exc:
        fifo, refusal = False, (refusal + "; " if refusal else "") + f"SCHED_FIFO: {exc}"
    parent = os.getppid()
    print("ready", flush=True)      # SIGTERM is handled from here on (StallProbes waits)
    bins = [0] * 1001   # lateness in 0.1 ms bins, the last one >= 100 ms
    stalls, wakeups, worst = [], 0, 0.0
    before = time.monotonic()
    while not stop and os.getppid() == parent:
        time.sleep(period)
        now = time.monotonic()
        late = now - before - period
        wakeups += 1
        bins[min(max(int(late * 1e4), 0), 1000)] += 1
        worst = max(worst, late)
        if late > threshold:
            stalls.append([before + period, late])
        before = now
    seen, p99 = 0, None
    for index, count in enumerate(bins):
        seen += count
        if p99 is None and seen >= 0.99 * wakeups:
            p99 = (index + 1) * 1e-4
    out.write_text(json.dumps({"cpu": cpu, "fifo": fifo, "fifo_refusal": refusal,
                               "wakeups": wakeups, "lateness_max_s": worst,
                               "lateness_p99_s": p99, "stalls": stalls}))
    return 0


# -- the probes around a run -----------------------------------------------------------
@dataclass
class ProbeReport:
    """What the stall probes saw, one record per CPU (see :func:`probe`)."""

    cpus: list[dict] = field(default_factory=list)

    def stalls(self, at_least: float = ATTRIBUTION_STALL) -> list[tuple[float, float, int]]:
        """``(start, length, cpu)`` of every stall of ``at_least`` seconds, by start time."""
        return sorted((s, length, rec["cpu"]) for rec in self.cpus
                      for s, length in rec["stalls"] if length >= at_least)

    def joint_stalls(self, at_least: float = ATTRIBUTION_STALL) -> int:
        """Stalls of ``at_least`` s that overlap a stall of another CPU (the machine stopping)."""
        found = self.stalls(at_least)
        return sum(1 for s, length, cpu in found
                   if any(c != cpu and s2 < s + length and s < s2 + l2
                          for s2, l2, c in found))

    def periodic_share(self, period: float = 0.1, width: float = 0.005,
                       at_least: float = 0.004) -> tuple[int, int]:
        """Stalls of ``at_least`` s starting in the commonest ``width`` bin of ``period``.

        Returns ``(in the commonest phase bin, all)``. Stalls that keep one phase of a
        period are an event of the host on that period, not of this guest's programs.
        """
        if not 0 < width < period:
            raise ValueError(f"width: expected 0 < width < period, got {width!r}, {period!r}")
        starts = [s for s, _, _ in self.stalls(at_least)]
        bins = [int((s % period) / width) for s in starts]
        best = max((bins.count(b) for b in set(bins)), default=0)
        return best, len(starts)

    def save(self, path: Path) -> None:
        """Write the per-CPU records as JSON (beside a run's outputs)."""
        Path(path).write_text(json.dumps({"probe_period_s": PROBE_PERIOD, "cpus": self.cpus},
                                         indent=1))

    def describe(self) -> str:
        """One line per CPU: wake-ups, lateness p99 / max, stalls >= 5 / 20 ms."""
        if not self.cpus:
            return "stall probe: no record (the probes did not report)"
        lines = []
        for rec in self.cpus:
            lengths = [length for _, length in rec["stalls"]]
            lines.append(
                f"stall probe CPU {rec['cpu']} ("
                + ("SCHED_FIFO, highest priority" if rec["fifo"] else
                   f"default class: {rec['fifo_refusal']}")
                + f"): {rec['wakeups']} wake-ups of {1e3 * PROBE_PERIOD:g} ms, lateness p99 "
                f"{_ms(rec['lateness_p99_s'])}, max {_ms(rec['lateness_max_s'])}; "
                f"stalls >= 5 ms: {sum(1 for x in lengths if x >= 0.005)}, >= 20 ms: "
                f"{sum(1 for x in lengths if x >= 0.02)}; stopped in stalls > 2 ms: "
                f"{1e3 * sum(lengths):.0f} ms in all")
        lines.append(f"stalls >= 5 ms that overlap one on another CPU (the whole machine "
                     f"stopped): {self.joint_stalls()}")
        same, total = self.periodic_share()
        if total:
            lines.append(f"stalls >= 4 ms that start in one 5 ms phase of a 100 ms period: "
                         f"{same} of {total}")
        return "\n".join(lines)


def _load() -> str:
    load = load_average()
    return "not available" if load is None else f"{load:.2f}"


def _ms(seconds) -> str:
    return "none" if seconds is None else f"{1e3 * seconds:.2f} ms"


def _wait_for_line(proc: subprocess.Popen, line: str, timeout: float) -> bool:
    """Whether ``proc`` printed ``line`` on its stdout pipe within ``timeout`` s."""
    import selectors

    deadline = time.monotonic() + timeout
    with selectors.DefaultSelector() as selector:
        selector.register(proc.stdout, selectors.EVENT_READ)
        while (left := deadline - time.monotonic()) > 0:
            if not selector.select(left):
                return False
            got = proc.stdout.readline()
            if not got:                 # it exited
                return False
            if got.decode(errors="replace").strip() == line:
                return True
    return False


class StallProbes:
    """Context manager: one :func:`probe` process per CPU while the block runs.

    ``with StallProbes() as probes: ...`` then ``probes.report`` (a
    :class:`ProbeReport`), also written to ``save_to`` if given. With ``enabled=False``
    nothing is started and the report is empty.
    """

    def __init__(self, enabled: bool = True, threshold: float = STALL_THRESHOLD,
                 save_to: Path | None = None):
        if not 0 < threshold < 1:
            raise ValueError(f"threshold: expected 0 < threshold < 1 s, got {threshold!r}")
        self.enabled = enabled
        self.threshold = threshold
        self.save_to = save_to
        self.report = ProbeReport()
        self._procs = []
        self._dir = None

    def __enter__(self) -> "StallProbes":
        if not self.enabled:
            return self
        self._dir = tempfile.TemporaryDirectory(prefix="dosc_ros_stalls_")
        try:
            cpus = sorted(os.sched_getaffinity(0))
        except AttributeError:
            cpus = list(range(os.cpu_count() or 1))
        for cpu in cpus:
            out = Path(self._dir.name) / f"cpu{cpu}.json"
            self._procs.append((out, subprocess.Popen(
                [sys.executable, "-m", __name__, "probe", str(cpu), str(out),
                 repr(self.threshold)], stdout=subprocess.PIPE)))
        # Each probe watches the whole block: the block starts once every probe handles
        # SIGTERM (a probe still starting when a short block ended was killed unheard).
        for _, proc in self._procs:
            _wait_for_line(proc, "ready", PROBE_START_TIMEOUT)
        return self

    def __exit__(self, *exc) -> None:
        for _, proc in self._procs:
            proc.terminate()
        for out, proc in self._procs:
            try:
                proc.wait(timeout=10)
                self.report.cpus.append(json.loads(out.read_text()))
            except (subprocess.TimeoutExpired, OSError, ValueError):
                proc.kill()
                proc.wait()
            finally:
                proc.stdout.close()
        if self._dir is not None:
            self._dir.cleanup()
        if self.save_to is not None and self.report.cpus:
            self.report.save(self.save_to)


# -- slips against stalls ---------------------------------------------------------------
def attribute_slips(windows, loop_start: float, dt: float, tau: float, stalls,
                    at_least: float = ATTRIBUTION_STALL) -> tuple[int, int]:
    """How many slipped samples fall where the machine's stalls can explain them.

    Parameters
    ----------
    windows : sequence of (k0, k1)
        Runs of consecutive samples k0..k1 (inclusive) the plant integrated with a
        held torque (its status's ``slip_windows``).
    loop_start : float
        CLOCK_MONOTONIC time (s) of the plant's sample 0 (``loop_start_monotonic``).
    dt, tau : float
        The sample period and the delay (s): the torque of sample k answers a state
        of about ``tau`` earlier, so a stall up to ``tau`` before a sample can make
        it miss.
    stalls : sequence of (start, length, cpu)
        Every stall the probes logged (:meth:`ProbeReport.stalls` with ``at_least=0``).
    at_least : float
        The stalled time (s) on one CPU that explains a window: stalls of a few ms
        each come in bursts (a CPU stopped 3 ms of every 4 for 100 ms), so their sum
        counts, not the longest.

    Returns
    -------
    (explained, total) : tuple of int
        Slipped samples in windows whose span ``[t(k0) - tau - 2 dt, t(k1 + 1)]`` holds
        at least ``at_least`` s of stalls on one CPU, and all slipped samples.
    """
    if dt <= 0 or tau < 0:
        raise ValueError(f"dt, tau: expected dt > 0 and tau >= 0, got {dt!r}, {tau!r}")
    explained = total = 0
    for k0, k1 in windows:
        if k1 < k0:
            raise ValueError(f"windows: expected k0 <= k1, got ({k0}, {k1})")
        count = k1 - k0 + 1
        total += count
        # Sample k is integrated at loop_start + (k + 1) dt (its deadline).
        first, last = loop_start + k0 * dt - tau - 2 * dt, loop_start + (k1 + 1) * dt
        stopped = {}
        for start, length, cpu in stalls:
            overlap = min(start + length, last) - max(start, first)
            if overlap > 0:
                stopped[cpu] = stopped.get(cpu, 0.0) + overlap
        if max(stopped.values(), default=0.0) >= at_least:
            explained += count
    return explained, total


def summary_slips_explained(summary: dict, dt: float, tau: float,
                            report: ProbeReport) -> int | None:
    """:func:`attribute_slips` of a real-time run's ``summary.json`` fields (its
    ``slip_windows`` and ``loop_start_monotonic``) against ``report``'s stalls; None when
    the probes or those fields are missing."""
    windows, start = summary.get("slip_windows"), summary.get("loop_start_monotonic")
    if not report.cpus or windows is None or start is None:
        return None
    return attribute_slips(windows, start, dt, tau, report.stalls(0.0))[0]


def chance_explained(steps: int, length: int, loop_start: float, dt: float, tau: float,
                     stalls, at_least: float = ATTRIBUTION_STALL, every: int = 10) -> float:
    """The share of windows of ``length`` samples, one every ``every`` samples over the
    run, that :func:`attribute_slips` would explain: what "explained" means by chance."""
    if length < 1 or every < 1:
        raise ValueError(f"length, every: expected integers >= 1, got {length!r}, {every!r}")
    windows = [(k, k + length - 1) for k in range(0, max(steps - length, 0) + 1, every)]
    hit = sum(attribute_slips([window], loop_start, dt, tau, stalls, at_least)[0] > 0
              for window in windows)
    return hit / len(windows) if windows else 0.0


def add_arguments(parser) -> None:
    parser.add_argument("--duration", type=float, default=60.0,
                        help="seconds to watch the machine (default 60)")
    parser.add_argument("--threshold-ms", type=float, default=1e3 * STALL_THRESHOLD,
                        help="log wake-ups later than this (ms; default 2)")


def main(args) -> int:
    """``bench machine``: how punctually this machine wakes a 1 ms sleeper, per CPU."""
    if not 0 < args.duration <= 86400:
        raise CommandLineError(f"--duration: expected 0 < seconds <= 86400, got {args.duration}")
    if not 0 < args.threshold_ms < 1000:
        raise CommandLineError(f"--threshold-ms: expected 0 < ms < 1000, got "
                               f"{args.threshold_ms}")
    before = cpu_times()
    print(f"watching the machine for {args.duration:g} s (load average {_load()})", flush=True)
    with StallProbes(threshold=1e-3 * args.threshold_ms) as probes:
        deadline = time.monotonic() + args.duration
        while time.monotonic() < deadline:
            time.sleep(min(0.5, max(deadline - time.monotonic(), 0.0)))
    print(probes.report.describe())
    for start, length, cpu in probes.report.stalls(0.02):
        offset = start - (deadline - args.duration)
        print(f"  stall of {1e3 * length:.1f} ms on CPU {cpu} at {offset:.3f} s")
    steal = steal_share(before, cpu_times())
    print(f"hypervisor steal time: {100 * steal:.2f} % of CPU time" if steal is not None
          else "hypervisor steal time: not available")
    print(f"load average (1 min) at the end: {_load()}")
    return 0


if __name__ == "__main__":
    if len(sys.argv) in (4, 5) and sys.argv[1] == "probe":
        sys.exit(probe(int(sys.argv[2]), Path(sys.argv[3]),
                       *([float(sys.argv[4])] if len(sys.argv) == 5 else [])))
    sys.exit("usage: python -m dosc_ros.benchmarks.machine probe CPU OUT [THRESHOLD_S]")
