"""The registered controller methods and their parameter groups.

The method registry (:mod:`dosc_ros.core.methods`, above the schema) hands itself over
with :func:`use_method_registry` when it is imported, which importing anything of
``dosc_ros.core`` does (its ``__init__`` imports it), and registers each method's
:class:`~dosc_ros.core.param_spec.MethodParameters` groups
(:func:`dosc_ros.core.parameters.register_method_parameters`). The common schema's rules
and the validator ask here which methods and groups there are.
"""

from __future__ import annotations

#: The registered groups (group name -> MethodParameters), filled by the method registry.
_GROUPS: dict = {}


def add_group(group) -> None:
    """Record ``group`` under its name (checked first by
    :func:`~dosc_ros.core.parameters.register_method_parameters`)."""
    _GROUPS[group.group] = group


def registered_group(group: str):
    """The registered :class:`~dosc_ros.core.param_spec.MethodParameters` named ``group``
    (None: not registered)."""
    return _GROUPS.get(group)


def method_groups(method: str | None) -> tuple | None:
    """The names of the parameter groups ``method`` reads, or None for an unknown method."""
    entry = _METHODS.get(method) if isinstance(method, str) else None
    if entry is None:
        return None
    return tuple(group.group for group in entry.parameters)


def group_of(name: str) -> str | None:
    """The group that owns parameter ``name`` (None: the common schema or unknown)."""
    for group in _GROUPS.values():
        if any(spec.name == name for spec in group.specs):
            return group.group
    return None


def parameter_groups() -> tuple:
    """The registered groups (:class:`~dosc_ros.core.param_spec.MethodParameters`), in
    registration order."""
    return tuple(_GROUPS.values())


#: The controller methods the schema accepts (name -> method). The registry above the
#: schema, :mod:`dosc_ros.core.methods`, hands itself over when it is imported, which
#: importing anything of ``dosc_ros.core`` does (its ``__init__`` imports it).
_METHODS: dict = {}


def use_method_registry(registry: dict) -> None:
    """Check ``method`` against ``registry`` (name -> an object with ``needs_positive_delay``
    and ``parameters``, its tuple of
    :class:`~dosc_ros.core.param_spec.MethodParameters`)."""
    global _METHODS
    _METHODS = registry


def method_names() -> tuple:
    """The registered method names."""
    return tuple(_METHODS)


def registered_method(name):
    """The registered method named ``name`` (None: unknown or not a string)."""
    return _METHODS.get(name) if isinstance(name, str) else None


def reads_group(p: dict, group: str) -> bool:
    """Whether the method of ``p`` reads ``group`` (True when no known method is named)."""
    wanted = method_groups(p.get("method"))
    return wanted is None or group in wanted

