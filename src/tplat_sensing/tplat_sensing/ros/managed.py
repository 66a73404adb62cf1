"""Managed (lifecycle) nodes of tplat: rclpy.lifecycle with one pattern for the hardware, sensing and controller nodes.

The states and transitions are ROS 2's (design article "Managed nodes"):

* construction: the parameters are declared, nothing else (cheap; a test reads the declared
  defaults against ``config/*.yaml`` this way);
* ``configure``: the parameters are read, the calibration loaded and checked, the estimators
  built and their kernels warmed; publishers, subscriptions, timers and services created. A
  bad parameter or calibration fails the transition with one clear log line (the node stays
  unconfigured, nothing was published);
* ``activate``: the node works and publishes (its lifecycle publishers are enabled);
* ``deactivate``: it stops working and publishing; its state (filter, RLS, simulator) is kept,
  so that ``activate`` goes on where it stopped;
* ``cleanup``: everything ``configure`` made is released; ``configure`` may follow again.

``autostart`` (default true) makes the node configure and activate itself when it is started
alone; ``tplat run`` starts the nodes with ``autostart:=false`` and drives the transitions
itself (:mod:`tplat_sensing.ros.lifecycle_client`). ``executor`` picks the executor that spins the
node (:func:`tplat_sensing.ros.spin.spin_until_stopped`): ``events`` (default) or ``single``.
"""

from __future__ import annotations

from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from rclpy.lifecycle import Node as LifecycleNode

from tplat_sensing.calibration import CalibrationError
from tplat_sensing.params import ParameterError

__all__ = ["ManagedNode", "CONFIG_ERRORS"]

#: Configuration errors a node reports in one line (exit status 2 when started alone) instead of a traceback.
CONFIG_ERRORS: tuple[type[BaseException], ...] = (ParameterError, CalibrationError, ValueError, FileNotFoundError)


class ManagedNode(LifecycleNode):
    """A lifecycle node whose subclasses implement ``configure``, ``activate``, ``deactivate``, ``cleanup``.

    Entities made in ``configure`` are registered with :meth:`own` and released by cleanup.
    ``active`` says whether the node is in the active state (callbacks check it).
    """

    def __init__(self, name: str, **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        self.declare_parameter("autostart", True, ParameterDescriptor(
            description="configure and activate at start; false: wait for a lifecycle manager (tplat run)"))  # fmt: skip
        self.declare_parameter("executor", "events", ParameterDescriptor(
            description="'events': rclpy's EventsExecutor (C++, a third less CPU in the sensing node); "
                        "'single': the SingleThreadedExecutor"))  # fmt: skip
        self.active = False
        self.configure_error: str | None = None
        self._owned: list[tuple[str, Any]] = []

    # ---- to implement
    def configure(self) -> None:
        """Read the parameters and build everything; raise one of CONFIG_ERRORS on a bad configuration."""

    def activate(self) -> None:
        """Start working (called before the lifecycle publishers are enabled)."""

    def deactivate(self) -> None:
        """Stop working; keep the state."""

    def cleanup(self) -> None:
        """Release what configure made beyond the owned entities (those are destroyed afterwards)."""

    # ---- helpers
    def own(self, kind: str, entity: Any) -> Any:
        """Register an entity made in configure (kind: publisher, lifecycle_publisher, subscription, timer,
        service, node) so that cleanup destroys it; returns it."""
        self._owned.append((kind, entity))
        return entity

    def _release(self) -> None:
        for kind, entity in reversed(self._owned):
            try:
                if kind == "node":
                    entity.destroy_node()
                else:
                    getattr(self, f"destroy_{kind}")(entity)
            except Exception as exc:
                self.get_logger().warning(f"cleanup: could not destroy a {kind}: {exc}")
        self._owned = []

    def destroy_node(self) -> None:
        self._release()
        super().destroy_node()

    # ---- the transitions
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.configure_error = None
        try:
            self.configure()
        except CONFIG_ERRORS as exc:
            self.configure_error = str(exc)
        except Exception as exc:
            self.configure_error = f"{type(exc).__name__}: {exc}"
        if self.configure_error is not None:
            self.get_logger().error(f"configure failed: {self.configure_error}")
            self.cleanup()
            self._release()
            return TransitionCallbackReturn.FAILURE
        self.get_logger().info("configured")
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.activate()
        self.active = True
        self.get_logger().info("active")
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        self.deactivate()
        self.get_logger().info("inactive")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.cleanup()
        self._release()
        self.get_logger().info("cleaned up")
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.active:
            self.active = False
            self.deactivate()
        self.cleanup()
        self._release()
        return super().on_shutdown(state)
