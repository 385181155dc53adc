"""The MuJoCo plant (dosc_ros.mujoco_plant): loading, refusals, describe(), stepping."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from dosc_ros.core.config import load_suite_params, read_params_file  # noqa: E402
from dosc_ros.core.parameters import ConfigError  # noqa: E402
from dosc_ros.core.plants import SinusoidDisturbance, StrictFeedbackPlant  # noqa: E402
from dosc_ros.mujoco_plant import (MujocoJoint, MujocoPlant, describe, load_model,  # noqa: E402
                                   one_link_arm)
from dosc_ros.mujoco_plant.adapter import ONE_LINK_ARM  # noqa: E402
from dosc_ros.core.simulator import Loop  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _mjcf(tmp_path, body: str, actuator: str = "") -> str:
    path = tmp_path / "model.xml"
    path.write_text(f"""<mujoco><option timestep="0.001" integrator="RK4"/>
      <worldbody>{body}</worldbody><actuator>{actuator}</actuator></mujoco>""")
    return str(path)


LINK = """<body name="a"><joint name="j1" type="hinge" axis="0 1 0" damping="0.5"/>
  <inertial pos="0 0 -0.5" mass="2" diaginertia="0.01 0.01 0.01"/></body>"""
MOTOR = '<general joint="j1" dyntype="filter" dynprm="0.5" gainprm="3"/>'


def test_describe_reads_the_shipped_arm():
    desc = describe(load_model(ONE_LINK_ARM))
    assert (desc.joint, desc.joint_type, desc.actuator, desc.n) == ("shoulder", "hinge",
                                                                   "motor", 3)
    # The MJCF: 1 kg at 1 m, diaginertia 0.02 about the COM, armature 0.03, damping 1,
    # filter T = 2 s, gain 2, gear 1, gravity 9.81.
    assert desc.inertia == pytest.approx(1.0 + 0.02 + 0.03, abs=1e-12)
    assert (desc.damping, desc.time_constant, desc.gain, desc.gear) == (1.0, 2.0, 2.0, 1.0)
    assert desc.gravity_sin == pytest.approx(9.81, abs=1e-12)
    assert desc.gravity_cos == pytest.approx(0.0, abs=1e-12)
    assert desc.b == 2.0 / (desc.inertia * 2.0)
    assert desc.scales == (1.0, 1.0, 1.0 / desc.inertia)
    assert desc.fields == ("position", "velocity", "effort")
    assert desc.basis.names == ((), ("sin x1", "x2"), ("x3",))


@pytest.mark.parametrize("name", ["mujoco_arm.yaml", "mujoco_arm_predictor.yaml"])
def test_config_numbers_are_what_describe_reads(name):
    blocks = read_params_file(ROOT / "config" / name)
    flat = {k: v for block in blocks.values() for k, v in block.items()}
    desc = describe(load_model(flat["mujoco.model"]), flat["mujoco.joint"])
    assert flat["joint_state.scales"] == list(desc.scales)
    assert flat["joint_state.fields"] == list(desc.fields)
    assert flat["joint_state.joint"] == desc.joint
    assert flat["n"] == desc.n
    assert flat["plant_interface"] == "joint_state"
    if flat["method"] == "predictor":
        assert flat["predictor.b"] == desc.b
        assert flat["predictor.basis"] == "declared"


def _commands(count, seed=3):
    rng = np.random.default_rng(seed)
    return [float(v) for v in rng.normal(0.0, 3.0, count)]


def test_stepping_is_bit_for_bit_repeatable():
    d = SinusoidDisturbance(3, [0.2, 0.3], [2.0, 1.0], [0.0, math.pi / 2], [2, 3])
    runs = []
    for _ in range(2):
        sim = MujocoJoint(load_model(ONE_LINK_ARM), "", 0.001, 2, d, (0.1, 0.0, 0.0))
        out = []
        for k, u in enumerate(_commands(500)):
            sim.step(k * 0.001, u)
            out.append(sim.joint_state())
        runs.append(out)
    assert runs[0] == runs[1]


def _sf_reference(desc, d=None):
    """The strict-feedback ODE describe() says the model is, as a core plant (RK4)."""
    inertia, c, g, T = desc.inertia, desc.damping, desc.gravity_sin, desc.time_constant
    return StrictFeedbackPlant(
        lambda x: [0.0, -(g / inertia) * math.sin(x[0]) - (c / inertia) * x[1], -x[2] / T],
        d, desc.b, (0.3, -0.2, 0.5))


@pytest.mark.parametrize("disturbed, bound", [(False, 1e-12), (True, 1e-6)])
def test_the_model_follows_describes_strict_feedback_form(disturbed, bound):
    """MuJoCo's arm and the ODE of describe()'s numbers agree along a driven trajectory."""
    d = SinusoidDisturbance(3, [0.2, 0.3], [2.0, 1.0], [0.0, math.pi / 2], [2, 3]) \
        if disturbed else None
    plant = MujocoPlant(ONE_LINK_ARM, dt=0.001, disturbance=d, x0=(0.3, -0.2, 0.5))
    reference = _sf_reference(plant.description, d)
    assert plant.x0 == pytest.approx([0.3, -0.2, 0.5], abs=1e-15)
    x, xr = plant.x0, list(reference.x0)
    worst = 0.0
    for k, u in enumerate(_commands(3000)):
        t = k * 0.001
        x = plant.step(t, x, u, 0.001)
        xr = reference.step(t, xr, u, 0.001)
        worst = max(worst, max(abs(a - b) for a, b in zip(x, xr)))
    # Both are RK4 at 1 ms: without a disturbance they agree to rounding. MuJoCo holds the
    # disturbance over each step (at its midpoint), the reference samples it in its RK4
    # stages: an O(dt^2) difference. An error in the mapping would be O(1).
    assert worst < bound, worst


def test_a_disturbance_on_channel_1_is_refused():
    d = SinusoidDisturbance(3, [0.1], [1.0], [0.5], [1])
    plant = MujocoPlant(ONE_LINK_ARM, dt=0.001, disturbance=d)
    with pytest.raises(ValueError, match="channel 1"):
        plant.step(0.0, plant.x0, 0.0, 0.001)


def test_an_unstable_step_is_a_divergence_not_a_silent_reset(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)                  # MuJoCo writes its MUJOCO_LOG.TXT here
    plant = MujocoPlant(str(ROOT / ONE_LINK_ARM), dt=0.001)
    with pytest.raises(ArithmeticError, match="MuJoCo found a non-finite or huge control"):
        plant.step(0.0, plant.x0, 1e300, 0.001)


def test_a_motor_without_filter_is_a_second_order_plant(tmp_path):
    path = _mjcf(tmp_path, LINK, '<motor joint="j1" gear="2"/>')
    desc = describe(load_model(path))
    assert desc.n == 2 and desc.time_constant is None
    assert desc.b == pytest.approx(2.0 / desc.inertia)
    assert desc.basis.names == ((), ("sin x1", "x2"))
    assert desc.gravity_sin == pytest.approx(2 * 9.81 * 0.5)


@pytest.mark.parametrize("body, actuator, joint, parameter, words", [
    (LINK, "", "", "mujoco.model", "no actuator"),
    (LINK + LINK.replace('"a"', '"b"').replace("j1", "j2"),
     MOTOR + MOTOR.replace("j1", "j2"), "", "mujoco.joint", "several joints"),
    (LINK + LINK.replace('"a"', '"b"').replace("j1", "j2"), MOTOR, "j2", "mujoco.model",
     "no actuator drives it"),
    (LINK, MOTOR, "nope", "mujoco.joint", "no joint 'nope'"),
    (LINK.replace('type="hinge" axis="0 1 0"', 'type="ball"'),
     '<general joint="j1" gear="1 0 0 0 0 0"/>', "", "mujoco.joint", "neither a hinge"),
    (LINK, '<position joint="j1" kp="10"/>', "", "mujoco.model", "biastype"),
    (LINK.replace('damping="0.5"', 'stiffness="3"'), MOTOR, "", "mujoco.model", "stiffness"),
    (LINK.replace('damping="0.5"', 'frictionloss="0.1"'), MOTOR, "", "mujoco.model",
     "frictionloss"),
    (LINK, '<general joint="j1" dyntype="integrator"/>', "", "mujoco.model", "dyntype"),
])
def test_a_model_it_cannot_serve_is_refused_in_one_line(tmp_path, body, actuator, joint,
                                                        parameter, words):
    path = _mjcf(tmp_path, body, actuator)
    with pytest.raises(ConfigError) as info:
        describe(load_model(path), joint)
    assert info.value.name == parameter
    assert words in str(info.value) and "\n" not in str(info.value)


def test_a_missing_or_broken_file_is_refused(tmp_path):
    with pytest.raises(ConfigError, match="mujoco.model: no such file"):
        load_model("no/such/model.xml")
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body><joint type='hinge'/></worldbody></mujoco>")
    with pytest.raises(ConfigError, match="does not compile") as info:
        load_model(str(bad))
    assert "\n" not in str(info.value)


def test_the_factory_and_the_adapter_keep_the_plant_interface():
    plant = one_link_arm()
    assert isinstance(plant, StrictFeedbackPlant)
    assert plant.n == 3 and plant.x0 == [0.0, 0.0, 0.0]
    assert plant.disturbance_known is False and "not known in closed form" in plant.truth_reason
    assert all(math.isnan(v) for v in plant.observer_truth(0.0, plant.x0, 0.0, 0.0, None))
    x1 = plant.step(0.0, plant.x0, 1.0, 0.001)
    with pytest.raises(ValueError, match="did not return"):
        plant.step(0.001, [9.0, 0.0, 0.0], 1.0, 0.001)
    again = plant.step(0.0, plant.x0, 1.0, 0.001)   # t = 0 starts afresh
    assert again == x1
    with pytest.raises(ValueError, match="coefficients"):
        one_link_arm(coefficients=[1.0])


def test_the_paper_method_runs_offline_on_the_arm_and_records_no_truth():
    params = load_suite_params(ROOT / "config" / "mujoco_arm.yaml", {"duration": 1.0})
    loop = Loop(params)
    assert isinstance(loop.plant, MujocoPlant) and loop.plant.sim.dt == params["dt"]
    result = loop.run()
    assert result.finished and result.steps == 1000
    traj = result.trajectory
    assert np.all(np.isnan(traj.column("Dtrue2"))) and np.all(np.isfinite(traj.column("Dhat2")))


@pytest.mark.slow
def test_bench_mujoco_runs_both_configs_and_prints_its_figures(capsys):
    """A short `dosc-ros bench mujoco` (the 30 s figures are in docs/mujoco.md). 0.5 s: what
    is asserted (both runs, their lines' fields) holds for any length, and the predictor at
    tau = 1 s costs about 12 CPU-s per simulated second."""
    import argparse

    from dosc_ros.benchmarks import mujoco_bench
    args = argparse.Namespace(duration=0.5, configs="mujoco_arm.yaml,mujoco_arm_predictor.yaml",
                              out=None)
    assert mujoco_bench.main(args) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 2
    assert lines[0].startswith("mujoco_arm.yaml") and " paper " in lines[0]
    assert lines[1].startswith("mujoco_arm_predictor.yaml") and " predictor " in lines[1]
    for line in lines:
        assert "finished" in line and "rms(last 10 s) = " in line and "max|v| = " in line


def test_describe_command_prints_the_params_lines(capsys):
    from dosc_ros.mujoco_plant.__main__ import main
    assert main([ONE_LINK_ARM]) == 0
    out = capsys.readouterr().out
    assert "  scales: [1.0, 1.0, 0.9523809523809523]" in out and "  b: 0.9523809523809523" in out
    assert main(["no/such.xml"]) == 2
    assert "mujoco.model: no such file" in capsys.readouterr().err


def test_docs_mujoco_example_runs(monkeypatch, capsys):
    """docs/mujoco.md's short example, run as written from the clone's root."""
    import re
    text = (ROOT / "docs" / "mujoco.md").read_text(encoding="utf-8")
    section = text.split("## A short example", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, flags=re.S).group(1)
    monkeypatch.chdir(ROOT)
    exec(compile(code, "docs/mujoco.md", "exec"), {})  # noqa: S102
    assert capsys.readouterr().out.strip().splitlines()[-1] == "True 2000"


def test_a_slide_joint_and_a_chosen_joint_of_several(tmp_path):
    slide = """<body name="s"><joint name="lift" type="slide" axis="0 0 1" damping="2"/>
      <inertial pos="0 0 0" mass="3" diaginertia="0.1 0.1 0.1"/></body>"""
    desc = describe(load_model(_mjcf(tmp_path, slide,
                                     MOTOR.replace("j1", "lift"))))
    assert (desc.joint_type, desc.n, desc.inertia, desc.damping) == ("slide", 3, 3.0, 2.0)
    assert desc.gravity_cos == pytest.approx(3 * 9.81) and desc.gravity_sin == 0.0
    assert desc.basis.names == ((), ("x2",), ("x3",))
    two = LINK + LINK.replace('"a"', '"b"').replace("j1", "j2")
    path = _mjcf(tmp_path, two, MOTOR + MOTOR.replace("j1", "j2").replace('"3"', '"5"'))
    assert describe(load_model(path), "j2").gain == 5.0
    plant = MujocoPlant(path, "j2", dt=0.001)
    x = plant.step(0.0, plant.x0, 1.0, 0.001)
    assert x[2] > 0.0 and plant.sim.data.qpos[0] == 0.0   # j2 driven, j1 at rest


def test_from_params_takes_x0_and_the_disturbance_source():
    from dosc_ros.mujoco_plant import from_params
    params = load_suite_params(ROOT / "config" / "mujoco_arm.yaml")
    plant = from_params(dict(params, x0=[0.2, 0.0, 0.0]))
    assert plant.x0 == [0.2, 0.0, 0.0] and plant.sim.disturbance is not None
    quiet = from_params(dict(params, **{"disturbance.source": "plant"}))
    assert quiet.sim.disturbance is None


def test_the_plant_reference_is_the_model_and_takes_the_runs_dt_and_substeps():
    """``plant: dosc_ros.mujoco_plant:one_link_arm`` through the registry: the run's dt and
    ``mujoco.substeps`` reach MuJoCo; a ``mujoco.model`` or ``mujoco.joint`` naming another
    model or joint is refused in one line naming it."""
    from dosc_ros.core.builders import make_plant_from_params
    params = load_suite_params(ROOT / "config" / "mujoco_arm.yaml",
                               {"dt": 0.002, "mujoco.substeps": 4})
    plant = make_plant_from_params(params)
    assert isinstance(plant, MujocoPlant) and plant.sim.dt == 0.002
    assert plant.sim.model.opt.timestep == pytest.approx(0.0005)
    with pytest.raises(ConfigError, match="mujoco.joint: 'elbow' is not the joint"):
        make_plant_from_params(dict(params, **{"mujoco.joint": "elbow"}))
    other = ROOT / "test" / "no_such_model.xml"
    with pytest.raises(ConfigError, match="mujoco.model: no such file"):
        make_plant_from_params(dict(params, **{"mujoco.model": str(other)}))


def test_simulate_runs_the_mujoco_config_with_the_joint_state_interface(tmp_path, capsys):
    """``plant_interface: joint_state`` with a MuJoCo plant: simulate runs it offline (the
    controller takes the scaled JointState fields), truth absent with the model's reason."""
    import json

    from dosc_ros.cli import main
    out = tmp_path / "sim"
    assert main(["simulate", "--config", str(ROOT / "config" / "mujoco_arm.yaml"),
                 "--duration", "0.5", "--out", str(out), "--no-bag", "--no-figures"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["finished"] and summary["steps"] == 500
    assert summary["truth"]["available"] is False
    assert "MuJoCo model" in summary["truth"]["reason"]


def test_the_predictor_over_joint_state_takes_the_committed_torque():
    """JointState carries no applied torque: ``predictor.applied_input: measured`` with
    ``plant_interface: joint_state`` is refused in one line, offline as by the node."""
    path = ROOT / "config" / "mujoco_arm_predictor.yaml"
    assert load_suite_params(path)["predictor.applied_input"] == "committed"
    with pytest.raises(ConfigError, match="predictor.applied_input: measured takes"):
        load_suite_params(path, {"predictor.applied_input": "measured"})
