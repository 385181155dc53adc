"""The suite-agreement check: the nodes of one run, on whichever host, hold the same
values of the parameters that must agree across hosts
(:func:`~dosc_ros.core.config.agreeing_params`)."""

from __future__ import annotations


def suite_agreement(recorder, executor, params: dict, namespace: str, local_roles,
                    run_id: str, timeout: float, roles=None) -> tuple[dict, str | None]:
    """``(node_parameters, disagreement)``: each node's effective parameters (role ->
    values; those of this host's nodes as written to their params file, those of another
    host's read through its parameter services) and one line naming every parameter that
    must agree (:func:`~dosc_ros.core.config.agreeing_params`) on which a node differs
    from this host's, with both values, else None.

    A node's status carries the fingerprint of those parameters: only a node whose
    fingerprint differs is asked for its values (a status without one, of an older node,
    is taken as agreeing).
    """
    from ..core.config import agreeing_params, node_params, params_fingerprint
    from ..errors import CommandLineError
    from ..ros.parameters import to_python
    from ..ros.processes import ROLES
    from .node_parameters import node_parameter_values

    ours = {**params, "run_id": run_id}
    found, differences = {}, []
    for role in (ROLES if roles is None else roles):
        status = recorder.status[role] or {}
        mismatch = status.get("params_fingerprint") not in (None, params_fingerprint(ours,
                                                                                      role))
        if role in local_roles and not mismatch:
            found[role] = node_params(ours, role)
            continue
        try:
            values = node_parameter_values(recorder, executor, f"{namespace}/{role}",
                                           min(timeout, 10.0))
        except CommandLineError as exc:
            found[role] = None
            if mismatch:
                differences.append(f"the {role} node's parameters differ from this host's "
                                   f"(its fingerprint), and reading them failed: {exc}")
            continue
        theirs = {name: to_python(value) for name, value in values.items()
                  if name in params}
        found[role] = theirs
        if not mismatch:
            continue
        want, got = agreeing_params(ours, role), agreeing_params(theirs, role)
        named = [f"{name}: {_short(want.get(name))} here, {_short(got.get(name))} on the "
                 f"{role} node" for name in sorted(set(want) & set(got))
                 if want[name] != got[name]]       # (one it could not read is not named)
        differences.append(f"the {role} node's parameters differ from this host's ("
                           + ("; ".join(named) or "their fingerprints differ") + ")")
    if not differences:
        return found, None
    return found, ("the suite's nodes disagree on parameters that must agree across hosts: "
                   + "; ".join(differences) + "; give every host the same params file")


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
