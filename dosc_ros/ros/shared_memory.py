"""Fast DDS's shared-memory files left behind by processes that were killed.

Fast DDS (the default middleware of the wheels) gives every participant segments in
``/dev/shm`` (``fastdds_<id>``, ``fastdds_<id>_el``) and every port a segment and a named
semaphore (``fastdds_port<N>``, ``sem.fastdds_port<N>_mutex``). A participant that is
SIGKILLed (a crash, a test of one, ``kill -9``) cannot remove them: they stay in memory
(``/dev/shm`` is RAM) and a stale port file of a domain has been seen to stop the nodes of
that domain from hearing each other on one machine while other domains worked. With a
full ROS 2 installation ``fastdds shm clean`` removes them; the wheels do not ship it.

A file here is stale when no process maps it or holds it open (``/proc/<pid>/maps`` and
``/proc/<pid>/fd``) and it has not changed for ``min_age`` seconds (a participant that is
starting may have created a file and not mapped it yet). Files are compared by device and
inode, never by the spelling of a path: ``--dir`` reached through a symlink or a relative
path sees the same files in use.
"""

from __future__ import annotations

import os
import stat
import time
from collections import namedtuple
from pathlib import Path

SHM_DIR = Path("/dev/shm")
PREFIXES = ("fastdds_", "sem.fastdds_")
#: A file younger than this (s) is never taken for stale.
MIN_AGE = 60.0


class StaleFiles(namedtuple("StaleFiles", ["paths", "size"])):
    """The stale files found (``paths``, a tuple of Path) and their total ``size`` in bytes.

    A named tuple, not a dataclass: ``dataclasses`` (and ``inspect`` with it) would cost
    every ``dosc-ros`` start-up, ``--help`` included, for this one record.
    """

    __slots__ = ()


FileKey = tuple[int, int]


def file_key(path) -> FileKey | None:
    """``(st_dev, st_ino)`` of the file at ``path`` (symlinks followed), None if it is gone."""
    try:
        info = os.stat(path)
    except OSError:
        return None
    return info.st_dev, info.st_ino


def _maps_key(fields: list[str]) -> FileKey | None:
    """The device and inode of one ``/proc/<pid>/maps`` line (None for an anonymous map)."""
    try:
        major, minor = (int(part, 16) for part in fields[3].split(":"))
        inode = int(fields[4])
    except (ValueError, IndexError):
        return None
    return (os.makedev(major, minor), inode) if inode else None


def files_in_use(proc: Path = Path("/proc")) -> set[FileKey]:
    """The device and inode of every file any process of this machine maps or holds open."""
    used = set()
    for pid in (entry for entry in _listdir(proc) if entry.isdigit()):
        try:
            with open(proc / pid / "maps", encoding="utf-8", errors="replace") as maps:
                for line in maps:
                    key = _maps_key(line.split(None, 5))
                    if key is not None:
                        used.add(key)
        except OSError:
            pass   # a process that ended, or one we may not read
        for fd in _listdir(proc / pid / "fd"):
            key = file_key(proc / pid / "fd" / fd)   # stat follows the link to the file
            if key is not None:
                used.add(key)
    return used


def stale_files(directory: Path = SHM_DIR, min_age: float = MIN_AGE,
                in_use: set[FileKey] | None = None, now: float | None = None) -> StaleFiles:
    """Fast DDS files in ``directory`` that no process uses and that are ``min_age`` s old.

    Raises
    ------
    ValueError
        ``min_age`` negative or not finite.
    """
    if not (min_age >= 0 and min_age != float("inf")):
        raise ValueError(f"min_age: expected a finite number of seconds >= 0, got {min_age!r}")
    in_use = files_in_use() if in_use is None else in_use
    now = time.time() if now is None else now
    found, size = [], 0
    for name in sorted(_listdir(directory)):
        if not name.startswith(PREFIXES):
            continue
        path = directory / name
        try:
            info = path.lstat()
        except OSError:
            continue
        if not stat.S_ISREG(info.st_mode):
            continue       # a symlink or folder named like one is not Fast DDS's
        if (info.st_dev, info.st_ino) in in_use or now - info.st_mtime < min_age:
            continue
        found.append(path)
        size += info.st_size
    return StaleFiles(tuple(found), size)


def remove(stale: StaleFiles) -> int:
    """Remove the files of ``stale``; the number removed (one already gone is skipped)."""
    removed = 0
    for path in stale.paths:
        try:
            path.unlink()
            removed += 1
        except FileNotFoundError:
            pass
    return removed


def _listdir(path: Path) -> list[str]:
    try:
        return os.listdir(path)
    except OSError:
        return []
