"""What every OMPR node shares (its QoS profiles: ompr_kinematics.ros.qos): the check
that rejects unknown parameters, the executor of the hot path and the main() boilerplate.

    from ompr_kinematics.ros.node_runner import check_parameters, run_node
    from ompr_kinematics.ros.qos import STREAM, LATCHED

    class MyNode(Node):
        def __init__(self, **kwargs):
            super().__init__('my_node', **kwargs)
            self.declare_parameter('gain', 1.0)
            check_parameters(self)            # UnknownParameterError naming a typo

    def main(args=None):
        return run_node(MyNode, 'my_node', args=args, config_errors=(MyConfigError,))

Unknown parameters: rclpy silently ignores a parameter-file or `-p` entry that the node
never declares (a typo such as `sead: 3` runs with the default seed). `check_parameters`
compares the node's parameter overrides (its section of every `--params-file`, the `/**`
section, and `-p name:=value`) with what it declared, and raises UnknownParameterError
(a ValueError) naming the first unknown key, the node and its parameters. A `/**` entry
therefore has to be a parameter of every node it reaches, as for the planner.

Executor: `make_executor()` is rclpy.experimental.EventsExecutor (no wait-set rebuild per
callback: the lock-step exchange runs about twice as fast as on the
SingleThreadedExecutor), unless OMPR_EXECUTOR=single or it is not importable. Two facts
of the EventsExecutor of rclpy 7.1.6, checked on these machines: `spin()` busy-loops at
100 % CPU and ignores SIGTERM, so nodes spin with `spin_once(timeout_sec=...)` in a loop
(`spin_node`); and a subscription callback taking the message info
(`callback(msg, info)`) fails with `SystemError: null argument to internal routine`, so it
is only for callbacks taking the message alone (the recorder, whose capture takes the
message info, stays on its own wait set). An exception raised in a callback comes out of
`spin_once` but may drop the events already queued: callbacks must not raise in normal
operation.
"""

import os
import sys

from ompr_kinematics.ros import startup
# rclpy's own parameter names and the unknown-name check live with the parameter tables
# (ompr_kinematics.ros.parameter_table: pure, no rclpy).
from ompr_kinematics.ros.parameter_table import ROS_OWN_PARAMETERS, unknown_parameters

__all__ = ['ROS_OWN_PARAMETERS', 'UnknownParameterError', 'unknown_parameters',
           'check_parameters', 'make_executor', 'spin_node', 'run_node']

# ---------------------------------------------------------------------------- parameters
class UnknownParameterError(ValueError):
    """A parameter given to a node that the node does not have."""

    def __init__(self, node_name, key, known):
        self.node_name = node_name
        self.key = key
        self.known = sorted(known)
        super().__init__('unknown parameter %r for node %s (a typo? its parameters: %s)'
                         % (key, node_name, ', '.join(self.known)))


def check_parameters(node, extra=()):
    """Raise UnknownParameterError if `node` got an override it never declared.

    Call it at the end of the node's __init__, once every parameter is declared. `extra`:
    names the node accepts without declaring them. Before raising, the node is destroyed
    (its publishers, subscriptions and timers): a node refused in a process that goes on,
    such as a test, must not stay in the graph, where its DDS participant and latched
    subscriptions would take part in the next run of the same domain
    (docs/performance.md, "Faults").
    """
    overrides = getattr(node, '_parameter_overrides', None) or {}
    declared = set(node._parameters) | set(extra)
    unknown = unknown_parameters(overrides, declared)
    if unknown:
        error = UnknownParameterError(node.get_name(), unknown[0],
                                      set(node._parameters) - ROS_OWN_PARAMETERS)
        node.destroy_node()
        raise error


# ---------------------------------------------------------------------------- executors
def make_executor(context=None, kind=None):
    """The hot-path executor: EventsExecutor, or SingleThreadedExecutor when
    kind / OMPR_EXECUTOR is 'single' or the EventsExecutor is not available."""
    kind = kind or os.environ.get('OMPR_EXECUTOR', 'events')
    if kind == 'events':
        try:
            from rclpy.experimental import EventsExecutor
            return EventsExecutor(context=context)
        except ImportError:      # pragma: no cover - rclpy before Jazzy
            pass
    elif kind != 'single':
        raise ValueError("OMPR_EXECUTOR must be 'events' or 'single', got %r" % kind)
    from rclpy.executors import SingleThreadedExecutor
    return SingleThreadedExecutor(context=context)


def spin_node(executor, node, done=None, timeout_sec=0.1):
    """Spin until `done()` (default: never) or the context shuts down; `spin_once` with a
    timeout in a loop, which both executors handle (EventsExecutor.spin() does not)."""
    context = node.context
    spin_once = executor.spin_once
    if done is None:
        while context.ok():
            spin_once(timeout_sec=timeout_sec)
    else:
        while context.ok() and not done():
            spin_once(timeout_sec=timeout_sec)


def run_node(factory, name, args=None, config_errors=(), executor_kind=None,
             companions=()):
    """main() of a node: init, construct, spin, clean shutdown; returns the exit status.

    - SIGINT (Ctrl-C) ends it with 0, SIGTERM with 143 (ompr_kinematics.ros.startup: the
      signal interrupts whatever runs, construction and long callbacks included; no
      traceback), unless the node had decided a non-zero status;
    - 2 when construction raises a ValueError or one of `config_errors` (message printed
      as "<name>: error: ..."; UnknownParameterError is a ValueError); an exception
      raised later, in a callback, ends the process with its traceback (exit 1);
    - otherwise the node's `exit_code` attribute when it has one. A node with a `done`
      attribute is spun until `done` is true (then `deliver_pending()` is called if it
      has one), else until shutdown.

    `companions`: (factory, name) of further nodes composed into the same process and
    executor (ROS 2 composition: one DDS participant, so messages between them are
    delivered in-process). The first node is the primary one: it decides when the process
    ends and its exit status. If any callback raises, a primary with a `fail(code, text)`
    method (the plant: brake, Fault) is told before the exception ends the process.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException
    installed = startup.install()
    nodes = []
    try:
        rclpy.init(args=args)
        current = name
        try:
            nodes.append(factory())
            for companion, companion_name in companions:
                current = companion_name
                nodes.append(companion())
        except (ValueError,) + tuple(config_errors) as error:
            if not rclpy.ok():
                return _stopped(nodes)  # a signal shut the context down during construction
            print('%s: error: %s' % (current, error), file=sys.stderr)
            return 2
        node = nodes[0]
        if startup.received() is not None:
            return _stopped(nodes)      # a signal came, its exception swallowed by a library
        executor = make_executor(kind=executor_kind)
        for each in nodes:
            executor.add_node(each)
        try:
            if hasattr(node, 'done'):
                spin_node(executor, node, lambda: node.done)
                if node.done and hasattr(node, 'deliver_pending'):
                    node.deliver_pending()
            else:
                spin_node(executor, node)
        except ExternalShutdownException:
            raise
        except Exception as error:        # a callback raised: traceback, exit 1
            if rclpy.ok():
                _tell_primary(node, error)
            raise
        return _stopped(nodes, getattr(node, 'exit_code', None) or 0)
    except (KeyboardInterrupt, ExternalShutdownException):
        return _stopped(nodes)
    except Exception:
        if rclpy.ok() and startup.received() is None:
            raise
        return _stopped(nodes)  # a signal shut the context down while the node was set up
    finally:
        for each in reversed(nodes):
            each.destroy_node()
        rclpy.try_shutdown()
        if installed:
            startup.uninstall()


def _stopped(nodes, status=0):
    """The exit status: the primary node's own non-zero one, else by the signal that
    stopped the process (startup.exit_status: SIGINT 0, SIGTERM 143), else `status`."""
    own = getattr(nodes[0], 'exit_code', None) if nodes else None
    return startup.exit_status(startup.received(), own or status)


def _tell_primary(node, error):
    """A callback raised: let a primary node with `fail` stop safely (brake, Fault) and
    deliver that before the exception ends the process."""
    if getattr(node, 'done', True) or not hasattr(node, 'fail'):
        return
    try:
        node.fail('node_error', 'a callback in this process raised %s: %s'
                  % (type(error).__name__, error))
        if hasattr(node, 'deliver_pending'):
            node.deliver_pending()
    except Exception as second:          # the primary itself is broken: say so, go on
        print('%s: error: could not stop safely after %s: %s'
              % (node.get_name(), type(error).__name__, second), file=sys.stderr)
