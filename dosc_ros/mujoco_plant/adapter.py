"""A MuJoCo model behind the plant interface of the offline simulator.

:class:`MujocoPlant` is a :class:`~dosc_ros.core.plants.StrictFeedbackPlant` (``n``,
``x0``, ``b``, ``basis``, ``step(t, x, u, dt)``) whose step is MuJoCo's, so ``dosc-ros
simulate`` and the suite's method code run it as any plant. It keeps MuJoCo's state
itself: ``step`` must be given the state it returned last (a step at ``t = 0`` starts
afresh from ``x0``). Its disturbance is not known to anyone but the simulator, and it
reports no observer ground truth (NaN; CONTRACT part B).

The plant is named the suite's way, ``plant: module:attribute`` (through
:mod:`dosc_ros.core.plant_registry`): :func:`mujoco_plant` makes the factory of a MJCF of
one's own, :func:`one_link_arm` is that factory for the shipped
``config/models/one_link_arm.xml``. ``make_plant_from_params`` then gives the plant the
run's ``dt`` and ``mujoco.substeps`` (:meth:`MujocoPlant.with_run_params`), so ``dosc-ros
simulate``, the predictor's declared basis and ``mujoco_plant_node`` all build the same
plant. :func:`from_params` is the node's entry: that plant, or (``plant`` not a MuJoCo
one) the MJCF ``mujoco.model`` names.
"""

from __future__ import annotations

import math
from pathlib import Path

from ..core.components import make_disturbance_from_params, make_plant_from_params
from ..core.parameters import ConfigError
from ..core.plant_registry import PlantReferenceError, nominal_plant
from ..core.plants import StrictFeedbackPlant
from .model import MujocoJoint, load_model, resolve_model_path

#: The arm the package ships (``mujoco.model`` relative to the package's folder).
ONE_LINK_ARM = "config/models/one_link_arm.xml"


def _unknown_f(x):
    raise ValueError("a MuJoCo plant has no closed-form f (the oracle predictor-true-f "
                     "cannot be given one)")


class MujocoPlant(StrictFeedbackPlant):
    """A MuJoCo model's joint as a strict-feedback plant.

    Parameters
    ----------
    model_path : str
        The MJCF (``mujoco.model``; relative paths as
        :func:`~dosc_ros.mujoco_plant.model.resolve_model_path`).
    joint : str
        ``mujoco.joint``.
    dt : float or None
        The sample period; None: the first :meth:`step`'s ``dt``.
    substeps : int
        ``mujoco.substeps``.
    disturbance : callable or None
        ``d(t) -> n floats`` (see :class:`~dosc_ros.mujoco_plant.model.MujocoJoint`).
    x0 : sequence of float or None
        The initial state; None: the model's ``qpos0`` at rest.
    """

    #: The node that serves this plant over ROS 2's standard interfaces (CONTRACT part A):
    #: ``dosc-ros run`` starts it in place of the plant node with ``plant_interface:
    #: joint_state``, and ``dosc-ros simulate`` may simulate the plant offline.
    joint_state_node = "dosc_ros.nodes.mujoco_plant_node"

    def __init__(self, model_path: str, joint: str = "", dt: float | None = None,
                 substeps: int = 1, disturbance=None, x0=None):
        self.model_path, self.joint_name = model_path, joint
        self.mujoco_substeps, self._disturbance = int(substeps), disturbance
        self._x0_given = None if x0 is None else [float(v) for v in x0]
        self._dt = dt
        self.sim = MujocoJoint(load_model(model_path), joint, dt or 0.001, substeps,
                               disturbance, x0)
        desc = self.sim.description
        self.description = desc
        super().__init__(_unknown_f, None, desc.b, self.sim.state(), name=f"mujoco:{desc.joint}",
                         open_loop_stable=desc.joint_type == "hinge" and desc.damping > 0,
                         basis=desc.basis)
        self.disturbance_known = False
        self._last = None

    @property
    def truth_reason(self) -> str:
        # Short: the figures put it in an axes' title.
        return f"MuJoCo model {Path(self.model_path).name}: f and d not known in closed form"

    def _copy(self, **changes) -> "MujocoPlant":
        options = {"joint": self.joint_name, "dt": self._dt, "substeps": self.mujoco_substeps,
                   "disturbance": self._disturbance, "x0": self._x0_given, **changes}
        return MujocoPlant(self.model_path, **options)

    def with_disturbance(self, d) -> "MujocoPlant":
        return self._copy(disturbance=d)

    def with_substeps(self, substeps: int) -> "MujocoPlant":
        return self._copy(substeps=substeps)

    def with_x0(self, x0) -> "MujocoPlant":
        return self._copy(x0=x0)

    def with_run_params(self, params: dict) -> "MujocoPlant":
        """This plant with the run's ``dt`` and ``mujoco.substeps``.

        ``mujoco.model`` and ``mujoco.joint``, where set, must name this plant's model and
        joint (the ``plant`` reference names the model; two names that disagree are
        refused with one line).
        """
        given = params.get("mujoco.model") or ""
        if given and resolve_model_path(given) != resolve_model_path(self.model_path):
            raise ConfigError("mujoco.model", f"{given!r} is not the model of plant "
                                              f"{params.get('plant')!r} ({self.model_path!r}): "
                                              "name one model (or leave mujoco.model empty)")
        joint = params.get("mujoco.joint") or ""
        if joint and joint != self.description.joint:
            raise ConfigError("mujoco.joint", f"{joint!r} is not the joint of plant "
                                              f"{params.get('plant')!r} "
                                              f"({self.description.joint!r})")
        return self._copy(dt=params.get("dt", self._dt),
                          substeps=params.get("mujoco.substeps", self.mujoco_substeps))

    def rhs(self, t, x, u):
        raise ValueError("a MuJoCo plant has no closed-form rhs; it is stepped by MuJoCo")

    def step(self, t: float, x, u: float, dt: float) -> list[float]:
        """MuJoCo's step over ``[t, t + dt]`` with ``u`` held; the new strict-feedback state.

        Raises
        ------
        ValueError
            If ``x`` is not the state this plant returned last (or ``x0`` at ``t = 0``),
            or ``dt`` changes within a run.
        """
        if t == 0.0:
            if list(x) != self.x0:
                raise ValueError(f"MujocoPlant: a run starts at x0 = {self.x0}, got {list(x)}")
            if self._dt is None or dt != self.sim.dt:
                self._dt = dt
                self.sim = MujocoJoint(self.sim.model, self.joint_name, dt,
                                       self.mujoco_substeps, self._disturbance,
                                       self._x0_given)
            else:
                self.sim.reset()
        elif list(x) != self._last:
            raise ValueError("MujocoPlant: step was given a state it did not return (MuJoCo "
                             "keeps the model's state; start again at t = 0)")
        if dt != self.sim.dt:
            raise ValueError(f"MujocoPlant: dt changed within a run ({self.sim.dt} -> {dt})")
        try:
            self.sim.step(t, u)
        except ValueError:
            if not math.isfinite(u):
                raise ArithmeticError(f"the applied torque is not finite ({u})") from None
            raise
        self._last = self.sim.state()
        return list(self._last)

    def observer_truth(self, t, x, v, u, deadzone) -> list[float]:
        """No ground truth: NaN for each observer (never zeros presented as truth)."""
        return [math.nan] * self.n


def is_mujoco_reference(reference) -> bool:
    """Whether the ``plant`` reference names a MuJoCo plant (one this package's node serves)."""
    try:
        return isinstance(nominal_plant(reference), MujocoPlant)
    except PlantReferenceError:
        return False


def from_params(params: dict) -> MujocoPlant:
    """The MuJoCo plant of a validated parameter dict (what ``mujoco_plant_node`` serves).

    ``plant`` a MuJoCo plant (:func:`mujoco_plant`, :func:`one_link_arm`): that plant, built
    as the offline simulator builds it (``make_plant_from_params``). Otherwise the MJCF
    ``mujoco.model`` names (empty: the shipped one-link arm), ``mujoco.joint``,
    ``mujoco.substeps``, ``dt``; ``x0`` when its length is the model's order; the
    ``disturbance.*`` sum of sinusoids with ``disturbance.source: parameters`` (none with
    ``plant``: a MuJoCo model has no disturbance of its own).
    """
    if is_mujoco_reference(params.get("plant")):
        return make_plant_from_params(params)
    path = params.get("mujoco.model") or ONE_LINK_ARM
    plant = MujocoPlant(path, params.get("mujoco.joint", ""), params["dt"],
                        params.get("mujoco.substeps", 1))
    x0 = params.get("x0")
    if x0 is not None and len(x0) == plant.n and list(map(float, x0)) != plant.x0:
        plant = plant.with_x0(x0)
    if params.get("disturbance.source", "plant") == "parameters":
        plant = plant.with_disturbance(make_disturbance_from_params(params, plant.n))
    return plant


def mujoco_plant(model_path: str, joint: str = "", substeps: int = 1):
    """A plant factory ``factory(x0=None, coefficients=None)`` for a MJCF of one's own.

    For ``plant: module:attribute``: in ``my_arm.py``, ``arm = mujoco_plant("arm.xml")``
    and ``plant: my_arm:arm``. A MuJoCo model takes no ``plant_coefficients`` (its
    parameters are the MJCF's).
    """
    def factory(x0=None, coefficients=None):
        if coefficients:
            raise ValueError("plant_coefficients: a MuJoCo model takes none (edit the MJCF)")
        return MujocoPlant(model_path, joint, None, substeps, None, x0)
    factory.__name__ = factory.__qualname__ = "mujoco_plant_factory"
    return factory


#: The shipped arm as a plant factory (``plant: dosc_ros.mujoco_plant:one_link_arm``).
one_link_arm = mujoco_plant(ONE_LINK_ARM)
