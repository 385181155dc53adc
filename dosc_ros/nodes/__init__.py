"""The ROS 2 nodes: thin rclpy wrappers over :mod:`dosc_ros.core`."""
