"""What a parameter is: its spec, a method's group of them, and the check of one value.

A :class:`ParamSpec` declares one parameter of the suite's flat, ROS-style namespace
(name, type, default, description, the nodes that declare it, its range); a
:class:`MethodParameters` group is the specs and cross-parameter rules one or more
controller methods own. :func:`check_value` checks one value against its spec; the
whole parameter set is checked by :func:`dosc_ros.core.parameters.validate`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable


class ConfigError(ValueError):
    """A configuration value that breaks a rule; the message names the parameter."""

    def __init__(self, name: str, message: str):
        super().__init__(f"{name}: {message}")
        self.name = name


@dataclass(frozen=True)
class ParamSpec:
    """One parameter.

    Attributes
    ----------
    name : str
    kind : str
        ``double``, ``integer``, ``string``, ``bool``, ``double_array`` or
        ``string_array``.
    default : Any
    description : str
    nodes : tuple of str
        The nodes that declare it (``plant``, ``actuator``, ``controller``).
    positive : bool
        Every value must be > 0 (a ``ParameterDescriptor`` range for scalars).
    choices : tuple or None
        Allowed strings.
    length : str or None
        For arrays: ``n`` or ``n-1`` (checked against the parameter ``n``).
    live : bool
        May change while a run is going.
    """

    name: str
    kind: str
    default: Any
    description: str
    nodes: tuple
    positive: bool = False
    choices: tuple | None = None
    length: str | None = None
    live: bool = False
    minimum: float | None = None


@dataclass(frozen=True)
class MethodParameters:
    """The parameters one or more methods own: their specs and cross-parameter rules.

    Attributes
    ----------
    group : str
        A short name (``paper``, ``rbf``, ``predictor``, ``pade``, ``pid``).
    title : str
        What the group is, for the docs' table heading.
    specs : tuple of ParamSpec
    rules : tuple of callables
        ``rule(params) -> (name, message) or None``, as :data:`RULES`; each sees the whole
        (partial) parameter dict and checks only what it finds.
    """

    group: str
    title: str
    specs: tuple
    rules: tuple = ()


def _finite(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(name, f"must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ConfigError(name, f"must be finite, got {value!r}")


def check_value(spec: ParamSpec, value, n: int | None) -> None:
    """Raise :class:`ConfigError` naming ``spec``'s parameter if ``value`` breaks its type or
    range (an array's length is checked against ``n`` when ``n`` is given)."""
    name = spec.name
    if spec.kind == "double":
        _finite(name, value)
        if spec.positive and value <= 0:
            raise ConfigError(name, f"must be > 0, got {value!r}")
        if spec.minimum is not None and value < spec.minimum:
            raise ConfigError(name, f"must be >= {spec.minimum}, got {value!r}")
    elif spec.kind == "integer":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(name, f"must be an integer, got {value!r}")
        if spec.minimum is not None and value < spec.minimum:
            raise ConfigError(name, f"must be >= {int(spec.minimum)}, got {value!r}")
    elif spec.kind == "string":
        if not isinstance(value, str):
            raise ConfigError(name, f"must be a string, got {value!r}")
        if spec.choices is not None and value not in spec.choices:
            raise ConfigError(name, f"unknown option {value!r}; known: {list(spec.choices)}")
    elif spec.kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(name, f"must be true or false, got {value!r}")
    elif spec.kind == "double_array":
        if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
            raise ConfigError(name, f"must be a list of numbers, got {value!r}")
        values = list(value)
        for j, item in enumerate(values):
            _finite(f"{name}[{j}]", item)
            if spec.positive and item <= 0:
                raise ConfigError(name, f"every entry must be > 0, got {item!r} at index {j}")
        if spec.length is not None and n is not None:
            want = n if spec.length == "n" else n - 1
            if len(values) != want:
                raise ConfigError(name, f"must have {want} entries ({spec.length} with n = {n}), "
                                        f"got {len(values)}")
    elif spec.kind == "string_array":
        if isinstance(value, (str, bytes)) or not isinstance(value, Iterable) \
                or not all(isinstance(item, str) for item in value):
            raise ConfigError(name, f"must be a list of strings, got {value!r}")
    else:  # pragma: no cover - schema error
        raise AssertionError(spec.kind)

