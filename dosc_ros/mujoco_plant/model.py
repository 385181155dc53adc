"""A MuJoCo model as a strict-feedback plant: loading, checking, stepping, describing.

Pure Python over the ``mujoco`` package (no rclpy): the ROS node
(:mod:`dosc_ros.nodes.mujoco_plant_node`) and the offline simulator's adapter
(:mod:`dosc_ros.mujoco_plant.adapter`) step the same :class:`MujocoJoint`.

What is served: one hinge or slide joint (``mujoco.joint``, or the only actuated one) with
one actuator on it (transmission ``joint``, fixed gain, no bias) whose dynamics is

- ``dyntype="filter"`` or ``"filterexact"`` (a first-order motor, ``a' = (ctrl - a) / T``):
  order n = 3, ``x = (q, q', effort / I)``;
- ``dyntype="none"`` (the control is the force): order n = 2, ``x = (q, q')``.

Anything else is refused with one line naming ``mujoco.model`` or ``mujoco.joint``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from ..core.basis import RegressorBasis
from ..core.config import config_dir
from ..core.parameters import ConfigError

_HINGE, _SLIDE = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)
_FILTERS = (int(mujoco.mjtDyn.mjDYN_FILTER), int(mujoco.mjtDyn.mjDYN_FILTEREXACT))
_NO_DYNAMICS = int(mujoco.mjtDyn.mjDYN_NONE)
#: MuJoCo's warnings of a state or control it replaced (it zeroes a bad control and resets
#: the model on a bad state, silently to the caller): a step that raises one has diverged.
_UNSTABLE = {int(getattr(mujoco.mjtWarning, name)): text for name, text in (
    ("mjWARN_BADCTRL", "a non-finite or huge control"),
    ("mjWARN_BADQPOS", "a non-finite or huge position"),
    ("mjWARN_BADQVEL", "a non-finite or huge velocity"),
    ("mjWARN_BADQACC", "a non-finite or huge acceleration"))}


def resolve_model_path(path: str) -> Path:
    """The MJCF file ``mujoco.model`` names.

    An absolute path is used as it is; a relative one is looked up in the current directory
    first, then in the package's own folder (the source tree's root, or the installed
    ``share/dosc_ros``, which holds ``config/models/``), so ``config/models/one_link_arm.xml``
    works from a clone's root and from anywhere once installed.
    """
    if not path:
        raise ConfigError("mujoco.model", "is empty: give the MJCF file of the model")
    given = Path(path).expanduser()
    candidates = [given] if given.is_absolute() else list(dict.fromkeys(
        [Path.cwd() / given, config_dir().parent / given]))
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise ConfigError("mujoco.model", f"no such file {path!r} (looked in "
                                      f"{', '.join(str(c.parent) for c in candidates)})")


def load_model(path: str) -> mujoco.MjModel:
    """Compile the MJCF ``path`` (see :func:`resolve_model_path`); one line if it fails."""
    resolved = resolve_model_path(path)
    try:
        return mujoco.MjModel.from_xml_path(str(resolved))
    except ValueError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError("mujoco.model", f"{resolved} does not compile: {first}") from None


def _name(model, kind, index: int) -> str:
    return mujoco.mj_id2name(model, kind, index) or f"#{index}"


def choose_joint_and_actuator(model: mujoco.MjModel, joint: str = "") -> tuple[int, int]:
    """The served joint's and actuator's ids, or ConfigError saying why the model is refused.

    ``joint`` empty: the only joint an actuator drives.
    """
    driven = {}
    for a in range(model.nu):
        if int(model.actuator_trntype[a]) == int(mujoco.mjtTrn.mjTRN_JOINT):
            driven.setdefault(int(model.actuator_trnid[a, 0]), []).append(a)
    if model.nu == 0:
        raise ConfigError("mujoco.model", "the model has no actuator: nothing applies the "
                                          "controller's effort")
    if joint:
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint)
        if j < 0:
            names = [_name(model, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(model.njnt)]
            raise ConfigError("mujoco.joint", f"the model has no joint {joint!r} "
                                              f"(joints: {names})")
    else:
        if len(driven) != 1:
            names = [_name(model, mujoco.mjtObj.mjOBJ_JOINT, i) for i in sorted(driven)]
            what = "no actuator drives a joint directly" if not driven else \
                f"several joints are actuated ({names})"
            raise ConfigError("mujoco.joint", f"is empty and {what}: name the joint to serve")
        j = next(iter(driven))
    jname = _name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
    if int(model.jnt_type[j]) not in (_HINGE, _SLIDE):
        raise ConfigError("mujoco.joint", f"joint {jname!r} is neither a hinge nor a slide")
    dof = int(model.jnt_dofadr[j])
    if model.jnt_stiffness[j] != 0 or model.dof_frictionloss[dof] != 0:
        raise ConfigError("mujoco.model", f"joint {jname!r}: stiffness and frictionloss must be "
                                          "0 (describe() has no term for a spring or dry "
                                          "friction)")
    actuators = driven.get(j, [])
    if len(actuators) != 1:
        what = "no actuator drives it" if not actuators else \
            f"{len(actuators)} actuators drive it"
        raise ConfigError("mujoco.model", f"joint {jname!r}: {what} (one actuator with "
                                          "transmission joint is needed)")
    a = actuators[0]
    aname = _name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a)
    dyntype = int(model.actuator_dyntype[a])
    if dyntype not in _FILTERS + (_NO_DYNAMICS,):
        raise ConfigError("mujoco.model", f"actuator {aname!r}: dyntype must be none, filter or "
                                          "filterexact (a first-order motor)")
    if int(model.actuator_gaintype[a]) != int(mujoco.mjtGain.mjGAIN_FIXED):
        raise ConfigError("mujoco.model", f"actuator {aname!r}: gaintype must be fixed")
    if int(model.actuator_biastype[a]) != int(mujoco.mjtBias.mjBIAS_NONE):
        raise ConfigError("mujoco.model", f"actuator {aname!r}: biastype must be none (a "
                                          "motor, not a servo)")
    if dyntype in _FILTERS and not model.actuator_dynprm[a, 0] > 0:
        raise ConfigError("mujoco.model", f"actuator {aname!r}: the filter's time constant "
                                          "dynprm[0] must be > 0")
    if model.actuator_gainprm[a, 0] * model.actuator_gear[a, 0] == 0:
        raise ConfigError("mujoco.model", f"actuator {aname!r}: gear * gainprm[0] is 0 (the "
                                          "effort would not reach the joint)")
    return j, a


@dataclass(frozen=True)
class Description:
    """What a user knows of the model, in the suite's strict-feedback terms.

    ``f_2 = -(gravity_sin / I) sin q - (gravity_cos / I) cos q - (damping / I) q'``
    (hinge; a slide's gravity is the constant ``-gravity_cos / I``),
    ``f_3 = -x_3 / T`` (filter actuators), ``b = gear gain / (I T)`` (``gear gain / I``
    without a filter).
    """

    joint: str
    joint_type: str
    actuator: str
    n: int
    inertia: float
    damping: float
    gravity_sin: float
    gravity_cos: float
    time_constant: float | None
    gain: float
    gear: float
    b: float
    fields: tuple
    scales: tuple
    basis: RegressorBasis

    def as_dict(self) -> dict:
        """The numbers (the basis as its regressors' names)."""
        return {"joint": self.joint, "joint_type": self.joint_type, "actuator": self.actuator,
                "n": self.n, "inertia": self.inertia, "damping": self.damping,
                "gravity_sin": self.gravity_sin, "gravity_cos": self.gravity_cos,
                "time_constant": self.time_constant, "gain": self.gain, "gear": self.gear,
                "b": self.b, "joint_state.fields": list(self.fields),
                "joint_state.scales": list(self.scales),
                "basis": [list(row) for row in self.basis.names]}


def _basis(n: int, hinge: bool, with_cos: bool) -> RegressorBasis:
    """The arm's physics without its constants (channel 1 is the kinematics x1' = x2)."""
    names2 = (["sin x1"] + (["cos x1"] if with_cos else []) if hinge else []) + ["x2"]

    def terms(x, xp):
        row2 = ([xp.sin(x[0])] + ([xp.cos(x[0])] if with_cos else []) if hinge else []) + [x[1]]
        return [[], row2] + ([[x[2]]] if n == 3 else [])
    return RegressorBasis([[], names2] + ([["x3"]] if n == 3 else []), terms)


def describe(model: mujoco.MjModel, joint: str = "") -> Description:
    """The strict-feedback description of ``model`` from its parameters (mujoco API only).

    ``I`` is the joint's diagonal entry of the mass matrix at ``qpos0`` (armature included;
    constant for a single joint), ``damping`` the dof's, the gravity terms from the bias
    force at ``q = 0`` and ``q = pi/2`` with zero velocity (hinge; ``q = 0`` hanging down
    makes ``gravity_cos`` 0 and ``gravity_sin = m g l``).
    """
    j, a = choose_joint_and_actuator(model, joint)
    dof, qadr = int(model.jnt_dofadr[j]), int(model.jnt_qposadr[j])
    hinge = int(model.jnt_type[j]) == _HINGE
    data = mujoco.MjData(model)

    def bias_at(q):
        data.qpos[:] = model.qpos0
        data.qvel[:] = 0.0
        data.qpos[qadr] = q
        mujoco.mj_forward(model, data)
        return float(data.qfrc_bias[dof])
    if hinge:
        # qfrc_bias = -(gravity torque) = gravity_sin sin q + gravity_cos cos q.
        gravity_cos, gravity_sin = bias_at(0.0), bias_at(math.pi / 2)
    else:
        gravity_cos, gravity_sin = bias_at(0.0), 0.0
    bias_at(float(model.qpos0[qadr]))
    inertia = float(_mass_matrix(model, data)[dof, dof])
    filtered = int(model.actuator_dyntype[a]) in _FILTERS
    gain, gear = float(model.actuator_gainprm[a, 0]), float(model.actuator_gear[a, 0])
    time_constant = float(model.actuator_dynprm[a, 0]) if filtered else None
    b = gear * gain / (inertia * time_constant) if filtered else gear * gain / inertia
    n = 3 if filtered else 2
    fields = ("position", "velocity", "effort")[:n]
    scales = (1.0, 1.0, 1.0 / inertia)[:n]
    with_cos = hinge and abs(gravity_cos) > 1e-12 * max(1.0, abs(gravity_sin))
    return Description(_name(model, mujoco.mjtObj.mjOBJ_JOINT, j), "hinge" if hinge else "slide",
                       _name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a), n, inertia,
                       float(model.dof_damping[dof]), gravity_sin, gravity_cos, time_constant,
                       gain, gear, b, fields, scales, _basis(n, hinge, with_cos))


def _mass_matrix(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """The dense mass matrix at ``data``'s state (after ``mj_forward``)."""
    dense = np.zeros((model.nv, model.nv))
    try:
        mujoco.mj_fullM(model, data, dense)            # mujoco >= 4
    except TypeError:
        mujoco.mj_fullM(model, dense, data.qM)         # mujoco 3
    return dense


class MujocoJoint:
    """A MuJoCo model stepped sample by sample at the suite's ``dt``, one joint served.

    Parameters
    ----------
    model : mujoco.MjModel
        Its ``opt.timestep`` is set to ``dt / substeps`` (its integrator is the model's).
    joint : str
        ``mujoco.joint`` (empty: the only actuated joint).
    dt : float
        The sample period (s), > 0.
    substeps : int
        MuJoCo steps per sample, >= 1.
    disturbance : callable or None
        ``d(t) -> n floats`` in strict-feedback units: channel 2 (the joint's acceleration)
        is applied as the generalized force ``qfrc_applied = I d_2`` on the joint's dof,
        channel 3 (n = 3: the rate of ``x_3``) as ``d_3 / b`` added to the actuator's control;
        channel 1 (``q' = x_2`` is kinematics) must be 0. Evaluated at each MuJoCo step's
        midpoint, held over the step.
    x0 : sequence of float or None
        The initial ``(q, q', x_3)``; None: ``qpos0``, at rest, motor off.

    Notes
    -----
    Given the same commands, the same model and parameters step to the same bits (MuJoCo's
    stepping is deterministic on one machine and build; ``test_mujoco_plant.py`` checks it).
    """

    def __init__(self, model: mujoco.MjModel, joint: str = "", dt: float = 0.001,
                 substeps: int = 1, disturbance=None, x0=None):
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"MujocoJoint: dt must be finite and > 0, got {dt!r}")
        if int(substeps) != substeps or substeps < 1:
            raise ConfigError("mujoco.substeps", f"must be an integer >= 1, got {substeps!r}")
        self.model = model
        self.description = describe(model, joint)
        self.joint_id, self.actuator_id = choose_joint_and_actuator(model, joint)
        self.dof = int(model.jnt_dofadr[self.joint_id])
        self.qadr = int(model.jnt_qposadr[self.joint_id])
        self.dt, self.substeps = float(dt), int(substeps)
        self.h = self.dt / self.substeps
        model.opt.timestep = self.h
        self.n = self.description.n
        self.disturbance = disturbance
        self.x0_given = None if x0 is None else [float(v) for v in x0]
        if self.x0_given is not None and len(self.x0_given) != self.n:
            raise ConfigError("x0", f"must have {self.n} entries for this model, got "
                                    f"{len(self.x0_given)}")
        self.data = mujoco.MjData(model)
        self.reset()

    @property
    def name(self) -> str:
        return self.description.joint

    def reset(self) -> None:
        """Back to the initial state (``x0``), time 0, no command."""
        model, data, desc = self.model, self.data, self.description
        mujoco.mj_resetData(model, data)
        if self.x0_given is not None:
            data.qpos[self.qadr] = self.x0_given[0]
            data.qvel[self.dof] = self.x0_given[1]
            if self.n == 3:
                adr = int(model.actuator_actadr[self.actuator_id])
                data.act[adr] = self.x0_given[2] * desc.inertia / (desc.gear * desc.gain)
        mujoco.mj_forward(model, data)

    def joint_state(self) -> tuple[float, float, float]:
        """``(position, velocity, effort)`` of the joint now (effort: the actuator's force on
        the joint, ``qfrc_actuator``)."""
        data = self.data
        return (float(data.qpos[self.qadr]), float(data.qvel[self.dof]),
                float(data.qfrc_actuator[self.dof]))

    def state(self) -> list[float]:
        """The strict-feedback state: each JointState field times its scale."""
        values = dict(zip(("position", "velocity", "effort"), self.joint_state()))
        return [scale * values[field] for field, scale in zip(self.description.fields,
                                                               self.description.scales)]

    def step(self, t: float, u: float) -> None:
        """Apply ``u`` (the actuator's control) over ``[t, t + dt]`` and step there.

        Raises
        ------
        ValueError
            If ``u`` is not finite, or the disturbance's channel 1 is not 0.
        ArithmeticError
            If MuJoCo found the model unstable in the step (and reset it).
        """
        if not math.isfinite(u):
            raise ValueError(f"MujocoJoint: the command must be finite, got {u!r}")
        model, data, h = self.model, self.data, self.h
        desc, dist, a, dof = self.description, self.disturbance, self.actuator_id, self.dof
        for j in range(self.substeps):
            ctrl = u
            if dist is not None:
                d = dist(t + j * h + h / 2)
                if d[0] != 0.0:
                    raise ValueError("MujocoJoint: disturbance channel 1 (q' = x2 is "
                                     "kinematics) cannot be applied to a MuJoCo model")
                data.qfrc_applied[dof] = desc.inertia * d[1]
                if self.n == 3:
                    ctrl = u + d[2] / desc.b
            data.ctrl[a] = ctrl
            before = [data.warning[w].number for w in _UNSTABLE]
            mujoco.mj_step(model, data)
            for (w, text), count in zip(_UNSTABLE.items(), before):
                if data.warning[w].number != count:
                    raise ArithmeticError(f"MuJoCo found {text} at t = {t + j * h:g} s (the "
                                          "simulation is unstable)")
        # The derived quantities (qfrc_actuator) at the new state: mj_step leaves those of
        # the state it started from.
        mujoco.mj_forward(model, data)

    def is_finite(self) -> bool:
        return bool(np.all(np.isfinite(self.data.qpos)) and np.all(np.isfinite(self.data.qvel)))
