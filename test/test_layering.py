"""The core's layering: no rclpy, no import inside a function (a sign of a cycle dodged)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

CORE = Path(__file__).resolve().parents[1] / "dosc_ros" / "core"
MODULES = sorted(CORE.glob("*.py"))


def imports(tree: ast.Module):
    """(module-level?, imported name) of every import in ``tree``."""
    top = {id(node) for node in tree.body}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield id(node) in top, alias.name
        elif isinstance(node, ast.ImportFrom):
            yield id(node) in top, "." * node.level + (node.module or "")


@pytest.mark.parametrize("path", MODULES, ids=lambda p: p.name)
def test_a_core_module_imports_no_rclpy_and_nothing_of_its_own_inside_a_function(path):
    found = list(imports(ast.parse(path.read_text(encoding="utf-8"))))
    assert not [name for _, name in found if name.split(".")[0] in ("rclpy", "std_msgs")]
    inner = [name for top, name in found
             if not top and (name.startswith(".") or name.startswith("dosc_ros"))]
    assert not inner, f"{path.name} imports {inner} inside a function"


def test_the_schema_sits_below_the_registry_and_the_builders():
    def relative(name):
        tree = ast.parse((CORE / f"{name}.py").read_text(encoding="utf-8"))
        return {module.lstrip(".") for _, module in imports(tree) if module.startswith(".")}
    methods = {"methods", "builders", "components", "simulator", "controller", "predictor",
               "pade", "config", "pid", "predictor_params", "parameter_docs"}
    # The schema's parts, each below the next: what a parameter is, the registered groups,
    # the work limits, the common schema, the namespace over them.
    assert not relative("param_spec")
    assert not relative("param_registry")
    assert not relative("work_limits")
    assert not relative("common_params") & (methods | {"parameters"})
    assert not relative("parameters") & methods
    assert not relative("components") & {"methods", "builders", "simulator"}
    # Each method's parameter group sits in its module, below the registry that collects it;
    # so do the predictor's parts.
    for component in ("controller", "predictor", "pade", "pid", "predictor_params",
                      "predictor_settings", "prediction", "lumped_models", "residual_models"):
        assert not relative(component) & {"methods", "builders", "simulator", "config"}
    # The predictor's parts sit below the controller that combines them.
    for part in ("predictor_settings", "prediction", "lumped_models", "residual_models"):
        assert "predictor" not in relative(part)
    assert not relative("methods") & {"builders", "simulator", "config", "parameter_docs"}
