"""Methods own their parameters (issue 23 item 1).

Each method's specs and rules live in its module and reach the validator through the
registry; a controller declares the common parameters and its method's only; a params
file may keep another method's parameters, which are checked by their own rules.
"""

from __future__ import annotations

import dataclasses

import pytest

from dosc_ros.core.config import example_config_path, load_suite_params, node_params
from dosc_ros.core.methods import METHODS
from dosc_ros.core.parameters import (SCHEMA, ConfigError, all_specs, defaults, group_of,
                                      node_parameters, parameter_groups, validate)
from dosc_ros.core.predictor_settings import PredictorSettings, predictor_settings_from_params

OTHER_METHODS = ("predictor.", "pade.", "pid.")


def names(specs) -> set:
    return {spec.name for spec in specs}


def test_the_common_schema_holds_no_method_parameter():
    assert not [name for name in names(SCHEMA) if name.startswith(OTHER_METHODS)]
    assert not names(SCHEMA) & {"k", "h", "g", "Lambda", "W0", "rbf.centres", "omega_init"}
    every = [spec.name for spec in all_specs()]
    assert len(every) == len(set(every))          # each parameter declared once


def test_each_group_is_owned_by_the_methods_that_read_it():
    owners = {group.group: sorted(m.name for m in METHODS.values() if group in m.parameters)
              for group in parameter_groups()}
    assert owners == {"paper": ["no-compensation", "no-observer", "paper"],
                      "rbf": ["no-compensation", "no-observer", "pade", "paper"],
                      "predictor": ["predictor", "predictor-true-f"],
                      "pade": ["pade"], "pid": ["pid"]}
    assert group_of("predictor.k") == "predictor" and group_of("dt") is None


def test_a_paper_controller_declares_the_common_parameters_and_its_methods_only():
    paper = names(node_parameters("controller", "paper"))
    assert not [name for name in paper if name.startswith(OTHER_METHODS)]
    assert {"k", "h", "rbf.centres", "sigma_placement", "dt", "tau.offset"} <= paper
    predictor = names(node_parameters("controller", "predictor"))
    assert "predictor.k" in predictor and "k" not in predictor and "pade.k" not in predictor
    pade = names(node_parameters("controller", "pade"))
    assert {"pade.k", "rbf.width", "W0"} <= pade and "k" not in pade
    assert names(node_parameters("controller")) == names(
        s for s in all_specs() if "controller" in s.nodes)


def test_node_params_of_a_controller_follow_its_method():
    params = load_suite_params(example_config_path(1))
    assert not [name for name in node_params(params, "controller")
                if name.startswith(OTHER_METHODS)]
    predictor = node_params({**params, "method": "predictor"}, "controller")
    assert "predictor.k" in predictor and "k" not in predictor


def test_another_methods_parameters_in_a_file_are_accepted_and_checked_by_their_rules():
    # A paper run keeps a file's predictor block (--method switches methods on it) ...
    params = validate({**defaults(), "method": "paper", "predictor.k": [5.0, 5.0, 5.0]})
    assert params["predictor.k"] == [5.0, 5.0, 5.0]
    # ... but a value breaking its own method's spec or rule is still refused, by name.
    with pytest.raises(ConfigError, match="^predictor.k: every entry must be > 0"):
        validate({**defaults(), "method": "paper", "predictor.k": [-1.0, 5.0, 5.0]})
    with pytest.raises(ConfigError, match="^pid.u_max: must be > pid.u_min"):
        validate({**defaults(), "method": "paper", "pid.u_min": 1.0, "pid.u_max": 0.0})
    with pytest.raises(ConfigError, match="^h: design condition"):
        validate({**defaults(), "method": "predictor", "g": [9.0, 9.0]})


def test_the_predictor_settings_are_read_from_the_predictor_specs():
    fields = {field.name for field in dataclasses.fields(PredictorSettings)}
    specs = {name[len("predictor."):] for name in names(all_specs())
             if name.startswith("predictor.")}
    # harmonic_channels is read into harmonic_frequencies; oracle_disturbance by the
    # builder; fast_prediction is no parameter (an implementation switch of the tests).
    assert specs - fields == {"harmonic_channels", "oracle_disturbance"}
    assert fields - specs == {"fast_prediction"}
    params = validate({**defaults(), "predictor.ar_order": 3, "predictor.b": 2.0,
                       "predictor.k": [4.0, 5.0, 6.0]})
    settings = predictor_settings_from_params(params)
    assert (settings.ar_order, settings.b, settings.k) == (3, 2.0, (4.0, 5.0, 6.0))


def test_the_predictor_settings_defaults_are_the_specs_defaults():
    # A default changed in the spec (predictor_params.py) or in the settings' field
    # (predictor_settings.py) alone would make a controller built from parameters and one
    # built from PredictorSettings() differ.
    from_specs = predictor_settings_from_params(validate({**defaults(), "method": "predictor"}))
    assert from_specs == PredictorSettings()


@pytest.mark.ros
@pytest.mark.parametrize("method", ["paper", "predictor", "pid"])
def test_a_controller_node_lists_the_common_parameters_and_its_methods(ros_context, method):
    pytest.importorskip("rclpy")
    from rclpy.parameter import Parameter

    from dosc_ros.nodes.controller_node import ControllerNode

    params = {**load_suite_params(example_config_path(1)), "method": method}
    node = ControllerNode(node_params(params, "controller"), context=ros_context)
    try:
        listed = set(node.list_parameters([], 0).names)     # what `ros2 param list` shows
        own = names(node_parameters("controller", method))
        assert listed - {"use_sim_time", "start_type_description_service"} == own
        prefix = {"paper": None, "predictor": "predictor.", "pid": "pid."}[method]
        assert {name.split(".")[0] + "." for name in listed if name.startswith(OTHER_METHODS)} \
            == ({prefix} if prefix else set())
        # Live changes are still validated (by the method's own rule), and a parameter
        # of another method is no parameter of this node.
        gain = {"paper": "k", "predictor": "predictor.k", "pid": None}[method]
        if gain:
            result = node.set_parameters([Parameter(gain, Parameter.Type.DOUBLE_ARRAY,
                                                    [-1.0, 30.0, 40.0])])[0]
            assert not result.successful and result.reason.startswith(f"{gain}: every entry")
        else:
            result = node.set_parameters([Parameter("pid.u_max", Parameter.Type.DOUBLE,
                                                    -1e301)])[0]
            assert not result.successful and result.reason.startswith("pid.u_max")
        if method != "predictor":
            assert not node.has_parameter("predictor.k")
    finally:
        node.destroy_node()
