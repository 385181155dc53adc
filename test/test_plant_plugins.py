"""A plant from outside the project (issue 21, item 2): ``plant: "module:attribute"``, an
installed distribution's entry point in the group ``dosc_ros.plants``, the built-ins declared
the same way; what the plant declares (order, coefficients, truth); one line for each way a
reference can be wrong."""

from __future__ import annotations

import importlib
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dosc_ros.core import plant_registry
from dosc_ros.core.config import load_suite_params
from dosc_ros.core.parameters import ConfigError, defaults, validate
from dosc_ros.core.plant_registry import (GROUP, PlantReferenceError, installed_plants,
                                          make_plant, nominal_plant, resolve)
from dosc_ros.core.plants import PLANTS, Coefficient, StrictFeedbackPlant, example1_plant
from dosc_ros.core.recording import read_csv
from dosc_ros.core.simulator import simulate, summarise

# An order-2 plant module of a user's own; each test writes it under its own module name
# (references are resolved once per process and cached by name).
PLANT_MODULE = '''
import math
from dosc_ros.core.plants import Coefficient, StrictFeedbackPlant

CALLS = []
COEFFICIENTS = (Coefficient("m", 2.0, above=0.0), Coefficient("c", 0.5))


def arm(x0=(0.2, 0.0), coefficients=None):
    CALLS.append({"x0": x0, "coefficients": coefficients})
    m, c = coefficients or (2.0, 0.5)
    return StrictFeedbackPlant(lambda x: [-x[0], -c * x[1] - math.sin(x[0]) / m],
                               lambda t: [0.1 * math.sin(t), 0.0], 1.0, x0, name="arm",
                               coefficients=COEFFICIENTS)


def unknown_d(x0=(0.2, 0.0)):
    return StrictFeedbackPlant(lambda x: [-x[0], -x[1]], lambda t: [0.1 * math.sin(t), 0.0],
                               1.0, x0, name="unknown-d", disturbance_known=False)


def broken(x0=None):
    raise RuntimeError("the arm is not connected")


def not_a_plant(x0=None):
    return 42


READY = StrictFeedbackPlant(lambda x: [-x[0], -x[1]], None, 1.0, (0.1, 0.0), name="ready")
NUMBER = 7
'''

ORDER2 = {"n": 2, "x0": [0.2, 0.0], "k": [5.0, 5.0], "h": [2.0, 2.0], "g": [1.0],
          "Lambda": [0.01, 0.01], "sigma": [5.0, 5.0], "p": [8.0, 8.0], "l": [20.0, 20.0],
          "eps": [0.05], "omega_init": "alpha", "duration": 1.0, "tau.offset": 0.02}


@pytest.fixture
def user_module(tmp_path, monkeypatch, request):
    """A fresh module of the user's (``PLANT_MODULE``) importable by a unique name."""
    name = f"user_plants_{request.node.name.replace('[', '_').replace(']', '').replace('-', '_')}"
    (tmp_path / f"{name}.py").write_text(PLANT_MODULE, encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path))
    yield name
    sys.modules.pop(name, None)


def params_for(reference, **extra):
    return validate({**defaults(), **ORDER2, "plant": reference, **extra})


def test_module_attribute_names_a_factory_called_with_x0_and_coefficients(user_module):
    reference = f"{user_module}:arm"
    params = params_for(reference, plant_coefficients=[3.0, 0.25])
    module = importlib.import_module(user_module)
    plant = make_plant(reference, params["x0"], params["plant_coefficients"])
    assert isinstance(plant, StrictFeedbackPlant) and plant.n == 2
    assert module.CALLS[-1] == {"x0": (0.2, 0.0), "coefficients": [3.0, 0.25]}
    assert plant.f([0.3, 0.4]) == [-0.3, -0.25 * 0.4 - math.sin(0.3) / 3.0]
    result = simulate(params)
    assert result.finished and result.steps == 1000


def test_a_ready_plant_object_is_taken_with_its_x0_changed_and_no_coefficients(user_module):
    reference = f"{user_module}:READY"
    assert make_plant(reference).x0 == [0.1, 0.0]
    assert make_plant(reference, [0.3, 0.1]).x0 == [0.3, 0.1]
    with pytest.raises(PlantReferenceError, match="takes no plant_coefficients"):
        make_plant(reference, None, [1.0])


def test_a_reference_is_imported_once_and_cached(user_module, monkeypatch):
    imported = []
    real = importlib.import_module
    monkeypatch.setattr(importlib, "import_module",
                        lambda name, *a: imported.append(name) or real(name, *a))
    for _ in range(3):
        params_for(f"{user_module}:arm")
    assert imported == [user_module]
    assert resolve(f"{user_module}:arm") is resolve(f"{user_module}:arm")


@pytest.mark.parametrize("attribute, expected", [
    (None, "cannot import module 'no_such_module_h1' of 'no_such_module_h1:arm' "
           "(ModuleNotFoundError: No module named 'no_such_module_h1')"),
    ("missing", "has no attribute 'missing'"),
    ("broken", "raised RuntimeError: the arm is not connected"),
    ("not_a_plant", "returned a int, not a StrictFeedbackPlant"),
    ("NUMBER", "is a int, neither a plant factory nor a StrictFeedbackPlant"),
])
def test_a_wrong_reference_is_one_line_naming_plant(user_module, attribute, expected):
    reference = "no_such_module_h1:arm" if attribute is None else f"{user_module}:{attribute}"
    with pytest.raises(ConfigError) as caught:
        params_for(reference)
    message = str(caught.value)
    assert caught.value.name == "plant" and message.startswith("plant: ")
    assert expected in message and "\n" not in message


def test_an_unknown_name_lists_the_known_ones():
    with pytest.raises(ConfigError, match=r"plant: unknown plant 'nope'; known: \['example1', "
                                          r"'example2', 'example2-shifted-disturbance'"):
        validate({"plant": "nope"})


def test_the_command_exits_2_with_one_line(user_module, tmp_path):
    config = tmp_path / "bad.yaml"
    config.write_text(f'/**:\n  ros__parameters:\n    n: 2\n    plant: "{user_module}:broken"\n',
                      encoding="utf-8")
    done = subprocess.run([sys.executable, "-m", "dosc_ros.cli", "simulate", "--config",
                           str(config), "--out", str(tmp_path / "out")], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "plant: the factory" in lines[0] and "not connected" in lines[0]


def test_n_must_be_the_plants_order_before_the_arrays_are_sized(user_module):
    with pytest.raises(ConfigError, match=rf"^n: plant '{user_module}:arm' has order 2, got "
                                          r"n = 3 \(set n: 2\)$"):
        validate({**defaults(), "plant": f"{user_module}:arm"})
    with pytest.raises(ConfigError, match=r"^k: must have 2 entries \(n with n = 2\), got 3$"):
        validate({**defaults(), **ORDER2, "k": [5.0, 5.0, 5.0], "plant": f"{user_module}:arm"})


def test_the_plants_declared_coefficients_are_checked_by_its_declaration(user_module):
    reference = f"{user_module}:arm"
    with pytest.raises(ConfigError, match=r"^plant_coefficients: m must be > 0, got -1.0$"):
        params_for(reference, plant_coefficients=[-1.0, 0.5])
    assert params_for(reference, plant_coefficients=[1.0, -0.5])["plant_coefficients"] == \
        [1.0, -0.5]                          # c has no range: any finite value
    with pytest.raises(ConfigError, match=rf"plant_coefficients: plant '{reference}' takes 2 "
                                          r"\(m, c\), got 3"):
        params_for(reference, plant_coefficients=[1.0, 1.0, 1.0])
    with pytest.raises(ConfigError, match="takes no coefficients"):
        params_for(f"{user_module}:unknown_d", plant_coefficients=[1.0])
    assert plant_registry.declared_coefficients(reference) == {"m": 2.0, "c": 0.5}


def test_the_robots_constants_keep_their_range_through_the_declaration():
    with pytest.raises(ConfigError, match=r"^plant_coefficients: H must be > 0, got 0.0$"):
        validate({"plant": "example2", "plant_coefficients": [1, 1, 1, 10, 0.0, 10]})
    assert [c.name for c in nominal_plant("example2").coefficients] == \
        ["D", "B", "M", "K_m", "H", "N"]
    assert all(c.above is None for c in nominal_plant("example1").coefficients)


def test_the_built_ins_are_entry_points_of_the_group():
    points = installed_plants()
    assert {name: points[name].value for name in PLANTS} == {
        "example1": "dosc_ros.core.plants:example1_plant",
        "example2": "dosc_ros.core.plants:example2_plant",
        "example2-shifted-disturbance": "dosc_ros.core.plants:example2_shifted_plant"}
    assert resolve("example1") is example1_plant


def test_an_uninstalled_checkout_falls_back_to_the_built_in_table(monkeypatch):
    monkeypatch.setattr(plant_registry, "installed_plants", lambda: {})
    monkeypatch.setattr(plant_registry, "_RESOLVED", {})
    assert resolve("example2-shifted-disturbance") is PLANTS["example2-shifted-disturbance"]
    assert make_plant("example2-shifted-disturbance").name == "example2-shifted-disturbance"


def test_an_installed_distributions_entry_point_names_a_plant(tmp_path, monkeypatch):
    """A ``*.dist-info`` with ``entry_points.txt`` on a sys.path entry is what pip installs."""
    (tmp_path / "h1_arm_pkg.py").write_text(PLANT_MODULE, encoding="utf-8")
    info = tmp_path / "h1_arm_pkg-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: h1-arm-pkg\nVersion: 0.1\n",
                                   encoding="utf-8")
    (info / "entry_points.txt").write_text(f"[{GROUP}]\nh1-arm = h1_arm_pkg:arm\n"
                                           "h1-broken = h1_arm_pkg_missing:arm\n",
                                           encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        assert "h1-arm" in plant_registry.known_names()
        params = params_for("h1-arm", plant_coefficients=[4.0, 0.1])
        assert simulate(params).finished
        with pytest.raises(ConfigError, match=r"^plant: cannot load entry point 'h1-broken' = "
                                              r"'h1_arm_pkg_missing:arm' of group "
                                              r"dosc_ros.plants \(ModuleNotFoundError"):
            params_for("h1-broken")
    finally:
        sys.modules.pop("h1_arm_pkg", None)


def test_a_plant_without_a_known_disturbance_records_no_truth(user_module, tmp_path):
    from dosc_ros.commands.outputs import write_run_outputs
    params = params_for(f"{user_module}:unknown_d")
    result = simulate(params)
    data = result.trajectory.data
    columns = result.trajectory.columns
    truth = data[:, [columns.index(f"Dtrue{i}") for i in (1, 2)]]
    estimate = data[:, [columns.index(f"Dhat{i}") for i in (1, 2)]]
    assert np.isnan(truth).all()                           # absent, never zeros
    assert np.isfinite(estimate).all() and np.any(estimate != 0)   # still estimated
    summary = summarise(result, params)
    assert summary["truth"] == {"available": False, "reason": (
        "plant 'unknown-d' declares its disturbance unknown (disturbance_known=False): no "
        "ground truth for the observers")}
    write_run_outputs(tmp_path, result.trajectory, summary, figures=False)
    header, written = read_csv(tmp_path / "trajectory.csv")
    assert header == columns and np.isnan(written[:, header.index("Dtrue1")]).all()
    row = (tmp_path / "trajectory.csv").read_text().splitlines()[1].split(",")
    assert row[header.index("Dtrue1")] == "" and row[header.index("Dhat1")] != ""
    written_summary = json.loads((tmp_path / "summary.json").read_text())
    assert written_summary["truth"]["available"] is False


def test_the_projects_plants_keep_their_truth_exactly():
    params = load_suite_params(None, {"duration": 0.05})
    result = simulate(params)
    assert summarise(result, params)["truth"] == {"available": True}
    plant, data, columns = example1_plant(), result.trajectory.data, result.trajectory.columns
    row = data[10]
    x = [row[columns.index(f"x{i}")] for i in (1, 2, 3)]
    from dosc_ros.core.components import make_deadzone_from_params
    truth = plant.observer_truth(row[0], x, row[columns.index("v")], row[columns.index("u")],
                                 make_deadzone_from_params(params))
    assert [row[columns.index(f"Dtrue{i}")] for i in (1, 2, 3)] == truth


def test_coefficient_declaration_refuses_what_is_out_of_range():
    assert Coefficient("D", 1.0, above=0.0).error(0.0) == "D must be > 0, got 0.0"
    assert Coefficient("a", 1.0).error(math.inf) == "a must be finite, got inf"
    assert Coefficient("a", 1.0).error(-5.0) is None
    with pytest.raises(ValueError, match="Coefficient declarations"):
        StrictFeedbackPlant(lambda x: [0, 0], None, 1.0, (0, 0), coefficients=[("a", 1.0)])


def test_the_readme_form_keeps_working():
    plant = StrictFeedbackPlant(f=lambda x: [-x[0], -x[1]], d=None, b=1.0, x0=[0.0, 0.0])
    assert plant.n == 2 and plant.disturbance_known and plant.d(1.0) == [0.0, 0.0]
    assert plant.observer_truth(0.0, [1.0, 2.0], 0.0, 0.0,
                                _NoDeadZone()) == [-1.0, -2.0]


class _NoDeadZone:
    m = 1.0

    def __call__(self, v):
        return v



def test_the_readmes_module_is_a_plant_by_module_attribute(tmp_path, monkeypatch):
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    source = readme.split("```python\n# my_module.py\n", 1)[1].split("```", 1)[0]
    (tmp_path / "my_module.py").write_text(source, encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        params = validate({**defaults(), "plant": "my_module:my_arm", "x0": [0.1, 0.0, 0.0],
                           "duration": 0.1})
        plant = make_plant(params["plant"], params["x0"])
        assert plant.name == "my-arm" and plant.n == 3 and plant.b == 2.0
        assert simulate(params).steps == 100
    finally:
        sys.modules.pop("my_module", None)
