"""The lifecycle of a suite node: what each transition does, and how a failure ends.

:class:`ManagedNode` is an ``rclpy.lifecycle.LifecycleNode`` (``ros2 lifecycle get/set``
work on it, through ``<node>/get_state``, ``<node>/change_state``, ...) whose transition
callbacks call small hooks that :class:`dosc_ros.ros.base.SuiteNode` and the three nodes
fill in:

- configure: :meth:`~ManagedNode.prepare` (the parameters checked, the same rules as the
  config loader), then :meth:`~ManagedNode.configure` (the node's publishers,
  subscriptions, timers and records). Everything made there is noted, and destroyed again
  at cleanup (or when configure fails). A parameter that breaks a rule (``ConfigError``,
  ``ValueError``) fails the transition: back to unconfigured, the reason in the log and
  in ``lifecycle_error``;
- activate: :meth:`~ManagedNode.activate` (the node takes part in the run);
- deactivate: :meth:`~ManagedNode.deactivate` (its safe stop);
- cleanup: :meth:`~ManagedNode.release` and the destruction of what configure made;
- shutdown: a safe stop if active, the same clean-up, then finalized.

Any other exception inside a transition is a fault: rclpy then goes through
ErrorProcessing (:meth:`~ManagedNode.on_error`, which releases what the node holds) to
finalized, with the reason in the log and in ``lifecycle_error``. rclpy itself would turn
such an exception into a silent ERROR; here each callback catches it to say why. Each
transition ends with :meth:`~ManagedNode.report` (the node's status names its
``lifecycle`` state).
"""

from __future__ import annotations

from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn

from ..core.parameters import ConfigError


class ManagedNode(LifecycleNode):
    """A lifecycle node whose transitions call the hooks below (module docstring).

    ``lifecycle`` is the state its status reports (``unconfigured``, ``inactive``,
    ``active``, ``finalized``), ``lifecycle_error`` why the last transition failed (None
    once one succeeds), ``errored`` whether it went through ErrorProcessing,
    ``configured`` whether what configure makes exists; ``state`` is the run's word,
    ``ready`` again after cleanup.
    """

    def __init__(self, node_name: str, **kwargs):
        super().__init__(node_name, **kwargs)
        self.lifecycle = "unconfigured"
        self.lifecycle_error = None
        self.errored = False
        self.configured = False
        self.state = "ready"
        self._made = None                 # what configure made (destroyed at cleanup)
        self._configure_exception = None

    # -- hooks -------------------------------------------------------------------
    def prepare(self) -> None:
        """Check the parameters before :meth:`configure`; raise ``ConfigError``."""

    def configure(self) -> None:
        """Make the node's publishers, subscriptions, timers and records."""

    def activate(self) -> None:
        """Take part in the run (publish the status that says so)."""

    def deactivate(self) -> None:
        """The safe stop of this node."""

    def release(self) -> None:
        """Undo what :meth:`configure` did besides making entities (callbacks, ...)."""

    def report(self, changed_only: bool = False) -> None:
        """Publish the node's status; ``changed_only``: only if the last one said another
        lifecycle state."""

    def record_writers(self) -> list:
        """The node's record writers, closed at cleanup."""
        return []

    # -- driving it from the node itself ----------------------------------------------
    def bring_up(self) -> None:
        """Configure and activate this node itself (a node not managed).

        Raises
        ------
        ConfigError
            A parameter breaks a rule (the node is destroyed first).
        RuntimeError
            A transition failed otherwise (the reason is in the text).
        """
        if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            error = self._configure_exception
            reason = self.lifecycle_error
            self.destroy_node()
            if isinstance(error, ConfigError):
                raise error
            raise RuntimeError(reason or "configure failed")
        if self.trigger_activate() != TransitionCallbackReturn.SUCCESS:
            raise RuntimeError(self.lifecycle_error or "activate failed")

    def finish(self) -> None:
        """Bring the node to finalized (a safe stop first if active) unless it is there."""
        if self.lifecycle != "finalized":
            self.trigger_shutdown()

    def destroy_node(self) -> None:
        """Destroy the node, and its lifecycle state machine with it.

        rclpy's ``LifecycleNode`` leaves its state machine to the garbage collector, and
        the state machine holds the rcl node: the node, and with the last one the DDS
        participant, is then only destroyed when the Python object is collected. A node
        in a reference cycle under ``gc.freeze()`` (the ``gc`` scheduling setting of
        ``dosc-ros run``) never is, and its process left the participant's Fast DDS
        shared-memory segments in ``/dev/shm`` at exit.
        """
        super().destroy_node()
        self._state_machine.destroy_when_not_in_use()

    # -- the transitions ------------------------------------------------------------
    def on_configure(self, state) -> TransitionCallbackReturn:
        before = self._entities()
        self._configure_exception = None
        try:
            self.prepare()
            self.configure()
        except (ConfigError, ValueError) as exc:   # a parameter that breaks a rule
            self._configure_exception = exc
            self._destroy_made(before)
            return self._failed("configure", exc, TransitionCallbackReturn.FAILURE,
                                "unconfigured")
        except Exception as exc:  # noqa: BLE001 - a fault: ErrorProcessing says why
            self._configure_exception = exc
            self._destroy_made(before)
            return self._failed("configure", exc, TransitionCallbackReturn.ERROR)
        self._made = self._entities() - before
        self.configured = True
        self.lifecycle = "inactive"
        self.lifecycle_error = None
        return self._done("configure")

    def on_activate(self, state) -> TransitionCallbackReturn:
        self.lifecycle = "active"
        try:
            self.activate()
        except Exception as exc:  # noqa: BLE001
            return self._failed("activate", exc, TransitionCallbackReturn.ERROR)
        return self._done("activate", changed_only=True)   # (a run that ended: no news)

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        self.lifecycle = "inactive"
        try:
            self.deactivate()
        except Exception as exc:  # noqa: BLE001
            return self._failed("deactivate", exc, TransitionCallbackReturn.ERROR)
        return self._done("deactivate")

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        try:
            self._unconfigure()
        except Exception as exc:  # noqa: BLE001
            return self._failed("cleanup", exc, TransitionCallbackReturn.ERROR)
        self.lifecycle = "unconfigured"
        self.state = "ready"
        return self._done("cleanup")

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        try:
            if self.lifecycle == "active":
                self.lifecycle = "finalized"   # (its stop says it is ending, not paused)
                self.deactivate()
            self._unconfigure()
        except Exception as exc:  # noqa: BLE001
            return self._failed("shutdown", exc, TransitionCallbackReturn.ERROR)
        self.lifecycle = "finalized"
        return self._done("shutdown")

    def on_error(self, state) -> TransitionCallbackReturn:
        """ErrorProcessing: release what the node holds, then finalized (FAILURE)."""
        self.errored = True
        try:
            self._unconfigure()
        except Exception as exc:  # noqa: BLE001 - keep the first reason, log this one
            self.get_logger().error(f"error processing: {type(exc).__name__}: {exc}")
        self.lifecycle = "finalized"
        self.report()
        return TransitionCallbackReturn.FAILURE

    def _done(self, transition: str, changed_only: bool = False):
        """A transition made: say so in the log and the status; SUCCESS."""
        self.get_logger().info(f"lifecycle: {transition} -> {self.lifecycle}")
        self.report(changed_only)
        return TransitionCallbackReturn.SUCCESS

    def _failed(self, transition: str, exc: Exception, code, goal: str | None = None):
        """Log why ``transition`` failed, keep it for the status; return ``code``."""
        what = str(exc) if isinstance(exc, (ConfigError, ValueError)) \
            else f"{type(exc).__name__}: {exc}"
        self.lifecycle_error = f"{transition} failed: {what}"
        self.get_logger().error(self.lifecycle_error)
        if goal is not None:   # (ERROR: on_error reports, finalized)
            self.lifecycle = goal
            self.report()
        return code

    # -- what configure made ---------------------------------------------------------
    def _entities(self) -> set:
        return {*self.publishers, *self.subscriptions, *self.timers}

    def _destroy_made(self, before: set) -> None:
        """Destroy the entities made since ``before`` and close the records."""
        for entity in self._entities() - before:
            self._destroy(entity)
        self._close_records()

    def _unconfigure(self) -> None:
        """Undo configure: :meth:`release`, the entities, the records."""
        if not self.configured:
            return
        self.configured = False
        self.release()
        for entity in self._made or ():
            self._destroy(entity)
        self._made = None
        self._close_records()

    def _destroy(self, entity) -> None:
        if entity in set(self.timers):
            self.destroy_timer(entity)
        elif entity in set(self.subscriptions):
            self.destroy_subscription(entity)
        elif entity in set(self.publishers):
            self.destroy_publisher(entity)

    def _close_records(self) -> None:
        for record in self.record_writers():
            record.close()
