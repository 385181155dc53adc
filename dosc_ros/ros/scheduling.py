"""Scheduling of a node process for a control loop: real-time class, CPU affinity, GC.

:func:`tune_process` is called by :func:`dosc_ros.ros.node_main.run_node` once a node is built,
before it spins, with the settings named in the environment variable ``DOSC_ROS_SCHEDULING``
(a comma-separated list; ``dosc-ros run --scheduling`` sets it for its nodes, default
:data:`DEFAULT_SCHEDULING` by mode; a node started by hand without it keeps the default
scheduling):

- ``fifo``: ``SCHED_FIFO`` at priority ``FIFO_PRIORITY`` for every thread of the process
  (the executor's and the middleware's receive threads) where the user has the right
  (root, ``CAP_SYS_NICE`` or an ``rtprio`` limit), else one line saying why not, and the
  default class. A node blocks between messages, so it never holds a core it does not use;
- ``affinity``: every thread of the process on one core: one core per hot process when
  there are at least three, else the controller on a core of its own and the plant and the
  actuator sharing the other. Asked for with ``fifo`` it is applied only when ``fifo`` was
  granted: pinned under the default class, a node waits for a busy core instead of
  moving to a free one (measured: 2.4x slower on a loaded machine);
- ``gc``: ``gc.freeze()`` what start-up built and raise the generation-0 threshold, so
  that a collection during the loop is rare and short.

``docs/ros.md`` gives what each one measured: ``fifo`` and ``affinity`` together paid
on a loaded 2-core machine; ``gc`` left lock-step's rate as it was and took real time's
slips from 7 and 17 to 5 and 5 of 30 000 in two pairs of runs. All three are the default
of ``dosc-ros run`` in real time; lock-step takes ``gc`` only (see :data:`DEFAULT_SCHEDULING`).
"""

from __future__ import annotations

import gc
import os

SCHEDULING_ENV = "DOSC_ROS_SCHEDULING"
SETTINGS = ("fifo", "affinity", "gc")
#: The default settings by mode. Real time sleeps between samples and needs its deadlines.
#: Lock-step, released ahead, is a pipeline that keeps both cores busy for the whole run:
#: under SCHED_FIFO it would leave every other program on the machine (a user's ``ros2 topic
#: echo``, an editor) the kernel's real-time throttling share, about 5 % of the CPU, so it
#: runs in the default class (``--scheduling fifo,affinity,gc`` asks for the faster loop).
DEFAULT_SCHEDULING = {"lockstep": "gc", "realtime": "fifo,affinity,gc"}
FIFO_PRIORITY = 10
ROLE_INDEX = {"plant": 0, "actuator": 1, "controller": 2}


def parse_scheduling(text: str) -> tuple[str, ...]:
    """The settings of ``text`` (``none`` or empty: none).

    Raises
    ------
    ValueError
        Naming ``scheduling`` and the unknown setting.
    """
    items = [item.strip() for item in (text or "").split(",") if item.strip()]
    if items == ["none"]:
        return ()
    for item in items:
        if item not in SETTINGS:
            raise ValueError(f"scheduling: unknown setting {item!r}; expected a "
                             f"comma-separated list of {', '.join(SETTINGS)}, or none")
    return tuple(dict.fromkeys(items))


def default_scheduling(mode: str) -> str:
    """The default settings of ``mode`` (``lockstep`` or ``realtime``)."""
    try:
        return DEFAULT_SCHEDULING[mode]
    except KeyError:
        raise ValueError(f"mode: expected one of {', '.join(DEFAULT_SCHEDULING)}, "
                         f"got {mode!r}") from None


def requested(env=None) -> tuple[str, ...]:
    """The settings asked for in ``DOSC_ROS_SCHEDULING`` (none when it is unset)."""
    return parse_scheduling((env if env is not None else os.environ).get(SCHEDULING_ENV, ""))


def _threads() -> list[int]:
    """The ids of this process's threads (only this one where /proc is missing)."""
    try:
        return [int(tid) for tid in os.listdir("/proc/self/task")]
    except OSError:
        return [0]


#: Middleware threads left in the default class (see :func:`tune_process`).
DEFAULT_CLASS_THREADS = ("dds.asyn",)


def _thread_name(tid: int) -> str:
    try:
        with open(f"/proc/self/task/{tid}/comm", encoding="utf-8") as stream:
            return stream.read().strip()
    except OSError:
        return ""


def to_default_class(pid="self") -> None:
    """Put every thread of process ``pid`` (one of this user's) back in the default class.

    ``SCHED_FIFO`` nodes that are always runnable (a lock-step loop releasing torques
    ahead keeps both cores busy) leave a default-class process almost nothing (the kernel
    keeps it 5 %): ``dosc-ros run`` demotes them before it takes their last statuses at a
    stop request. Lowering one's own processes needs no privilege.
    """
    try:
        tids = [int(tid) for tid in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        return
    for tid in tids:
        try:
            os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
        except (OSError, AttributeError):
            pass   # a thread (or the process) that ended meanwhile, or no scheduler call


def fifo_refusal() -> str | None:
    """Why ``SCHED_FIFO`` is not permitted here, or None when it is (tried and undone)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        return None
    except (OSError, AttributeError) as exc:
        return str(getattr(exc, "strerror", None) or exc)


def reset_fifo() -> None:
    """Every thread of this process back to the default class (undoes ``fifo``; a test
    that ran its in-process loop under the suite's scheduling)."""
    to_default_class()


def default_class() -> None:
    """This (new) process in the default class: a ``preexec_fn`` for a child started from a
    ``SCHED_FIFO`` thread, which would otherwise inherit the class through ``exec``; a
    node then applies its own settings (:func:`tune_process`)."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass


def tune_process(role: str, what=None) -> list[str]:
    """Apply ``what`` (default :func:`requested`) to this process; one line per setting."""
    what = requested() if what is None else tuple(what)
    lines = []
    fifo_refused = False
    if "fifo" in what:
        try:
            for tid in _threads():
                if _thread_name(tid).startswith(DEFAULT_CLASS_THREADS):
                    continue
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
            lines.append(f"scheduling: SCHED_FIFO priority {FIFO_PRIORITY}")
        except (OSError, AttributeError) as exc:
            fifo_refused = True
            reason = getattr(exc, "strerror", None) or exc
            lines.append(f"scheduling: SCHED_FIFO not permitted ({reason}); default class kept")
    if "affinity" in what and fifo_refused:
        lines.append("affinity: not set (only with SCHED_FIFO)")
    elif "affinity" in what and hasattr(os, "sched_setaffinity"):
        cores = sorted(os.sched_getaffinity(0))
        if role not in ROLE_INDEX:
            core = None   # the composed suite: one process, no core of its own to pick
        elif len(cores) >= 3:
            core = cores[ROLE_INDEX[role] % len(cores)]
        elif len(cores) == 2:
            core = cores[1] if role == "controller" else cores[0]
        else:
            core = None
        if core is None:
            lines.append(f"affinity: not set ({role} process, {len(cores)} core(s))")
        else:
            for tid in _threads():
                os.sched_setaffinity(tid, {core})
            lines.append(f"affinity: core {core} of {cores}")
    if "gc" in what:
        gc.collect()
        gc.freeze()
        gc.set_threshold(100_000, 50, 100)
        lines.append("gc: start-up objects frozen, generation-0 threshold 100000")
    return lines

