"""dosc_ros: adaptive neural DSC with disturbance observers and input-delay compensation."""

# The console script ``dosc-ros`` imports this package first (``from dosc_ros.cli import
# main``): a Ctrl-C from its first line on must be noted, not raised as a traceback from
# the middle of an import. So the handler is installed here, before anything else runs,
# and with the builtin ``_signal`` (``import signal`` is Python code on top of ``enum``
# and can itself be interrupted). No calls before the handler is in place: Python runs a
# pending signal's handler only between calls. Any other process importing the package
# (tests, nodes; a multiprocessing child given the parent's sys.argv, whose orig_argv is
# its own) keeps its handlers. dosc_ros.cli.main turns a noted signal into exit 130.
import sys as _sys
import _signal

#: Signals noted while the console script imports the package (see :func:`_note_early`).
_early_signals: list[int] = []


def _note_early(signum, frame):
    """A Ctrl-C or SIGTERM during the first imports: noted for dosc_ros.cli.main."""
    _early_signals.append(signum)


if _sys.argv and _sys.argv[0][-8:] == "dosc-ros" and _sys.argv[0] in _sys.orig_argv:
    _signal.signal(_signal.SIGINT, _note_early)
    _signal.signal(_signal.SIGTERM, _note_early)

__version__ = "0.1.0"
