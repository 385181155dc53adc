"""Remove the Fast DDS shared-memory files that killed processes left (as `fastdds shm clean`).

Lists (``--dry-run``) or removes the files of ``/dev/shm`` that no process maps or holds
open and that are older than ``--min-age`` seconds (see
:mod:`dosc_ros.ros.shared_memory`); running ROS 2 programs keep theirs.
"""

from __future__ import annotations

import math
from pathlib import Path

from ..errors import CommandLineError
from ..ros.shared_memory import MIN_AGE, SHM_DIR, remove, stale_files


def add_arguments(parser) -> None:
    parser.add_argument("--dry-run", action="store_true", help="list, do not remove")
    parser.add_argument("--min-age", type=float, default=MIN_AGE,
                        help=f"only files unchanged for this many seconds (default {MIN_AGE:g})")
    parser.add_argument("--dir", default=str(SHM_DIR), help=f"where to look (default {SHM_DIR})")


def main(args) -> int:
    if not (math.isfinite(args.min_age) and args.min_age >= 0):
        raise CommandLineError(f"--min-age: expected a finite number of seconds >= 0, got "
                               f"{args.min_age}")
    directory = Path(args.dir)
    if not directory.is_dir():
        raise CommandLineError(f"--dir: '{directory}' is not a folder")
    stale = stale_files(directory, args.min_age)
    mib = stale.size / 2**20
    if args.dry_run:
        for path in stale.paths:
            print(path)
        print(f"{len(stale.paths)} stale Fast DDS files ({mib:.1f} MiB) in {directory}; "
              "nothing removed (--dry-run)")
        return 0
    removed = remove(stale)
    print(f"removed {removed} stale Fast DDS files ({mib:.1f} MiB) from {directory}")
    return 0
