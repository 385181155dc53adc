"""Declaring the suite's parameters on a node from :data:`dosc_ros.core.parameters.SCHEMA`
and its method's parameter groups.

Each node declares exactly the specs whose ``nodes`` name it (a controller: the common
ones and those of the method it runs, read first), with a
``ParameterDescriptor`` built from the spec (type, description, a range for
positive or bounded scalars, ``read_only`` for parameters that cannot change
while a run is going). Values come, in rising priority, from the schema's
defaults, the ``params`` a caller injects (tests), and ``--ros-args`` /
``--params-file`` overrides; the result is validated with the same
:func:`dosc_ros.core.parameters.validate` as the config loader.
"""

from __future__ import annotations

import sys

import yaml
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.parameter import Parameter

from ..core.param_spec import ParamSpec
from ..core.parameters import SPEC_BY_NAME, ConfigError, node_parameters, validate

_TYPES = {
    "double": ParameterType.PARAMETER_DOUBLE,
    "integer": ParameterType.PARAMETER_INTEGER,
    "string": ParameterType.PARAMETER_STRING,
    "bool": ParameterType.PARAMETER_BOOL,
    "double_array": ParameterType.PARAMETER_DOUBLE_ARRAY,
    "string_array": ParameterType.PARAMETER_STRING_ARRAY,
}
_INT_MAX = 2 ** 63 - 1


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The ``ParameterDescriptor`` of one spec."""
    text = spec.description
    if spec.choices:
        text += f" (one of: {', '.join(spec.choices)})"
    if spec.length:
        text += f" [{spec.length} entries]"
    if spec.positive and spec.kind == "double_array":
        text += " [every entry > 0]"
    desc = ParameterDescriptor(name=spec.name, type=_TYPES[spec.kind], description=text,
                               read_only=not spec.live)
    low = 0.0 if spec.positive else spec.minimum
    if low is not None and spec.kind == "double":
        # Ranges are inclusive; "> 0" itself is checked by validate() (on-set callback).
        desc.floating_point_range = [FloatingPointRange(from_value=float(low),
                                                        to_value=sys.float_info.max, step=0.0)]
        if spec.positive:
            desc.additional_constraints = "must be > 0"
    elif low is not None and spec.kind == "integer":
        desc.integer_range = [IntegerRange(from_value=int(low), to_value=_INT_MAX, step=1)]
    return desc


def to_python(value):
    """A parameter value as plain Python (arrays become lists of floats, or of strings)."""
    if isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value) and value:
        return list(value)
    if isinstance(value, (list, tuple)) or hasattr(value, "tolist"):
        return [float(v) for v in value]
    return value


def declare_node_parameters(node, node_name: str, params: dict | None = None,
                            validated: bool = True) -> dict:
    """Declare ``node_name``'s parameters on ``node``; return the validated values.

    ``validated=False`` returns the values as declared, unchecked against the rules (a
    lifecycle node checks them at its configure transition: :mod:`dosc_ros.ros.managed`);
    a value of the wrong type is refused at declaration all the same.

    Parameters
    ----------
    node : rclpy.node.Node
    node_name : str
        ``plant``, ``actuator`` or ``controller`` (which specs to declare).
    params : dict, optional
        Values replacing the schema defaults (``--ros-args`` still win).

    Raises
    ------
    ConfigError
        A value of the wrong type or one that breaks a rule, naming the parameter.
    """
    params = params or {}
    values = {}
    # The common specs first: a controller's method (common) picks the groups it declares.
    common = node_parameters(node_name, method="")    # "": no method, the common specs
    for spec in common:
        values[spec.name] = _declare(node, spec, params)
    if isinstance(values.get("method"), str) and values["method"]:
        for spec in node_parameters(node_name, method=values["method"])[len(common):]:
            values[spec.name] = _declare(node, spec, params)
    return validate(values) if validated else values


def _declare(node, spec: ParamSpec, params: dict):
    """Declare one spec on ``node`` (default: ``params``' value, else the spec's); return its
    value as plain Python."""
    default = params.get(spec.name, spec.default)
    if spec.kind == "double_array":
        default = [float(v) for v in default]
    elif spec.kind == "double" and isinstance(default, int):
        default = float(default)
    if spec.kind == "string_array":
        default = [str(v) for v in default]
    try:
        if spec.kind in ("double_array", "string_array") and not default:
            parameter = declare_empty_array(node, spec)
        else:
            parameter = node.declare_parameter(spec.name, default, descriptor(spec))
    except InvalidParameterTypeException as exc:
        raise ConfigError(spec.name, f"has the wrong type ({exc}); expected {spec.kind}"
                          + float_hint(spec)) from None
    except InvalidParameterValueException as exc:
        raise ConfigError(spec.name, f"value refused: {exc}") from None
    return to_python(parameter.value) if parameter.value is not None else []


def declare_empty_array(node, spec: ParamSpec) -> Parameter:
    """Declare a double or string array whose default is empty, with the empty array as its
    value.

    rclpy types ``[]`` as a byte array, so the type is declared alone; a parameter left
    without a value then made rclpy's ``get_parameters`` service answer the whole request
    with no values (``ros2 param dump`` printed ``ros__parameters: {}``). So, unless an
    override gave a value, the typed empty value is set while the parameter is still
    writable, and the read-only descriptor is applied after (rclpy refuses both on a
    read-only parameter). A params file's ``[]`` (rcl reads it as NOT_SET) ends up here too.
    """
    final = descriptor(spec)
    writable = descriptor(spec)
    writable.read_only = False
    kind = Parameter.Type.DOUBLE_ARRAY if spec.kind == "double_array" \
        else Parameter.Type.STRING_ARRAY
    parameter = node.declare_parameter(spec.name, kind, writable)
    if parameter.value is None:
        empty = Parameter(spec.name, kind, [])
        result = node.set_parameters([empty])[0]
        if not result.successful:
            raise ConfigError(spec.name, f"empty value refused: {result.reason}")
        parameter = empty
    if final.read_only:
        node.set_descriptor(spec.name, final)
    return parameter


def changed_values(parameters: list[Parameter]) -> dict:
    """``{name: python value}`` of a set-parameters request."""
    return {p.name: to_python(p.value) for p in parameters}


def float_hint(spec: ParamSpec) -> str:
    """``"; write floats: [25.0, 30.0, 40.0]"`` for a double (array) spec, else ``""``."""
    if spec.kind == "double_array":
        return "; write floats: [" + ", ".join(f"{float(v)!r}" for v in spec.default) + "]" \
            if spec.default else "; write floats, e.g. [1.0, 2.0]"
    if spec.kind == "double":
        return f"; write a float, e.g. {float(spec.default)!r}"
    return ""


def suite_changes(parameters: list[Parameter]) -> dict:
    """:func:`changed_values` of the suite's own parameters only.

    rclpy's own parameters (``use_sim_time``, ``start_type_description_service``) are
    rclpy's business: the suite's on-set checks let them through untouched.
    """
    return {name: value for name, value in changed_values(parameters).items()
            if name in SPEC_BY_NAME}


def _as_integers(parameter: Parameter):
    """The numbers of an INTEGER / INTEGER_ARRAY value (a bool is no integer), else None.

    A STRING that reads (YAML) as a list of numbers counts too: ``ros2 param set`` sends
    a list mixing integers and floats (``"[25, 30.0, 40]"``) as a string.
    """
    value = parameter.value
    if parameter.type_ == Parameter.Type.INTEGER:
        return int(value)
    if parameter.type_ == Parameter.Type.INTEGER_ARRAY:
        return [int(v) for v in value]
    if parameter.type_ == Parameter.Type.STRING:
        try:
            listed = yaml.safe_load(value)
        except yaml.YAMLError:
            return None
        if isinstance(listed, list) and listed and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in listed):
            return listed
    return None


def integers_as_floats(parameters: list[Parameter]) -> list[Parameter]:
    """Pre-set callback: integers given for a double or double-array parameter become floats.

    (Also a list of numbers that arrives as a string, see :func:`_as_integers`.)

    ``ros2 param set /dosc/controller k "[25, 30, 40]"`` sends an INTEGER_ARRAY; without
    this rclpy refuses it with "Wrong parameter type, expected '8' got '7'" before any
    callback of ours sees it (the declared type is DOUBLE_ARRAY). Pre-set callbacks run
    before that type check and may replace the parameters, so the integers are taken
    as the floats they stand for. Anything else passes unchanged (and a wrong type is
    then refused by rclpy's check).
    """
    out = []
    for parameter in parameters:
        spec = SPEC_BY_NAME.get(parameter.name)
        integers = _as_integers(parameter)
        if spec is not None and integers is not None:
            if spec.kind == "double_array" and isinstance(integers, list):
                parameter = Parameter(parameter.name, Parameter.Type.DOUBLE_ARRAY,
                                      [float(v) for v in integers])
            elif spec.kind == "double" and not isinstance(integers, list):
                parameter = Parameter(parameter.name, Parameter.Type.DOUBLE, float(integers))
        out.append(parameter)
    return out
