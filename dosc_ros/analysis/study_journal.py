"""A study's journal, ``runs.jsonl``: one JSON line per finished run, keyed by the run's hash.

A study appends each outcome as it comes (flushed and synced), so one interrupted and
started again reads what was done (:func:`read_journal_counted`) and runs only the rest.
A line that is not JSON (torn by the interruption) or not an outcome of
:data:`JOURNAL_SCHEMA` is skipped and counted; its run is run again.
"""

from __future__ import annotations

import json
import os
from contextlib import contextmanager
from pathlib import Path

from ..core.parameters import ConfigError

JOURNAL = "runs.jsonl"


_NUMBER, _NULL_NUMBER = (int, float), (int, float, type(None))
#: The fields of a journal line (:func:`execute`) and the JSON types each may hold: a line
#: with another field or type (bool is not a number here) is not taken.
JOURNAL_SCHEMA = {
    "key": (str,), "tau": _NUMBER, "tau_constant": (bool,), "verdict": (str,),
    "finished": (bool,), "diverged_at": _NULL_NUMBER, "rms_error": _NULL_NUMBER,
    "rms_error_last10s": _NULL_NUMBER, "max_abs_error_last10s": _NULL_NUMBER,
    "max_abs_v": _NULL_NUMBER, "steps": (int,), "escape_time": _NULL_NUMBER,
    "diagnosis": (str, type(None)), "wall_s": _NULL_NUMBER,
}
JOURNAL_REQUIRED = ("key", "tau", "verdict")


def journal_entry_error(entry) -> str | None:
    """Why a decoded journal line is not a run's outcome (:data:`JOURNAL_SCHEMA`), or None."""
    if not isinstance(entry, dict):
        return f"not an object: {type(entry).__name__}"
    for name in JOURNAL_REQUIRED:
        if name not in entry:
            return f"no {name!r}"
    for name, value in entry.items():
        allowed = JOURNAL_SCHEMA.get(name)
        if allowed is None:
            return f"unknown field {name!r}"
        if not isinstance(value, allowed) or (isinstance(value, bool)
                                              and bool not in allowed):
            return f"{name!r} is a {type(value).__name__}"
    return None


def read_journal(path) -> dict:
    """``{key: outcome}`` of the runs a journal holds (:func:`read_journal_counted`)."""
    return read_journal_counted(path)[0]


def read_journal_counted(path) -> tuple[dict, int]:
    """``({key: outcome}, bad)``: the runs a journal holds and the number of lines skipped,
    those that are not JSON (a torn last line) or not an outcome of :data:`JOURNAL_SCHEMA`
    (valid JSON of another shape or type, which would break the results table)."""
    done, bad = {}, 0
    path = Path(path)
    if not path.is_file():
        return done, bad
    with open(path, encoding="utf-8", errors="replace") as stream:
        for line in stream:
            if not line.strip():
                continue
            try:
                outcome = json.loads(line)
            except ValueError:
                bad += 1
                continue
            if journal_entry_error(outcome) is not None:
                bad += 1
                continue
            done[outcome["key"]] = outcome
    return done, bad


@contextmanager
def appending(path):
    """Open the journal ``path`` for appending; yield ``record(outcome)``, which writes one
    line, flushes and syncs it.

    A torn last line (an interrupted write) is ended first, so the next outcome starts a
    line of its own.

    Raises
    ------
    ConfigError
        Named ``--out``: ``path`` is a symlink (appending would write through it into
        another file).
    """
    path = Path(path)
    if path.is_symlink():
        raise ConfigError("--out", f"{path} is a symlink, not a journal of dosc-ros; "
                                   "remove it (its target is left alone) or choose another "
                                   "folder")
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_APPEND | os.O_NOFOLLOW, 0o644)
    with os.fdopen(fd, "a+", encoding="utf-8") as stream:
        stream.seek(0, os.SEEK_END)
        if stream.tell() > 0:
            stream.seek(stream.tell() - 1)
            if stream.read(1) != "\n":
                stream.write("\n")     # a line torn by an interruption ends here

        def record(outcome: dict) -> None:
            stream.write(json.dumps(outcome) + "\n")
            stream.flush()
            os.fsync(stream.fileno())

        yield record
