"""Files opened without trusting what a folder holds (no symlink followed).

Outside :mod:`dosc_ros.core` on purpose: importing it loads nothing else (the commands'
start-up imports only what they need; ``dosc_ros.core`` loads numpy and every model).
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path


def open_new_file(path, binary: bool = False):
    """Open ``path`` for writing as a new file of its own: a file or symlink already there
    is removed (the link, never its target) and the file created with ``O_EXCL |
    O_NOFOLLOW``, so a symlink planted at a temporary name cannot redirect the write."""
    path = Path(path)
    with contextlib.suppress(FileNotFoundError):
        os.unlink(path)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o644)
    if binary:
        return os.fdopen(fd, "wb")
    return os.fdopen(fd, "w", newline="", encoding="utf-8")
