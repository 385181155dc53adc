"""Driving the suite nodes' lifecycle through their standard services, as ``ros2 lifecycle``.

Each suite node (:class:`dosc_ros.ros.base.SuiteNode`) is a managed node with the
services ``<node>/get_state``, ``<node>/change_state`` and
``<node>/get_available_transitions`` (``lifecycle_msgs``). :class:`LifecycleClient`
calls them from any node spun on an executor, with the default service QoS, as
``ros2 lifecycle get|set|list`` do; :func:`bring_up` takes a set of nodes to active (each
configured first, then each activated), from whatever primary state each is in.
``dosc-ros run`` (through :meth:`dosc_ros.ros.supervisor.Supervisor.wait_for_discovery`)
and the in-process runs bring their nodes up this way.

The ``ChangeState`` answer has no reason; a node that fails a transition says why in its
status (``lifecycle_error``), which the caller hands in as ``reason_of``.
"""

from __future__ import annotations

import time

from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState

from .executors import spin_until

#: The order of the transitions that take a node from each primary state to active.
TO_ACTIVE = {"unconfigured": ("configure", "activate"), "inactive": ("activate",),
             "active": ()}
#: Seconds a failed transition's reason may take to arrive on the node's status.
REASON_WAIT = 1.0


class LifecycleError(RuntimeError):
    """A node refused a transition, or is in a state no transition takes to active."""


class LifecycleTimeout(LifecycleError):
    """A node's lifecycle services did not answer in time; ``waiting`` names the nodes
    whose services are not on the graph."""

    def __init__(self, text: str, waiting: list[str]):
        super().__init__(text)
        self.waiting = waiting


class Aborted(LifecycleError):
    """``abort()`` said to stop waiting; ``why`` is what it returned."""

    def __init__(self, why):
        super().__init__(str(why))
        self.why = why


class LifecycleClient:
    """The lifecycle services of the node ``name`` (fully qualified), called from ``node``.

    Parameters
    ----------
    node : rclpy.node.Node
        Hosts the clients; spun by ``executor``.
    executor : rclpy executor
    name : str
        The managed node's fully qualified name, e.g. ``/dosc/plant``.
    """

    def __init__(self, node, executor, name: str):
        self.node = node
        self.executor = executor
        self.name = name
        # Default QoS (the services' default profile), as ros2lifecycle's clients.
        self.get_state_client = node.create_client(GetState, f"{name}/get_state")
        self.change_state_client = node.create_client(ChangeState, f"{name}/change_state")
        self.transitions_client = node.create_client(GetAvailableTransitions,
                                                     f"{name}/get_available_transitions")

    def ready(self) -> bool:
        """Whether the node's get_state and change_state services are on the graph."""
        return self.get_state_client.service_is_ready() \
            and self.change_state_client.service_is_ready()

    def _call(self, client, request, timeout: float, abort=None):
        if not spin_until(self.executor, lambda: client.service_is_ready()
                          or _aborted(abort), timeout):
            raise LifecycleTimeout(f"{client.srv_name}: no such service within {timeout:g} s",
                                   [self.name])
        _check(abort)
        future = client.call_async(request)
        if not spin_until(self.executor, lambda: future.done() or _aborted(abort), timeout):
            raise LifecycleTimeout(f"{client.srv_name}: no answer within {timeout:g} s", [])
        _check(abort)
        return future.result()

    def get_state(self, timeout: float = 5.0, abort=None) -> str:
        """The node's lifecycle state label (``unconfigured``, ``inactive``, ...)."""
        return self._call(self.get_state_client, GetState.Request(), timeout,
                          abort).current_state.label

    def change_state(self, transition: str, timeout: float = 5.0, abort=None) -> bool:
        """Ask for ``transition`` (its label: ``configure``, ``activate``, ``deactivate``,
        ``cleanup``, ``shutdown``); whether the node made it."""
        request = ChangeState.Request(transition=Transition(label=transition))
        return bool(self._call(self.change_state_client, request, timeout, abort).success)

    def available_transitions(self, timeout: float = 5.0, abort=None) -> list[str]:
        """The labels of the transitions the node can take from its current state."""
        answer = self._call(self.transitions_client, GetAvailableTransitions.Request(),
                            timeout, abort)
        return [item.transition.label for item in answer.available_transitions]

    def destroy(self) -> None:
        for client in (self.get_state_client, self.change_state_client,
                       self.transitions_client):
            self.node.destroy_client(client)


def _aborted(abort) -> bool:
    return abort is not None and abort() is not None


def _check(abort) -> None:
    why = abort() if abort is not None else None
    if why is not None:
        raise Aborted(why)


def bring_up(node, executor, names, timeout: float, reason_of=None, abort=None) -> None:
    """Take each node of ``names`` (fully qualified) to active: every one configured,
    then every one activated (a node already inactive or active skips what it has done).
    The nodes of one step are asked at once, so they build in parallel.

    Parameters
    ----------
    timeout : float
        Seconds for the whole bring-up (the wait for the services included).
    reason_of : callable, optional
        ``reason_of(name) -> str | None``: why the node failed a transition (its status'
        ``lifecycle_error``), waited for up to ``REASON_WAIT`` s after a refusal.
    abort : callable, optional
        ``abort() -> object | None``: not None stops the waits (:class:`Aborted`).

    Raises
    ------
    LifecycleTimeout
        Services not on the graph, or not answering, within ``timeout``.
    LifecycleError
        A node refused a transition (the text names it, the transition and the reason) or
        is finalized.
    """
    deadline = time.monotonic() + timeout
    clients = [LifecycleClient(node, executor, name) for name in names]
    try:
        spin_until(executor, lambda: all(c.ready() for c in clients) or _aborted(abort),
                   timeout, check_every=0.05)
        _check(abort)
        waiting = [c.name for c in clients if not c.ready()]
        if waiting:
            raise LifecycleTimeout(f"lifecycle services of {', '.join(waiting)} not on the "
                                   f"graph within {timeout:g} s", waiting)
        answers = _answers(executor, {c.name: c.get_state_client.call_async(GetState.Request())
                                      for c in clients}, "get_state", deadline, abort)
        states = {name: answer.current_state.label for name, answer in answers.items()}
        for name, state in states.items():
            if state not in TO_ACTIVE:
                raise LifecycleError(f"{name} is {state}: no transition takes it to active")
        for step in ("configure", "activate"):
            asked = {c.name: c.change_state_client.call_async(
                ChangeState.Request(transition=Transition(label=step)))
                for c in clients if step in TO_ACTIVE[states[c.name]]}
            refused = [name for name, answer in
                       _answers(executor, asked, step, deadline, abort).items()
                       if not answer.success]
            if refused:
                raise LifecycleError("; ".join(
                    f"{name} refused the {step} transition: "
                    f"{_reason(executor, name, reason_of) or 'no reason given (see its log)'}"
                    for name in refused))
    finally:
        for client in clients:
            client.destroy()


def _left(deadline: float) -> float:
    return max(0.1, deadline - time.monotonic())


def _answers(executor, futures: dict, what: str, deadline: float, abort) -> dict:
    """Name -> answer of each future, once all are done (bounded by ``deadline``)."""
    if not spin_until(executor, lambda: all(f.done() for f in futures.values())
                      or _aborted(abort), _left(deadline)):
        late = [name for name, future in futures.items() if not future.done()]
        raise LifecycleTimeout(f"{what}: no answer from {', '.join(late)} in time", [])
    _check(abort)
    return {name: future.result() for name, future in futures.items()}


def _reason(executor, name: str, reason_of) -> str | None:
    """Why ``name`` refused, from its status (waited for up to ``REASON_WAIT`` s)."""
    if reason_of is None:
        return None
    spin_until(executor, lambda: reason_of(name), REASON_WAIT)
    return reason_of(name)
