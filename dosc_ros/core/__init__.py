"""The numerical core of dosc_ros: pure numpy/scipy, no rclpy anywhere under here."""

from .actuator import Actuator
from .controller import ControlOutput, PaperController, PaperGains
from .deadzone import DeadZone, NoDeadZone
from .delay import CallableDelay, ConstantDelay, DelayLine, SinusoidalDelay, make_delay
from .parameters import ConfigError, validate
from .plant_registry import make_plant
from .plants import StrictFeedbackPlant, example1_plant, example2_plant
from .rbf import RBFBasis
from .reference import CallableReference, SinusoidReference

from . import methods  # noqa: E402,F401,I001 - registers the controller methods with the schema

__all__ = [
    "Actuator", "CallableDelay", "CallableReference", "ConfigError", "ConstantDelay",
    "ControlOutput", "DeadZone", "DelayLine", "NoDeadZone", "PaperController", "PaperGains",
    "RBFBasis", "SinusoidReference", "SinusoidalDelay", "StrictFeedbackPlant", "example1_plant",
    "example2_plant", "make_delay", "make_plant", "validate",
]
