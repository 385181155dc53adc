"""A run's output folder: claimed before the run, written whole whatever happens.

- :func:`lock_out_dir` takes an advisory lock on the folder (``flock`` on
  :data:`LOCK_NAME` in it) for the whole command, so a second command into the
  same folder is refused with one line naming the holder's pid, before it
  touches anything (exit 2). The lock file is removed when the command ends
  (a killed command leaves it, unlocked: the next command takes it over).
- :func:`claim_out_dir` locks and creates ``--out``, refuses a folder that holds another
  run's files unless ``--overwrite`` (which removes exactly those files: the
  names of :func:`run_files`, their ``.tmp`` leftovers and ``logs/<role>.log``,
  nothing else), checks that the folder can be written (a probe file) and
  that the disk has room for the files the run will write (the trajectory, the
  bag and its working record), and that its working set fits in memory, all
  before the simulation starts.
- :class:`SignalGuard` notes SIGINT, SIGTERM and SIGHUP instead of acting on
  them, so the simulation stops at a sample boundary and files being
  written are finished first: the command then exits 130 with whole files.
- :func:`write_run_outputs` writes ``trajectory.csv``, ``summary.json`` and
  the figures, each through a ``.tmp`` file renamed into place; on an
  ``OSError`` (a full disk) it removes the partial file and raises
  :class:`OutputError` naming what was kept (one line, exit 2).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import shutil
import signal
import stat
import sys
from pathlib import Path

from ..safe_files import open_new_file
from ..errors import CommandLineError

#: Files a run (simulate or run) writes into its folder, besides the figures
#: (:func:`run_files`: plotting and numpy are imported only when a command needs them).
RUN_DATA_FILES = ("trajectory.csv", "summary.json", "ros_params.yaml")
#: Sub-folder of the node logs of ``run`` and the files in it.
LOG_DIR, LOG_FILES = "logs", ("plant.log", "actuator.log", "controller.log")
#: The run's ROS 2 bag (``dosc_ros.ros.bag``: rosbags writes these two files in ``bag/``).
BAG_FILES = ("bag/metadata.yaml", "bag/bag.mcap")
#: Bytes per value of ``trajectory.csv`` used to tell whether a run's file fits on the disk
#: (measured: 18.7 on a 500-sample and 19.9 on a 30000-sample Example 1 run; ``repr`` of a
#: double is 3 to 24 characters).
CSV_BYTES_PER_VALUE = 20
#: Room kept free for the summary and the figures (measured: 0.2 MB for the eight PNGs).
FIGURE_BYTES = 400_000
#: Share of the available memory a run's record may plan to use.
MEMORY_SHARE = 0.8
#: Name of the file written to probe whether the output folder can be written.
PROBE_NAME = ".dosc-write-probe.tmp"
#: The lock file of a folder a command writes into (it holds the command's pid).
LOCK_NAME = ".dosc-lock"
#: Prefix of a command's working folder inside ``--out`` (``run``'s node records); removed
#: when the command ends, and a killed command's by the next one that takes the lock.
WORK_PREFIX = ".dosc-work-"
#: The bag's staging folder (``dosc_ros.ros.bag``), a killed command's removed the same way.
BAG_STAGING = ".bag.writing"


class OutputError(CommandLineError):
    """The output folder cannot take the run's files (one line, exit status 2)."""


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc)


class FolderLock:
    """An exclusive advisory lock (``flock``) on ``<folder>/.dosc-lock``.

    The file holds ``<pid> <command>`` of the holder. :meth:`release` removes the
    file and then drops the lock; a command that is killed leaves the file, whose
    lock the system has dropped: the next command takes it over.
    """

    def __init__(self, folder, command: str):
        self.folder, self.command = Path(folder), command
        self.path = self.folder / LOCK_NAME
        self._fd = None

    def acquire(self) -> None:
        """Take the lock; :class:`OutputError` (one line, the holder's pid) if it is held."""
        while True:
            try:   # never through a symlink: it would truncate and write the user's file
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK,
                             0o644)
            except OSError as exc:
                if os.path.islink(self.path):
                    raise OutputError(f"--out: {str(self.path)!r} is a symlink, not a lock "
                                      "file of dosc-ros; remove it (its target is left "
                                      "alone) or choose another folder") from None
                raise OutputError(f"--out: cannot write into {str(self.folder)!r}: "
                                  f"{_reason(exc)}") from None
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                os.close(fd)
                raise OutputError(f"--out: {str(self.path)!r} is not a regular file; remove "
                                  "it or choose another folder")
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = lock_holder(fd)
                os.close(fd)
                raise OutputError(f"--out: {str(self.folder)!r} is in use by another "
                                  f"dosc-ros command ({holder}); wait until it ends or "
                                  "choose another folder") from None
            # The holder may have removed the file between our open and our lock: then
            # this lock is on a file no one else will open; take the one at the path.
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(self.path))
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        try:
            write_lock_holder(fd, self.command)
        except OSError as exc:       # a full disk: leave no lock file behind
            with contextlib.suppress(OSError):
                self.path.unlink()
            os.close(fd)
            raise OutputError(f"--out: cannot write into {str(self.folder)!r}: "
                              f"{_reason(exc)}") from None
        self._fd = fd

    def release(self) -> None:
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            self.path.unlink()       # while still locked: no one can take a stale file
        os.close(self._fd)
        self._fd = None


def write_lock_holder(fd, command: str) -> None:
    """Write ``<pid> <command>`` into the lock file ``fd`` this process holds (``OSError``
    if it cannot: a full disk, a file opened to read only)."""
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()} {command}\n".encode(), 0)


def lock_holder(fd) -> str:
    """``pid N, command`` of a lock file's holder as :func:`write_lock_holder` wrote it,
    else ``pid unknown``."""
    try:
        text = os.pread(fd, 200, 0).decode("utf-8", "replace").split(None, 1)
    except OSError:
        text = []
    if text and text[0].isdigit():
        return f"pid {text[0]}" + (f", {text[1].strip()}" if len(text) > 1 else "")
    return "pid unknown"


#: Folders locked by this process: folder (resolved) -> its lock, until :func:`release_out_dirs`.
_LOCKS: dict[Path, FolderLock] = {}


def lock_out_dir(folder, command: str | None = None) -> FolderLock:
    """Lock ``folder`` (which must exist) for this command, until :func:`release_out_dirs`
    (the command line calls it when the command ends) or the process ends.

    A folder this process has locked already is not locked twice.
    """
    key = Path(folder).resolve()
    lock = _LOCKS.get(key)
    if lock is None:
        lock = FolderLock(folder, command or "dosc-ros " + " ".join(sys.argv[1:2]))
        lock.acquire()
        _LOCKS[key] = lock
    return lock


def release_out_dirs() -> None:
    """Release every folder lock this process holds (the lock files are removed)."""
    while _LOCKS:
        _LOCKS.popitem()[1].release()


def remove_stale_work(out_dir) -> None:
    """Remove a killed command's working folders in ``out_dir`` (this command holds the lock:
    no other one uses them)."""
    out_dir = Path(out_dir)
    for path in list(out_dir.glob(WORK_PREFIX + "*")) + [out_dir / BAG_STAGING]:
        if path.is_dir():
            shutil.rmtree(path, ignore_errors=True)


def run_files() -> tuple[str, ...]:
    """Files a run (simulate or run) writes into its folder: the data and the figures."""
    from ..plotting import RUN_FIGURES
    return RUN_DATA_FILES + RUN_FIGURES


def previous_run_files(out_dir) -> list[Path]:
    """The files of an earlier run in ``out_dir`` (known names and their ``.tmp`` leftovers)."""
    out_dir = Path(out_dir)
    found = []
    for name in run_files() + BAG_FILES:
        for candidate in (out_dir / name, out_dir / f"{name}.tmp"):
            if candidate.is_file():
                found.append(candidate)
    logs = out_dir / LOG_DIR
    if logs.is_dir():
        found += [logs / name for name in LOG_FILES if (logs / name).is_file()]
    return found


def claim_out_dir(path, overwrite: bool = False, csv_bytes: int = 0,
                  say=None, other_bytes: dict | None = None, figures: bool = True) -> Path:
    """Lock and create (or take over) the output folder of one run, before the run starts.

    Parameters
    ----------
    path : str or Path
        ``--out``.
    overwrite : bool
        ``--overwrite``: remove an earlier run's files (:func:`previous_run_files`)
        instead of refusing the folder.
    csv_bytes : int
        The estimated size of the run's ``trajectory.csv`` (:func:`csv_size_estimate`).
    say : callable, optional
        ``say(line)`` for the one line saying what was cleared.
    other_bytes : dict, optional
        What else the run writes into the folder: its name (``the bag``) -> estimated bytes.
    figures : bool
        False (``--no-figures``): no room is kept for the figures.

    Raises
    ------
    OutputError
        Another command holds the folder (:func:`lock_out_dir`), the folder cannot
        be created or written, holds another run's files (without ``overwrite``),
        or its disk has no room for the run.
    """
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out: {str(path)!r} is a file, not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"--out: cannot create {str(path)!r}: {_reason(exc)}") from None
    lock_out_dir(out)      # first: a second command touches none of the first's files
    old = previous_run_files(out)
    if old and not overwrite:
        names = ", ".join(str(p.relative_to(out)) for p in old[:4]) + \
            (f" and {len(old) - 4} more" if len(old) > 4 else "")
        raise OutputError(f"--out: {str(path)!r} holds another run's files ({names}); "
                          "pass --overwrite to replace them, or choose a new folder")
    for file in old:      # first: on a nearly full disk their room is the run's
        try:
            file.unlink()
        except OSError as exc:
            raise OutputError(f"--out: cannot remove the earlier run's {file}: "
                              f"{_reason(exc)}") from None
    if old and (out / "bag").is_dir() and not any((out / "bag").iterdir()):
        (out / "bag").rmdir()
    if old and say is not None:
        say(f"--overwrite: removed {len(old)} file(s) of the earlier run in {out}")
    remove_stale_work(out)
    probe(out)
    check_disk(out, csv_bytes, other_bytes, figures, path)
    return out


def check_disk(out, csv_bytes: int, other_bytes: dict | None = None, figures: bool = True,
               label=None) -> None:
    """Refuse (:class:`OutputError`) a run whose files do not fit on ``out``'s disk: the
    trajectory of ``csv_bytes``, ``other_bytes`` (name -> bytes) and, unless ``figures``
    is False (``--no-figures``), room for the figures."""
    others = {name: size for name, size in (other_bytes or {}).items() if size}
    figure_bytes = FIGURE_BYTES if figures else 0
    need = csv_bytes + sum(others.values()) + figure_bytes
    free = shutil.disk_usage(out).free
    if csv_bytes and need > free:
        rest = "".join(f", {name} about {size / 1e6:.3g} MB" for name, size in others.items())
        figure_text = (f" and the figures about {FIGURE_BYTES / 1e6:g} MB" if figures
                       else " (no figures)")
        raise OutputError(f"--out: {str(label or out)!r} has {free / 1e6:.3g} MB free; this "
                          f"run's trajectory.csv needs about {csv_bytes / 1e6:.3g} MB "
                          f"({CSV_BYTES_PER_VALUE} bytes a value){rest}{figure_text}")


def probe(out_dir) -> None:
    """Write, sync and remove a small file in ``out_dir``; :class:`OutputError` if it fails."""
    target = Path(out_dir) / PROBE_NAME
    try:
        with open_new_file(target, binary=True) as stream:
            stream.write(b"\0" * 4096)
            stream.flush()
            os.fsync(stream.fileno())
    except OSError as exc:
        with contextlib.suppress(OSError):
            target.unlink(missing_ok=True)
        raise OutputError(f"--out: cannot write into {str(out_dir)!r}: {_reason(exc)}") \
            from None
    try:
        target.unlink()
    except OSError as exc:
        raise OutputError(f"--out: cannot remove files in {str(out_dir)!r}: "
                          f"{_reason(exc)}") from None


#: Bytes per sample of the bag (``bag/bag.mcap``): measured 1047 on an Example 1 run (seven
#: messages a sample, each array with its field labels).
BAG_BYTES_PER_SAMPLE = 1100


def disk_needs(samples: int, n: int, bag: bool = True, records: int = 0) -> dict:
    """What a run of ``samples`` writes into its folder beside ``trajectory.csv``: the bag
    and the working record (the trajectory, 8 bytes a value, or ``records`` bytes a sample
    of ``run``'s node and recorder records), named -> bytes."""
    from ..core.recording import trajectory_columns
    working = records or 8 * len(trajectory_columns(n))
    return {"the bag": samples * BAG_BYTES_PER_SAMPLE if bag else 0,
            "the working record": samples * working}


def csv_size_estimate(samples: int, n: int) -> int:
    """Bytes of a ``trajectory.csv`` of ``samples`` rows of an order-``n`` run."""
    from ..core.recording import trajectory_columns
    return samples * len(trajectory_columns(n)) * CSV_BYTES_PER_VALUE


def available_memory() -> int | None:
    """``MemAvailable`` of ``/proc/meminfo`` in bytes (None where there is none)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as stream:
            for line in stream:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


#: Memory that drawing the figures takes (matplotlib, its buffers, the points drawn):
#: measured 0.23 GB for a 0.3 and 0.30 GB for a 1.8 million-sample run.
FIGURE_MEMORY = 300_000_000
#: Rows a run whose figures are drawn sample by sample keeps for them (``plotting``).
FIGURE_ROWS = 100_000


def working_set_bytes(width: int, figures: bool = True) -> int:
    """Memory a ``simulate`` or ``run`` of any length holds beside the interpreter: the
    records' chunks in memory (spilled to disk beyond that), the rows kept for the
    figures and matplotlib. It does not grow with the run's duration."""
    from ..core.chunked_rows import CHUNK_ROWS, RESIDENT_CHUNKS
    chunks = 4 * RESIDENT_CHUNKS * CHUNK_ROWS * 8 * width   # up to four tables of that width
    return chunks + ((FIGURE_MEMORY + FIGURE_ROWS * 8 * width) if figures else 0)


def check_memory(need: int, what: str) -> None:
    """Refuse (:class:`OutputError`) a command whose working set of ``need`` bytes would not
    fit in the available memory."""
    have = available_memory()
    if have is not None and need > MEMORY_SHARE * have:
        raise OutputError(f"{what}: the run needs about {need / 1e9:.3g} GB of memory, "
                          f"{have / 1e9:.3g} GB is available")


class SignalGuard:
    """Within ``with``: SIGINT, SIGTERM and SIGHUP are noted, never raised.

    The first one prints ``label: <signal> received: <doing>`` once (unless
    ``quiet``); :attr:`signum` holds the first signal (None without one). The
    previous handlers come back on exit.
    """

    SIGNALS = tuple(s for s in (getattr(signal, name, None)
                                for name in ("SIGINT", "SIGTERM", "SIGHUP")) if s is not None)

    def __init__(self, label: str, doing: str = "finishing the output files first",
                 quiet: bool = False):
        self.label, self.doing, self.quiet = label, doing, quiet
        self.signum = None
        self._previous = {}

    def _note(self, signum, frame):
        if self.signum is None:
            self.signum = signum
            if not self.quiet:
                print(f"{self.label}: {signal.Signals(signum).name} received: {self.doing}",
                      file=sys.stderr, flush=True)

    def requested(self) -> bool:
        return self.signum is not None

    def __enter__(self):
        for signum in self.SIGNALS:
            self._previous[signum] = signal.signal(signum, self._note)
        return self

    def __exit__(self, *exc):
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        return False


@contextlib.contextmanager
def output_errors(out_dir, what: str | None = None):
    """Turn an ``OSError`` while writing into ``out_dir`` into one line (:class:`OutputError`)
    naming the file (or ``what``)."""
    try:
        yield
    except OSError as exc:
        full = " (disk full)" if exc.errno in (errno.ENOSPC, errno.EDQUOT) else ""
        name = Path(exc.filename).name if exc.filename else (what or "a file")
        raise OutputError(f"--out: writing {name} into {str(out_dir)!r} failed{full}: "
                          f"{_reason(exc)}") from None


def run_title(summary: dict) -> str:
    """``example 1, paper, tau = 0.1 s``: the figures' title of a run."""
    tau = summary.get("tau")
    tau = f"{tau:g} s" if isinstance(tau, (int, float)) else f"{tau} (s)"
    source = (f"example {summary['example']}" if summary.get("example") is not None
              else f"plant {summary.get('plant')}")
    return f"{source}, {summary.get('method')}, tau = {tau}"


def write_run_outputs(out_dir, trajectory, summary: dict, figures: bool = True,
                      params: dict | None = None) -> list[str]:
    """``trajectory.csv``, ``summary.json``, then (optionally) the figures; the names written.

    ``trajectory`` (:class:`~dosc_ros.core.recording.TrajectoryRows`) is read block by
    block, so memory does not grow with the run. Each file appears whole or not at all.
    On an ``OSError`` the partial file is removed and :class:`OutputError` says what
    failed and which files are complete.
    """
    from ..core.recording import write_summary
    from ..plotting import draw_run_figures

    out_dir = Path(out_dir)
    written: list[str] = []
    step = "trajectory.csv"
    try:
        trajectory.write_csv(out_dir / "trajectory.csv")
        written.append(step)
        step = "summary.json"
        write_summary(out_dir / "summary.json", summary)
        written.append(step)
        if figures and len(trajectory):
            step = "the figures"
            draw_run_figures(trajectory, out_dir, run_title(summary), summary, params)
            written.append("the figures")
    except OSError as exc:
        for name in run_files():
            with contextlib.suppress(OSError):
                (out_dir / f"{name}.tmp").unlink(missing_ok=True)
        full = " (disk full)" if exc.errno in (errno.ENOSPC, errno.EDQUOT) else ""
        if step == "the figures":
            pngs = run_files()[len(RUN_DATA_FILES):]
            drawn = sum((out_dir / name).is_file() for name in pngs)
            written.append(f"{drawn} of {len(pngs)} figures")
        kept = (f"kept {', '.join(written)} (complete)" if written
                else "no output file was written")
        raise OutputError(f"--out: writing {step} into {str(out_dir)!r} failed{full}: "
                          f"{_reason(exc)}; {kept}") from None
    return written
