"""Errors and exit statuses shared by the command line and the nodes."""

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2
EXIT_DIVERGED = 3
EXIT_INTERRUPTED = 130


class CommandLineError(Exception):
    """A bad argument: printed as one line, exit status 2."""
