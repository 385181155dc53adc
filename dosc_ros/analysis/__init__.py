"""Delay-claim measurements: sweeps over constant delays, verdicts, delay margins.

Pure numpy (no rclpy): every run goes through the offline simulator of
:mod:`dosc_ros.core.simulator`, any method registered in
:data:`dosc_ros.core.methods.METHODS` works unchanged.
"""
