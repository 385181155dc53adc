"""One suite per ROS domain and namespace on a host: an advisory lock `run` holds.

Two suites on the same domain and namespace would hear each other. Between hosts, `run`
can only find another suite on the ROS graph, and DDS discovery under load takes from
milliseconds to several seconds (measured: none of a running suite's participants seen
for 2.2 s at load 11), so a look of any fixed length can miss one. On one host a lock is
certain and instant: a ``flock`` on a file named by the network namespace, the domain and
the namespace, which the system drops when its holder exits, however it exits.

The files stay (empty but for the holder's line) in :data:`LOCK_DIR`: removing one while
another process opens it would let two runs hold "the" lock.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import stat
import tempfile
from pathlib import Path

from .outputs import lock_holder, write_lock_holder

#: Where the locks are: shared by every user of the host, sticky like /tmp.
LOCK_DIR = Path(tempfile.gettempdir()) / "dosc_ros-suites"


class SuiteLockUnavailable(OSError):
    """The lock cannot be taken or checked (the folder or the file is not usable)."""


def lock_path(domain: str, namespace: str) -> Path:
    """The lock file of suites on ROS domain ``domain`` under ``namespace`` in this network
    namespace (suites in two network namespaces cannot hear each other on localhost)."""
    try:
        network = os.stat("/proc/self/ns/net").st_ino
    except OSError:
        network = 0
    name = namespace.strip("/").replace("/", ".") or "_root"
    return LOCK_DIR / f"net{network}-domain{domain}-{name}.lock"


def _lock_dir() -> Path:
    """:data:`LOCK_DIR`, made if missing; a symlink or a non-folder there is refused."""
    with contextlib.suppress(FileExistsError):
        LOCK_DIR.mkdir(mode=0o777)
        os.chmod(LOCK_DIR, 0o1777)          # every user's runs take their locks here
    info = os.lstat(LOCK_DIR)
    if not stat.S_ISDIR(info.st_mode):
        raise SuiteLockUnavailable(f"{LOCK_DIR} is not a folder")
    return LOCK_DIR


def _open(path: Path) -> tuple[int, bool]:
    """``(fd, writable)``: another user's lock file is opened to read (flock needs no
    write access), never through a symlink."""
    flags = os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC
    try:
        return os.open(path, os.O_RDWR | os.O_CREAT | flags, 0o644), True
    except PermissionError:
        return os.open(path, os.O_RDONLY | flags), False


@contextlib.contextmanager
def suite_lock(domain: str, namespace: str, holder: str):
    """Hold the lock of ``(domain, namespace)`` on this host for the ``with`` block.

    Yields ``None`` when this process holds it (its file then names this process and
    ``holder``), or who holds it (``"pid <pid>, <holder>"``) when another does.

    Raises
    ------
    SuiteLockUnavailable
        The lock folder or file cannot be used (a symlink, no permission, a full disk).
    """
    try:
        path = _lock_dir() / lock_path(domain, namespace).name
        fd, writable = _open(path)
    except OSError as exc:
        raise SuiteLockUnavailable(f"{LOCK_DIR}: {exc.strerror or exc}") from None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise SuiteLockUnavailable(f"{path} is not a regular file")
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            yield lock_holder(fd)
            return
        if writable:
            with contextlib.suppress(OSError):   # the line is a courtesy; the lock is the flock
                write_lock_holder(fd, holder)
        yield None
    finally:
        os.close(fd)
