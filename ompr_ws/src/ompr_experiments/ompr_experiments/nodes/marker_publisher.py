"""marker_publisher: the viewer scene of a running graph, for Foxglove and RViz.

    ros2 run ompr_experiments marker_publisher --ros-args -p rate:=30.0 -p error_gain:=1000.0

Subscribes (raw CDR, read by ompr_kinematics.ros.wire; best effort, the newest 1000 samples):
  /joint_states         sensor_msgs/JointState      the plant's per-step state
  /ompr/contour_error   ompr_msgs/ContourError      the controller's, one per step
  /ompr/task_reference  ompr_msgs/TaskReference     latched: the path, the reference velocity
Publishes (reliable, volatile, depth 10), one of each per viewer period of sim time
(`rate`), stamped with the joint state drawn:
  /ompr/markers         visualization_msgs/MarkerArray   core.markers (frame world)
  /ompr/velocity_error  geometry_msgs/Vector3Stamped     tool velocity of the joint state
                                                         minus the reference's, m/s world

Off the 1 kHz critical path: the node answers nothing, the plant and the controller never
wait for it, its best-effort subscriptions keep the newest samples (a marker node that
falls behind skips states; the middleware never resends to it), most states only cost the
stamp check of `RobotScene.due`, and its threads run at niceness `nice`. A state is drawn
once its step's contour error has come (the controller answers after the plant), or
without it when the next state due comes first or 0.25 s (wall) have passed (the final
state of a run has no command).

Inputs (docs/architecture.md, "Validation of the inputs"): each topic is taken from one
writer, the graph's own (ompr_kinematics.ros.writer_guard, by publisher GID); another writer's
messages are dropped and counted, the writer reported once in the log and on
/diagnostics. Every field of what is drawn is checked (ompr_kinematics.core.message_checks:
the task reference on arrival, a joint state when it is due, a contour error when its
state is drawn); what fails is skipped and counted, with a warning naming the topic, the
field, the value and the limit.

Parameters (read-only; `ros2 param describe` gives units and ranges): PARAMETERS below.
A bad value is a configuration error naming it (exit 2).
"""

import collections
import time

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.serialization import deserialize_message

from geometry_msgs.msg import Vector3Stamped
from ompr_msgs.msg import ContourError, TaskReference
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

from ompr_experiments.core.marker_cdr import encode_marker_array
from ompr_experiments.core.markers import (MARKER_TOPIC, VELOCITY_ERROR_TOPIC, MarkerOptions,
                                           RobotScene, options_from_parameters)
from ompr_contour_ctrl.core.trajectories import PATH_TYPES
from ompr_kinematics.ros.conversions import msg_to_task_samples
from ompr_kinematics.core.message_checks import (Bounds, MessageProblem, check_contour_error,
                                                 check_joint_state, check_task_reference)
from ompr_kinematics.core.parallel import ForwardKinematicsError
from ompr_kinematics.core.robot import OmprRobot
from ompr_kinematics.core.robot_model import RobotConfigError, load_robot
from ompr_kinematics.ros.parameter_table import Param, ParameterTable, declare_table
from ompr_kinematics.ros.node_runner import check_parameters, run_node
from ompr_kinematics.ros.qos import LATCHED, VIEWER_INPUT_QOS, VIEWER_QOS
from ompr_kinematics.ros.wire import CdrError, JointStateReader, read_contour_error_world
from ompr_kinematics.ros.writer_guard import GuardedInput, GuardedNode

NODE_NAME = 'marker_publisher'
NS = 1_000_000_000
_DEFAULTS = MarkerOptions()
# The node's parameters, declared at once (prepare_run checks parameter files against the
# table before any node starts; ompr_experiments.cli.catalog lists it).
PARAMETERS = ParameterTable(NODE_NAME, [
    Param('robot_file', '', "Robot description YAML of the run ('' = the package's default "
          'robot)'),
    Param('rate', _DEFAULTS.rate, 'Sim-time rate of the scenes: one per viewer period (the '
          'first joint state at or after each multiple of 1/rate)', unit='Hz',
          range=(0.1, 1000.0)),
    Param('error_gain', _DEFAULTS.error_gain, 'Magnification of the contour error arrow drawn '
          'at the tool', range=(1.0, 1e7)),
    Param('color_range', _DEFAULTS.color_range, 'Contour error at the red end of the trace '
          'colours (0 is blue)', unit='m', range=(1e-9, 1.0)),
    Param('trace_points', _DEFAULTS.trace_points, 'Most points of the tool trace (every second '
          'one dropped when full)', range=(2, 100000)),
    Param('path_points', _DEFAULTS.path_points, 'Most points of the drawn reference path',
          range=(2, 100000)),
    Param('nice', 5, 'Scheduling niceness of every thread of the process (Linux): the plant '
          'and the controller run first on a busy CPU; 0 leaves it as started', range=(0, 19)),
    Param('wait_for_recorder', False, 'Subscribe to /joint_states only once a recorder '
          'subscribes to both output topics (the plant, waiting for its subscribers, then '
          'starts after it, and the bag holds the scene from the first state on)'),
])
PARAMETER_NAMES = PARAMETERS.names

_ERROR_MEMORY = 256           # contour errors kept for states that come after them
_PENDING_TIMEOUT = 0.25       # s (wall) a due state waits for its contour error


class MarkerPublisher(GuardedNode, Node):
    """Publishes core.markers' scene of the joint states (module docstring).

    Raises ValueError / RobotConfigError for bad parameters (after destroying itself)."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        values = declare_table(self, PARAMETERS)
        check_parameters(self)               # an unknown parameter: destroyed, raised
        try:
            options = options_from_parameters(values)
            robot = OmprRobot(load_robot(values['robot_file'] or None))
        except (ValueError, RobotConfigError):
            self.destroy_node()
            raise
        self.nice = int(values['nice'])
        if self.nice > 0:
            from ompr_experiments.nodes.recorder import lower_priority
            lower_priority(self.nice)
        self.scene = RobotScene(robot, options)
        self.bounds = Bounds.from_model(robot.model)
        self.received = 0              # joint states taken
        self.published = 0             # scenes published
        self.skipped = 0               # states due but not drawable
        self._reader = JointStateReader()
        self._errors = collections.OrderedDict()
        self._pending = None           # (stamp_ns, q, qdot) due, waiting for its error
        self._pending_since = 0.0      # monotonic s
        self._markers = self.create_publisher(MarkerArray, MARKER_TOPIC, VIEWER_QOS)
        self._velocity = self.create_publisher(Vector3Stamped, VELOCITY_ERROR_TOPIC,
                                               VIEWER_QOS)
        self.inputs = GuardedInput(self, 'reject', self._on_foreign_writer)
        self.inputs.publish_diagnostics('ompr_experiments', period=1.0)
        self.inputs.subscribe(ContourError, '/ompr/contour_error', VIEWER_INPUT_QOS, self._on_error)
        self.inputs.subscribe(TaskReference, '/ompr/task_reference', LATCHED, self._on_task)
        self.create_timer(_PENDING_TIMEOUT / 2, self._flush_pending,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._state_subscription = None
        self._recorder_wait = None
        if values['wait_for_recorder']:
            self._recorder_wait = self.create_timer(
                0.02, self._subscribe_states, clock=Clock(clock_type=ClockType.STEADY_TIME))
        else:
            self._subscribe_states()
        self.get_logger().info(
            'publishing %s and %s at %g Hz of sim time (robot %s, error arrow x%g, colours '
            '0..%g mm)' % (MARKER_TOPIC, VELOCITY_ERROR_TOPIC, options.rate, robot.model.source,
                           options.error_gain, options.color_range * 1e3))

    # ----------------------------------------------------------------- callbacks
    def _subscribe_states(self):
        """Subscribe to /joint_states (with wait_for_recorder: once the recorder has
        matched both output topics; the plant counts this subscriber before it starts)."""
        if self._recorder_wait is not None:
            markers, velocity = (self._markers.get_subscription_count(),
                                 self._velocity.get_subscription_count())
            if markers < 1 or velocity < 1:
                self.get_logger().info(
                    'waiting for the recorder (%d subscriber(s) of %s, %d of %s) before '
                    'subscribing to /joint_states' % (markers, MARKER_TOPIC, velocity,
                                                      VELOCITY_ERROR_TOPIC),
                    throttle_duration_sec=2.0)
                return
            self.destroy_timer(self._recorder_wait)
            self._recorder_wait = None
        self._state_subscription = self.inputs.subscribe(JointState, '/joint_states',
                                                         VIEWER_INPUT_QOS, self._on_state)

    def _on_foreign_writer(self, topic, writer):
        self.get_logger().warning(self.inputs.foreign_text(topic, writer))

    def _on_task(self, data, writer):
        topic = '/ompr/task_reference'
        try:
            msg = deserialize_message(data, TaskReference)
        except Exception as error:              # bytes that are no TaskReference
            self.inputs.refuse(topic, 'undecodable', '%d bytes: %s' % (len(data), error))
            return
        try:
            check_task_reference(msg, PATH_TYPES, topic=topic)
            task = msg_to_task_samples(msg)
        except ValueError as error:             # MessageProblem is one
            self.inputs.refuse(topic, 'invalid', str(error))
            return
        if self.inputs.accept(topic, writer):
            self.scene.set_task(task)

    def _joint_arrays(self, data, writer):
        """(stamp_ns, q, qdot) in AXIS_NAMES order, or None for a state not drawn."""
        topic = '/joint_states'
        try:
            view = self._reader(data)
        except CdrError:
            try:
                view = deserialize_message(data, JointState)
            except Exception as error:           # bytes that are no JointState
                self.inputs.refuse(topic, 'undecodable', '%d bytes: %s' % (len(data), error))
                return None
        try:
            _, index = check_joint_state(view, self.bounds, 1, topic=topic)
        except MessageProblem as problem:
            self.inputs.refuse(topic, 'invalid', str(problem))
            return None
        if not self.inputs.accept(topic, writer):
            return None
        position, velocity = np.asarray(view.position), np.asarray(view.velocity)
        if index is not None:
            position, velocity = position[index], velocity[index]
        return view.header.stamp.sec * NS + view.header.stamp.nanosec, position, velocity

    def _on_state(self, data, writer):
        self.received += 1
        if len(data) >= 12 and data[1] == 1:       # little-endian CDR: the stamp first
            stamp = int.from_bytes(data[4:8], 'little', signed=True) * NS + \
                int.from_bytes(data[8:12], 'little')
            if not self.scene.is_due(stamp):
                return
        state = self._joint_arrays(data, writer)
        if state is None or not self.scene.due(state[0]):
            return
        if self._pending is not None:              # its error never came: draw without
            self._draw(*self._pending, None)
            self._pending = None
        error = self._errors.get(state[0])
        if error is not None:
            self._draw(*state, error)
        else:
            self._pending, self._pending_since = state, time.monotonic()

    def _flush_pending(self):
        """A state due whose error has not come for _PENDING_TIMEOUT (the final state has
        no command, a lost message): drawn without it."""
        if self._pending is not None and \
                time.monotonic() - self._pending_since > _PENDING_TIMEOUT:
            pending, self._pending = self._pending, None
            self._draw(*pending, None)

    def _on_error(self, data, writer):
        try:
            sec, nanosec, _, x, y, z, magnitude = read_contour_error_world(data)
        except CdrError:
            try:
                msg = deserialize_message(data, ContourError)
            except Exception as error:
                self.inputs.refuse('/ompr/contour_error', 'undecodable', '%d bytes: %s'
                                   % (len(data), error))
                return
            sec, nanosec = msg.header.stamp.sec, msg.header.stamp.nanosec
            (x, y, z), magnitude = msg.error_world, msg.magnitude
        stamp = sec * NS + nanosec
        self._errors[stamp] = (np.array([x, y, z]), float(magnitude), data, writer)
        while len(self._errors) > _ERROR_MEMORY:
            self._errors.popitem(last=False)
        if self._pending is not None and self._pending[0] == stamp:
            pending, self._pending = self._pending, None
            self._draw(*pending, self._errors[stamp])

    def _checked_error(self, error):
        """(error_world, magnitude) of a stored contour error once every field of it is
        checked, None if it fails (counted, the state drawn without it)."""
        if error is None:
            return None
        world, magnitude, data, writer = error
        topic = '/ompr/contour_error'
        try:
            check_contour_error(deserialize_message(data, ContourError), topic=topic)
        except Exception as problem:            # MessageProblem, or undecodable
            self.inputs.refuse(topic, 'invalid', str(problem))
            return None
        if not self.inputs.accept(topic, writer):
            return None
        return world, magnitude

    # ----------------------------------------------------------------- drawing
    def _draw(self, stamp, q, qdot, error):
        error = self._checked_error(error)
        world, magnitude = error if error is not None else (None, None)
        try:
            markers = self.scene.draw(stamp, q, world, magnitude)
            velocity_error = self.scene.velocity_error(stamp, q, qdot)
        except ForwardKinematicsError as failure:
            self.skipped += 1
            self._warn('cannot draw the joint state at %.3f s: %s' % (stamp / NS, failure))
            return
        self._markers.publish(encode_marker_array(markers))
        self.published += 1
        if velocity_error is not None and np.all(np.isfinite(velocity_error)):
            msg = Vector3Stamped()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp), NS)
            msg.header.frame_id = 'world'
            msg.vector.x, msg.vector.y, msg.vector.z = (float(v) for v in velocity_error)
            self._velocity.publish(msg)

    def _warn(self, text):
        self.get_logger().warning(text, throttle_duration_sec=5.0)


def main(args=None):
    return run_node(MarkerPublisher, NODE_NAME, args=args, config_errors=(RobotConfigError,))


if __name__ == '__main__':
    import sys
    sys.exit(main())
