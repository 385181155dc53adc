"""ROS 2 plumbing of the node suite: message layouts, QoS, parameters, recorder, processes.

Everything that imports rclpy lives here, in :mod:`dosc_ros.nodes`, in
``dosc_ros/commands/run.py`` and in ``dosc_ros/benchmarks/ros_bench.py``;
:mod:`dosc_ros.core` never does.
"""
