"""The suite's parameters: one flat, ROS-style namespace, its schema and its rules.

The same names are used in the YAML files under ``config/`` (ROS 2
``ros__parameters`` blocks), by the offline simulator and by the ROS nodes,
which declare them with descriptors built from this schema and validate
every change with :func:`validate`. Nested YAML keys become dotted names
(``deadzone: {m: 1}`` is ``deadzone.m``), as ROS 2 does.

:data:`SCHEMA` holds what every run shares (order, sampling, delay, dead-zone, reference,
plant, node and run parameters). Each controller method owns its parameters: its module
defines a :class:`MethodParameters` group (specs and rules, next to the code that reads
them) and the method registry (:mod:`.methods`, above this module) hands the groups over
with :func:`register_method_parameters`. A controller node declares the common
parameters and its method's groups only (:func:`node_parameters`); :func:`validate`
checks every registered group, so a params file may keep another method's parameters
(``--method`` switches methods on the same file): they are checked by their own method's
specs and rules and not read.

The parts: what a parameter is (:mod:`.param_spec`), the common schema and its rules
(:mod:`.common_params`), the bounds on the work a parameter implies
(:mod:`.work_limits`), the registered methods and groups (:mod:`.param_registry`); this
module is the namespace over them (every spec by name, defaults, what a node declares,
:func:`validate`) and the one import for the names code outside the core uses.
"""

from __future__ import annotations

from .common_params import RULES, SCHEMA, rule_plant_order
from .param_registry import add_group, group_of, method_groups, parameter_groups, registered_group
from .param_spec import ConfigError, MethodParameters, ParamSpec, check_value
from .work_limits import MAX_RBF_CENTRES

#: ConfigError is the error of every parameter check (what commands, nodes and plug-ins
#: catch), offered here with :func:`validate`; ParamSpec, MethodParameters and
#: MAX_RBF_CENTRES are still imported from here by the paper's and the Pade controller's
#: modules (their import moves with their owner's next change).
__all__ = ["ConfigError", "MAX_RBF_CENTRES", "MethodParameters", "ParamSpec",
           "SPEC_BY_NAME", "all_specs", "defaults", "node_parameters",
           "register_method_parameters", "validate"]

#: Every known spec by name: the common schema's, then each registered group's (kept up to
#: date in place by :func:`register_method_parameters`).
SPEC_BY_NAME = {spec.name: spec for spec in SCHEMA}


def register_method_parameters(group: MethodParameters) -> None:
    """Add a method's parameter group to the specs :func:`validate` knows (idempotent).

    Raises
    ------
    ValueError
        A spec whose name is taken by the common schema or by another group.
    """
    if registered_group(group.group) is group:
        return
    for spec in group.specs:
        owner = SPEC_BY_NAME.get(spec.name)
        if owner is not None and owner is not spec:
            raise ValueError(f"parameter group {group.group!r}: {spec.name} is already a "
                             "parameter of another group or of the common schema")
    add_group(group)
    SPEC_BY_NAME.update({spec.name: spec for spec in group.specs})


def all_specs() -> tuple[ParamSpec, ...]:
    """The common schema's specs, then every registered method group's."""
    return SCHEMA + tuple(spec for group in parameter_groups() for spec in group.specs)


def defaults() -> dict:
    """Every parameter's default value (the common ones and every method's)."""
    return {s.name: (list(s.default) if isinstance(s.default, list) else s.default)
            for s in all_specs()}


def node_parameters(node: str, method: str | None = None) -> tuple[ParamSpec, ...]:
    """The specs a node declares.

    With ``method``, the common specs of ``node`` and those of the method's groups (what a
    controller running ``method`` declares; an unknown method: the common ones only);
    without, the common specs and every group's (everything a node of that role may take).
    """
    if method is None:
        specs = all_specs()
    else:
        wanted = method_groups(method) or ()
        specs = SCHEMA + tuple(spec for name in wanted
                               for spec in registered_group(name).specs)
    return tuple(s for s in specs if node in s.nodes)


def _sized_for_method(name: str, p: dict) -> bool:
    """Whether ``name``'s length is checked against n for the method of ``p``.

    Another method's array left at its (n = 3) default is not read, so it need not fit n:
    a user of order n != 3 gives the arrays of the method they run. Every array given is
    checked; with no known method every array is checked.
    """
    group, wanted = group_of(name), method_groups(p.get("method"))
    value = p.get(name)
    return group is None or wanted is None or group in wanted or \
        not isinstance(value, (list, tuple)) or list(value) != SPEC_BY_NAME[name].default


def validate(params: dict, extra_rules=()) -> dict:
    """Check a (partial) parameter set; return it with numbers normalised.

    Parameters
    ----------
    params : dict
        Parameter name to value; names neither in the common schema nor in a registered
        method's group are refused. Every method's parameters are checked by their own
        specs and rules, whichever method ``params`` runs.

    Raises
    ------
    ConfigError
        Naming the first parameter that breaks a rule, and the rule.
    """
    out = {}
    for name, value in params.items():
        spec = SPEC_BY_NAME.get(name)
        if spec is None:
            known = ", ".join(sorted(SPEC_BY_NAME))
            label = name if str(name).strip(". ") else f"parameter {name!r}"
            raise ConfigError(label, f"unknown parameter (known: {known})")
        if spec.kind == "double" and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if spec.kind == "double_array" and isinstance(value, (list, tuple)):
            value = [float(v) if isinstance(v, int) and not isinstance(v, bool) else v
                     for v in value]
        out[name] = value
    n = out.get("n")
    if n is not None:
        check_value(SPEC_BY_NAME["n"], n, None)
        if "plant" in out:
            # n and the plant agree before the arrays are sized by n.
            check_value(SPEC_BY_NAME["plant"], out["plant"], None)
            broken = rule_plant_order(out)
            if broken:
                raise ConfigError(*broken)
    for name, value in out.items():
        check_value(SPEC_BY_NAME[name], value, n if _sized_for_method(name, out) else None)
    group_rules = tuple(rule for group in parameter_groups() for rule in group.rules)
    for rule in RULES + group_rules + tuple(extra_rules):
        broken = rule(out)
        if broken:
            raise ConfigError(*broken)
    return out

