"""The parameters running nodes hold, read through their parameter services.

What ``ros2 param dump`` reads: `record` takes a running suite's parameters this way, and
`run` the parameters of another host's nodes (:mod:`.agreement`).
"""

from __future__ import annotations


def node_parameter_values(node, executor, target: str, timeout: float) -> dict:
    """Every parameter of the node ``target`` through its services (``ros2 param dump``)."""
    from rclpy.parameter import parameter_value_to_python
    from rclpy.parameter_client import AsyncParameterClient

    from ..errors import CommandLineError
    from ..ros.executors import spin_until

    client = AsyncParameterClient(node, target)
    if not spin_until(executor, client.services_are_ready, timeout):
        raise CommandLineError(f"no parameter services of {target} within {timeout:g} s "
                               "(is the suite running, with this ROS_DOMAIN_ID?)")

    def wait(future):
        if not spin_until(executor, future.done, timeout):
            raise CommandLineError(f"{target} did not answer within {timeout:g} s")
        return future.result()

    names = list(wait(client.list_parameters([], 0)).result.names)
    if not names:
        raise CommandLineError(f"{target} lists no parameters")
    values = wait(client.get_parameters(names)).values
    if len(values) != len(names):
        # One unreadable parameter (an empty array, as plant_coefficients: [] was) empties
        # the whole answer: ask for each alone and leave out the ones that cannot be read.
        single = {name: wait(client.get_parameters([name])).values for name in names}
        return {name: parameter_value_to_python(got[0]) for name, got in single.items()
                if len(got) == 1}
    return {name: parameter_value_to_python(value) for name, value in zip(names, values)}


def suite_parameters(node, executor, namespace: str, timeout: float) -> dict:
    """The validated suite parameters the running nodes hold."""
    from ..core.parameters import SPEC_BY_NAME, validate
    from ..ros.parameters import to_python
    from ..ros.processes import ROLES

    params = {name: spec.default for name, spec in SPEC_BY_NAME.items()}   # then the nodes'
    for role in ROLES:
        values = node_parameter_values(node, executor, f"{namespace}/{role}", timeout)
        params.update({name: to_python(value) for name, value in values.items()
                       if name in SPEC_BY_NAME})
    return validate(params)
