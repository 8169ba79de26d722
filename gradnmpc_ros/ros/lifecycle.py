"""
Managed (lifecycle) nodes: the ROS 2 node lifecycle run over the set-up pieces of a node.

A node class that is built in pieces -- ``_declare()`` (parameters only), ``_configure()``
(check them, load the model, make the publishers, subscriptions and services; a bad
configuration is a ValueError naming it), ``_activate()`` (timers: tick, step),
``_deactivate()`` (what a stopping node says last), ``_release()`` (forget what configure
loaded) -- and that calls ``_bring_up()`` at the end of its ``__init__`` (configure and
activate at once) becomes a managed node with :func:`managed`:

=================  ==========================================================================
transition         what runs
=================  ==========================================================================
(start)            ``_declare()`` only: the node is *unconfigured*, nothing loaded or sent
configure          ``_configure()``; a ValueError is FAILURE with its one line logged, and the
                   node stays up, unconfigured (another error: ERROR, then error processing)
activate           the publishers are enabled, then ``_activate()``
deactivate         ``_deactivate()``, the timers made by activate are destroyed, the
                   publishers disabled (a lifecycle publisher drops what it is given)
cleanup            everything configure and activate made is destroyed, ``_release()``
shutdown           as deactivate (from active) and cleanup
error processing   as cleanup, then back to unconfigured (the node stays up)
=================  ==========================================================================

Where ROS' ``bondpy`` is installed (``ros-jazzy-bondpy``; the PyPI package of that name is
another thing), an active node also holds the bond Nav2's lifecycle manager watches: topic
``bond`` (in the node's namespace), id the node's name, formed on activate and broken on
deactivate, cleanup and shutdown, as ``nav2_util``'s nodes do. Without it the manager needs
``bond_timeout: 0.0`` (doc/nodes.md).

Every publisher the node makes after ``__init__`` is a lifecycle publisher, so no message
leaves a node that is not active. rclpy's own entities (parameter services, /parameter_events,
the lifecycle services) are made before and are never destroyed here.
"""

import time

from gradnmpc_ros.core.models import describe_error

__all__ = ['lifecycle_available', 'managed', 'ManagedNode', 'MISSING', 'request_transition']

#: The one line said when rclpy's lifecycle support is not installed.
MISSING = ('--managed needs rclpy.lifecycle (pip install ros-jazzy-rcl-lifecycle '
           'ros-jazzy-lifecycle-msgs, or apt install ros-jazzy-rclpy)')


def lifecycle_available():
    """Return whether rclpy's lifecycle support imports (rcl_lifecycle and lifecycle_msgs)."""
    try:
        import lifecycle_msgs.msg  # noqa: F401
        import rclpy.lifecycle  # noqa: F401
    except ImportError:
        return False
    return True


#: The bond Nav2's lifecycle manager expects: its heartbeat period and timeout [s]
#: (nav2_util's). The manager's own ``bond_timeout`` decides how long it waits for the bond.
BOND_PERIOD, BOND_TIMEOUT = 0.1, 4.0


def bond_class():
    """Return ROS' ``bondpy.bondpy.Bond`` if it imports (with ``bond.msg``), else None."""
    try:
        import bond.msg  # noqa: F401
        from bondpy.bondpy import Bond
    except ImportError:
        return None
    return Bond


def _entities(node):
    """Return every publisher, subscription, service, client and timer the node has now."""
    return {*node.publishers, *node.subscriptions, *node.services, *node.clients, *node.timers}


class ManagedNode:
    """
    The lifecycle transitions over a node's set-up pieces (see the module docstring).

    Placed before the node class and ``rclpy.lifecycle.LifecycleNode`` in the bases
    (:func:`managed` does it).
    """

    def _bring_up(self):
        """Stay unconfigured: note rclpy's own entities, which are kept through every state."""
        self._declared = _entities(self)
        self._configured = self._declared
        self._lifecycle_publishers = True
        self._bond = None

    def _form_bond(self):
        """Start the bond Nav2's lifecycle manager watches, where bondpy is installed."""
        bond = bond_class()
        if bond is None or self._bond is not None:
            return
        self._lifecycle_publishers = False  # its heartbeat is not the node's output
        try:
            self._bond = bond('bond', self.get_name(), self)
        finally:
            self._lifecycle_publishers = True
        self._bond.heartbeat_period = BOND_PERIOD
        self._bond.heartbeat_timeout = BOND_TIMEOUT
        self._bond.start()

    def _break_bond(self):
        """Break the bond (the manager then knows this node is no longer active)."""
        bond, self._bond = self._bond, None
        if bond is not None:
            bond.shutdown()
            self.destroy_subscription(bond.sub)
            self.destroy_publisher(bond.pub)

    def create_publisher(self, *args, **kwargs):
        """
        Make a lifecycle publisher (a plain one while rclpy builds the node).

        One made while active (an output made at its first use) sends at once; it is kept
        until cleanup, as those of configure are.
        """
        if not getattr(self, '_lifecycle_publishers', False):
            return super().create_publisher(*args, **kwargs)
        publisher = self.create_lifecycle_publisher(*args, **kwargs)
        if self._state_machine.current_state[1] in ('activating', 'active'):
            publisher.on_activate(None)
        return publisher

    def _free(self, keep, timers_only=False):
        """Destroy every entity not in ``keep`` (or every such timer): what a piece made."""
        for timer in [t for t in self.timers if t not in keep]:
            self.destroy_timer(timer)
        if timers_only:
            return
        for publisher in [p for p in self.publishers if p not in keep]:
            self.destroy_lifecycle_publisher(publisher)
        for subscription in [s for s in self.subscriptions if s not in keep]:
            self.destroy_subscription(subscription)
        for service in [s for s in self.services if s not in keep]:
            self.destroy_service(service)
        for client in [c for c in self.clients if c not in keep]:
            self.destroy_client(client)

    def _clean(self):
        """Destroy what configure and activate made and forget what configure loaded."""
        self._break_bond()
        self._free(self._declared)
        self._configured = self._declared
        self._release()

    def _failed(self, transition, error):
        """Log a transition's failure in one line; return FAILURE (ValueError) or ERROR."""
        from rclpy.lifecycle import TransitionCallbackReturn
        reason = str(error) if isinstance(error, ValueError) else describe_error(error)
        self.get_logger().error(f'{transition} failed: {reason}')
        if isinstance(error, ValueError):
            return TransitionCallbackReturn.FAILURE
        return TransitionCallbackReturn.ERROR

    def on_configure(self, state):
        """Configure: check, load, warm up, make the topics and services; no tick yet."""
        try:
            self._configure()
        except Exception as error:  # a user model fails in any way: the node stays up
            self._clean()
            return self._failed('configure', error)
        self._configured = _entities(self)
        self.get_logger().info('configured (inactive): activate to start')
        return super().on_configure(state)

    def on_activate(self, state):
        """Activate: enable the publishers, then tick (and step)."""
        result = super().on_activate(state)
        try:
            self._activate()
        except Exception as error:  # nothing is known to fail here: error processing cleans
            return self._failed('activate', error)
        self._form_bond()
        self.get_logger().info('active')
        return result

    def _stop_activity(self):
        """Say the last word (the controller's u_d), destroy the timers made since configure."""
        self._break_bond()
        self._deactivate()
        self._free(self._configured, timers_only=True)

    def on_deactivate(self, state):
        """Deactivate: the node's last word, no more ticks, then the publishers disabled."""
        try:
            self._stop_activity()
        except Exception as error:  # as in activate
            return self._failed('deactivate', error)
        self.get_logger().info('inactive')
        return super().on_deactivate(state)

    def on_cleanup(self, state):
        """Cleanup: destroy everything configure made, back to unconfigured."""
        self._clean()
        self.get_logger().info('cleaned up (unconfigured)')
        return super().on_cleanup(state)

    def on_shutdown(self, state):
        """Shutdown (from any primary state): stop as deactivate does, then clean up."""
        if state.label == 'active':
            self._stop_activity()
        self._clean()
        return super().on_shutdown(state)

    def on_error(self, state):
        """Error processing: clean up and go back to unconfigured; the node stays up."""
        self._clean()
        self.get_logger().warning(f'error processing (from {state.label}): cleaned up, '
                                  'unconfigured')
        return super().on_error(state)

    def final_report(self):
        """Say the node's last word on stopping, only while active (nothing else goes out)."""
        report = getattr(super(), 'final_report', None)
        if report is not None and self._state_machine.current_state[1] == 'active':
            report()


def managed(node_class):
    """
    Return the lifecycle-node variant of a node class (see the module docstring).

    Raises
    ------
    ImportError
        If rclpy's lifecycle support is not installed (:data:`MISSING` says what to install).

    """
    try:
        from rclpy.lifecycle import LifecycleNode
    except ImportError:
        raise ImportError(MISSING) from None
    return type(f'Managed{node_class.__name__}', (ManagedNode, node_class, LifecycleNode),
                {'__doc__': f'{node_class.__name__} as a managed (lifecycle) node.',
                 '__module__': __name__})


def request_transition(node, target, label, timeout, alive=None):
    """
    Ask the managed node ``target`` for a transition, as ``ros2 lifecycle set`` does.

    Parameters
    ----------
    node : rclpy.node.Node
        A node of the caller's that nothing else spins (it is spun here until the answer).
    target : str
        The managed node's full name (``/controller``, ``/robot1/sim``).
    label : str
        The transition: ``configure``, ``activate``, ``deactivate``, ``cleanup``, ``shutdown``.
    timeout : float
        Wall seconds for the service to appear and answer.
    alive : callable, optional
        ``alive()`` false (the node's process exited) ends the wait at once.

    Returns
    -------
    bool
        Whether the transition succeeded (the reason of a failure is in the node's log).

    Raises
    ------
    TimeoutError
        No answer within ``timeout`` (or ``alive()`` became false), naming the service.

    """
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    from rclpy.executors import SingleThreadedExecutor
    service = f'{target.rstrip("/")}/change_state'
    deadline = time.monotonic() + timeout
    client = node.create_client(ChangeState, service)
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)

    def waiting(what):
        if time.monotonic() > deadline or (alive is not None and not alive()):
            raise TimeoutError(f'{service}: no answer to {label} ({what}) within {timeout:g} s')
        return True

    try:
        while not client.wait_for_service(timeout_sec=0.05) and waiting('no service'):
            pass
        future = client.call_async(ChangeState.Request(transition=Transition(label=label)))
        while not future.done() and waiting('no reply'):
            executor.spin_once(timeout_sec=0.05)
        return bool(future.result().success)
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=1.0)
        node.destroy_client(client)
