"""The ``dosc-ros`` command line: simulate, run, record, sweep, margin, study, bench, echo,
param."""

from __future__ import annotations

import _signal
import sys

from . import _early_signals, _note_early

if __name__ == "__main__":
    # ``python -m dosc_ros.cli``: the package saw argv[0] "-m" and installed nothing.
    _signal.signal(_signal.SIGINT, _note_early)
    _signal.signal(_signal.SIGTERM, _note_early)

import argparse  # noqa: E402 - after the early signal handler, on purpose
import signal  # noqa: E402

from .commands.subcommands import add_module_subcommands  # noqa: E402
from .errors import EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, CommandLineError  # noqa: E402

#: Subcommand -> module with ``add_arguments(parser)`` and ``main(args) -> int``.
SUBCOMMANDS = {
    "simulate": "dosc_ros.commands.simulate",
    "run": "dosc_ros.commands.run",
    "record": "dosc_ros.commands.record",
    "sweep": "dosc_ros.commands.sweep",
    "margin": "dosc_ros.commands.margin",
    "study": "dosc_ros.commands.study",
    "tune": "dosc_ros.commands.tune",
    "bench": "dosc_ros.commands.bench",
    "echo": "dosc_ros.commands.echo",
    "param": "dosc_ros.commands.param",
    "clean-shm": "dosc_ros.commands.clean_shm",
}

class _Parser(argparse.ArgumentParser):
    def error(self, message):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def build_parser(argv=None) -> argparse.ArgumentParser:
    """The whole parser; with ``argv`` only the sub-command it names gets its arguments
    (``--help`` and a bad word then cost no command's imports)."""
    parser = _Parser(prog="dosc-ros", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    add_module_subcommands(sub, SUBCOMMANDS, "handler", argv)
    return parser


def main(argv=None) -> int:
    """Parse ``argv`` and run the subcommand; its exit status.

    A Ctrl-C at any point, the imports of the first fraction of a second
    included, ends with one line and status 130, never a traceback.
    """
    command = "dosc-ros"
    # Started by the console script: the signals stay only noted while the parser imports
    # the command's module (a KeyboardInterrupt raised inside a library's import can come
    # out as another error, or be swallowed by it), and are raised from the command on.
    console = signal.getsignal(signal.SIGINT) is _note_early
    _raised_signals.clear()
    # SIGTERM ends a command the way Ctrl-C does (KeyboardInterrupt, status 130); the
    # commands defer both while they write their files.
    previous_sigterm = signal.getsignal(signal.SIGTERM)
    if not console:
        signal.signal(signal.SIGTERM, _interrupt)
    try:
        try:
            words = sys.argv[1:] if argv is None else list(map(str, argv))
            parser = build_parser(words)
            args = parser.parse_args(words)
            command = f"dosc-ros {args.command}"
            if console:
                signal.signal(signal.SIGINT, _interrupt)
                signal.signal(signal.SIGTERM, _interrupt)
                sys.unraisablehook = _quiet_interrupts(sys.unraisablehook)
            if _early_signals:
                raise KeyboardInterrupt
            try:
                status = int(args.handler(args) or 0)
            except Exception as exc:
                if _was_interrupted(exc) or not _is_usage_error(exc):
                    raise
                print(f"{command}: error: {exc}", file=sys.stderr)
                return EXIT_USAGE
            if _raised_signals and status == EXIT_OK:
                # The interrupt was raised but a library swallowed it (e.g. an ``except
                # Exception`` around the RuntimeError it became): the run went on to the
                # end, yet it was asked to stop.
                raise KeyboardInterrupt
            return status
        except KeyboardInterrupt:
            print(f"{command}: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
        except Exception as exc:
            if not _was_interrupted(exc):   # e.g. numpy's import, cut in the command's start
                raise
            print(f"{command}: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
    finally:
        if argv is None:
            # The process is ending with its status decided and its files whole: a late
            # signal (even while the folder lock is released) must not turn that into a
            # traceback or a death by signal.
            for signum in (signal.SIGINT, signal.SIGTERM):
                signal.signal(signum, signal.SIG_IGN)
        # A command holds its output folder's lock until it ends (commands.outputs).
        outputs = sys.modules.get("dosc_ros.commands.outputs")
        if outputs is not None:
            outputs.release_out_dirs()
        if argv is not None:
            signal.signal(signal.SIGTERM, previous_sigterm)


def _is_usage_error(exc: BaseException) -> bool:
    """A :class:`CommandLineError` or the core's ``ConfigError``: bad input, exit 2.

    ``ConfigError`` is looked up where it lives only if that module is loaded (it is, if
    one was raised): ``--help`` and the commands that need no core do not import numpy.
    """
    if isinstance(exc, CommandLineError):
        return True
    parameters = sys.modules.get("dosc_ros.core.parameters")
    return parameters is not None and isinstance(exc, parameters.ConfigError)


#: Signals :func:`_interrupt` raised in this :func:`main` (remembered: a library may
#: swallow the KeyboardInterrupt or turn it into another exception).
_raised_signals: list[int] = []


def _interrupt(signum, frame):
    _raised_signals.append(signum)
    raise KeyboardInterrupt


def _quiet_interrupts(hook):
    """``hook`` but silent on a KeyboardInterrupt: one raised in a weakref callback or
    ``__del__`` (importlib's module-lock callback, during an import) is ``Exception
    ignored`` with a traceback; remembered by :func:`_interrupt`, it ends the command."""
    def quiet(unraisable):
        if not issubclass(unraisable.exc_type, KeyboardInterrupt):
            hook(unraisable)
    return quiet


def _was_interrupted(exc: BaseException) -> bool:
    """True if ``exc`` comes of a Ctrl-C or SIGTERM: one was raised in this :func:`main`,
    or a KeyboardInterrupt is in its cause/context chain (Python 3.11 wraps one raised in
    ``__set_name__``, e.g. during numpy's import, in a RuntimeError)."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return bool(_raised_signals)


if __name__ == "__main__":
    sys.exit(main())
