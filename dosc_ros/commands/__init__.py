"""Subcommands of ``dosc-ros`` (one module each; see :mod:`dosc_ros.cli`)."""
