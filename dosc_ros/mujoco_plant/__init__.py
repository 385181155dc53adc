"""MuJoCo models as plants of the suite (pure Python over ``mujoco``; no rclpy here).

:mod:`.model` loads, checks, steps and describes a model; :mod:`.adapter` puts it behind
the offline simulator's plant interface. See docs/mujoco.md.
"""

from .adapter import MujocoPlant, from_params, mujoco_plant, one_link_arm
from .model import Description, MujocoJoint, describe, load_model

__all__ = ["Description", "MujocoJoint", "MujocoPlant", "describe", "from_params",
           "load_model", "mujoco_plant", "one_link_arm"]
