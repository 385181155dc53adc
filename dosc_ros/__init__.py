"""dosc_ros: adaptive neural DSC with disturbance observers and input-delay compensation."""

__version__ = "0.1.0"
