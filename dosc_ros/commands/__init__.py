"""Subcommands of ``dosc-ros`` (one module each; see :mod:`dosc_ros.cli`).

The commands are the top layer: nothing below imports them. A command imports its heavy
dependencies (numpy, rclpy, Dask, matplotlib) inside ``main()``, so that ``dosc-ros --help``,
an argument error and a Ctrl-C during start-up stay fast; those imports dodge no cycle.
"""
