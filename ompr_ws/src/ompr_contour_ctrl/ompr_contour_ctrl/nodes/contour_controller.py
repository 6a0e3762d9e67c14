"""Node `contour_controller`: the contour controller of Fig. 7 between the joint
reference and the servo plant.

    ros2 run ompr_contour_ctrl contour_controller --ros-args -p strategy:=ff_ccc

Subscribes /ompr/joint_reference (latched) and /joint_states; answers every joint state
of step k with one ompr_msgs/ServoCommand (step_index k) on /ompr/servo_command and one
ompr_msgs/ContourError on /ompr/contour_error (the lock-step protocol of
docs/architecture.md; against a real-time plant the same answers are simply the latest
command). A joint state with NaN/Inf, wrong names or a missing axis, or bytes that are no
JointState at all, is rejected: the controller latches a fault (/ompr/fault), logs it and
from then on answers with MODE_HOLD commands only; it never sends a command computed from
bad data.
"""

import math
import sys

import numpy as np
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from ompr_kinematics.conversions import msg_to_joint_samples
from ompr_kinematics.core.robot_model import AXIS_NAMES, RobotConfigError, load_robot
from ompr_kinematics.parameter_table import Param, ParameterTable, declare_table
from ompr_kinematics.ros_common import FAULT_QOS, LATCHED, STREAM, check_parameters, run_node
from ompr_kinematics.wire import STAMP_FIELDS, CdrError, JointStateReader, MessageImage
from ompr_msgs.msg import ContourError, Fault, JointReference, ServoCommand

from ompr_contour_ctrl.core.controller import ContourController
from ompr_contour_ctrl.core.controller_config import (STRATEGIES, ControllerConfigError,
                                                      load_controller_config)

FAULTS = FAULT_QOS
NODE_NAME = 'contour_controller'
# The node's parameters (declared at once; prepare_run checks parameter files against
# the table before any node starts; ompr_experiments.cli.catalog lists it).
STRATEGY_DESCRIPTIONS = {
    'pid': "three-loop servos only, per axis (the paper's traditional PID)",
    'ccc': 'plus cross-coupling contour compensation (Fig. 7, eqs. 37-44)',
    'ff_ccc': 'plus speed and dynamic (torque) feedforward (Fig. 7)',
    'ff_ccc_ilc': 'ff_ccc plus iterative learning across the passes of a multi-pass '
                  'reference (docs/ilc.md)',
}
PARAMETERS = ParameterTable(NODE_NAME, [
    Param('strategy', 'ff_ccc', 'Control strategy: %s' % '; '.join(
        '%s: %s' % (name, STRATEGY_DESCRIPTIONS[name]) for name in STRATEGIES),
        choices=STRATEGIES),
    Param('robot_file', '', 'Robot description YAML (empty: the package default)'),
    Param('gains_file', '', 'Controller gains YAML (empty: the package default)'),
    Param('control_rate', 1000.0, "Control rate; must equal the plant's", unit='Hz',
          range=(10.0, 20000.0)),
    Param('wait_for_recorder', False, 'Answer the first joint state only once a recorder '
          'subscribes to both output topics (so the bag holds every command)'),
])
PARAMETER_NAMES = PARAMETERS.names
_AXIS_LIST = list(AXIS_NAMES)
_STAMP_FIELDS = dict(STAMP_FIELDS, step_index=('step_index', 'u8', 1))
_COMMAND_FIELDS = ('position_reference', 'compensation', 'velocity_feedforward',
                   'torque_feedforward')
_ERROR_FIELDS = {'error_frenet': 3, 'error_world': 3, 'magnitude': 1,
                 'tracking_error_world': 3, 'leg_tracking_error': 3,
                 'compensation_world': 3, 'curvature_radius': 1}


class ContourControllerNode(Node):
    """Thin adapter: parameters and messages in, ContourController.step, messages out."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        values = declare_table(self, PARAMETERS)
        strategy = values['strategy']
        self.strategy = strategy
        self.model = load_robot(values['robot_file'] or None)
        self.config = load_controller_config(values['gains_file'] or None)
        self.config.strategy(strategy)
        rate = values['control_rate']
        self.period_ns = int(round(1e9 / rate))
        if abs(self.period_ns * rate - 1e9) > 1e-3:
            raise ValueError("parameter 'control_rate': %g Hz is not a whole number of "
                             "nanoseconds per period" % rate)
        self.wait_for_recorder = values['wait_for_recorder']

        self.controller = None
        self.last_step = -1
        self.last_command = None
        self.last_error = None
        self.faulted = False
        # the per-step outputs as serialized messages written in place (MODE_RUN commands;
        # hold commands are ordinary messages), joint states taken raw: no Python message
        # objects per step (ompr_kinematics.wire)
        command = ServoCommand()
        command.mode = ServoCommand.MODE_RUN
        self.command_image = MessageImage(command, serialize_message, dict(
            _STAMP_FIELDS, **{name: (name, 'f8', 5) for name in _COMMAND_FIELDS}))
        error = ContourError()
        error.header.frame_id = 'world'
        error.estimator = self.config.estimator
        self.error_image = MessageImage(error, serialize_message, dict(
            _STAMP_FIELDS, **{name: (name, 'f8', n) for name, n in _ERROR_FIELDS.items()}))
        self.read_joint_state = JointStateReader()
        self.index = None   # positions of AXIS_NAMES in the incoming joint states

        self.command_pub = self.create_publisher(ServoCommand, '/ompr/servo_command', STREAM)
        self.error_pub = self.create_publisher(ContourError, '/ompr/contour_error', STREAM)
        self.fault_pub = self.create_publisher(Fault, '/ompr/fault', FAULTS)
        self.create_subscription(JointReference, '/ompr/joint_reference', self.on_reference,
                                 LATCHED)
        self.create_subscription(JointState, '/joint_states', self.on_raw_joint_state, STREAM,
                                 raw=True)
        check_parameters(self)
        self.get_logger().info('strategy %s, %g Hz, estimator %s, waiting for the joint '
                               'reference' % (strategy, rate, self.config.estimator))

    # -- reference --------------------------------------------------------------------
    def on_reference(self, msg):
        try:
            reference = msg_to_joint_samples(msg)
            controller = ContourController(self.model, reference, self.config, self.strategy,
                                           self.period_ns * 1e-9)
        except (ValueError, np.linalg.LinAlgError) as error:
            self.raise_fault('bad_reference', 'joint reference rejected: %s' % error, 0)
            return
        self.controller = controller
        self.last_step = -1
        self.get_logger().info('joint reference of %d samples (%.3f s) received: %s ready'
                               % (reference.sample_count, reference.time[-1], self.strategy))

    # -- joint states -----------------------------------------------------------------
    def _check(self, msg, k):
        """The reason this joint state is unusable, or None."""
        names = msg.name
        if names == _AXIS_LIST and len(msg.position) == 5 and len(msg.velocity) == 5:
            # the plant's own layout: one vectorised finiteness check (the hot path)
            self.index = None
            if math.isfinite(sum(msg.position) + sum(msg.velocity)):
                return None
            return self._non_finite(msg, k, range(5))
        names = list(names)
        if self.index is None or len(names) != len(self.index) or \
                any(names[i] != n for i, n in zip(self.index, AXIS_NAMES)):
            missing = [n for n in AXIS_NAMES if n not in names]
            if missing:
                return 'joint state of step %d misses axis %s (names %s)' % (
                    k, ', '.join(missing), names)
            self.index = [names.index(n) for n in AXIS_NAMES]
        if len(msg.position) != len(names) or len(msg.velocity) != len(names):
            return 'joint state of step %d has %d names, %d positions, %d velocities' % (
                k, len(names), len(msg.position), len(msg.velocity))
        return self._non_finite(msg, k, self.index)

    @staticmethod
    def _non_finite(msg, k, index):
        for field in ('position', 'velocity'):
            values = getattr(msg, field)
            for i, name in zip(index, AXIS_NAMES):
                if not math.isfinite(values[i]):
                    return 'joint state of step %d has %s %r for %s' % (
                        k, field, float(values[i]), name)
        return None

    def on_raw_joint_state(self, data):
        try:
            msg = self.read_joint_state(data)
        except CdrError:                     # another sender's layout: the message path
            try:
                msg = deserialize_message(data, JointState)
            except RuntimeError as error:    # not a JointState at all (rclpy's RMWError)
                if not self.faulted:
                    self.raise_fault('bad_joint_state', 'malformed joint state (%d bytes: '
                                     '%s): holding' % (len(data), error),
                                     max(self.last_step, 0))
                return                       # no step to answer: the plant's next states
        self.on_joint_state(msg)             # get hold answers

    def on_joint_state(self, msg):
        """A JointState, or a view of one (its arrays numpy, ompr_kinematics.wire)."""
        stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        k, remainder = divmod(stamp_ns, self.period_ns)
        if k < self.last_step:
            return                                   # older than what we answered: ignore
        if k == self.last_step and self.last_command is not None:
            self.command_pub.publish(self.last_command)   # a republished state: same answer
            return
        if self.controller is None:
            self.get_logger().warn('joint state before the joint reference: not answered',
                                   throttle_duration_sec=2.0)
            return
        if self.wait_for_recorder and self.last_step < 0 and (
                self.command_pub.get_subscription_count() < 2 or
                self.error_pub.get_subscription_count() < 1):
            self.get_logger().info(
                'state %d not answered yet: waiting for the recorder (%d subscribers of the '
                'commands, %d of the contour error)' % (
                    k, self.command_pub.get_subscription_count(),
                    self.error_pub.get_subscription_count()), throttle_duration_sec=2.0)
            return                                   # the plant republishes until we answer
        problem = 'stamp %d ns is not a multiple of the control period %d ns' % (
            stamp_ns, self.period_ns) if remainder else self._check(msg, k)
        if problem is not None and not self.faulted:
            self.raise_fault('bad_joint_state', problem + ': holding', k)
        if self.faulted:
            # a rejected state (e.g. a rogue's, stamped ahead of the plant) is answered with
            # hold but does not move the exchange on: the plant's own states keep getting
            # (hold) answers
            self.publish_hold(msg, k, advance=problem is None)
            return
        if self.index is None:                       # AXIS_NAMES order: buffer copies
            q = np.array(msg.position, dtype=np.float64)
            qdot = np.array(msg.velocity, dtype=np.float64)
        else:
            q = np.array([msg.position[i] for i in self.index])
            qdot = np.array([msg.velocity[i] for i in self.index])
        self.publish_output(msg, self.controller.step(k, q, qdot))

    def publish_output(self, state, out):
        # the command first, filled and sent before the contour error is even written:
        # the plant steps while we do the rest
        stamp = state.header.stamp
        command = self._fill(self.command_image, _COMMAND_FIELDS, stamp, out).to_bytes()
        self.command_pub.publish(command)
        self.error_pub.publish(self._fill(self.error_image, _ERROR_FIELDS, stamp,
                                          out).to_bytes())
        self.last_step, self.last_command = out.step_index, command

    @staticmethod
    def _fill(image, names, stamp, out):
        fields = image.fields
        fields['sec'][0] = stamp.sec
        fields['nanosec'][0] = stamp.nanosec
        fields['step_index'][0] = out.step_index
        for name in names:
            fields[name][:] = getattr(out, name)
        return image

    def publish_hold(self, state, k, advance=True):
        cmd = ServoCommand()
        cmd.header.stamp.sec = state.header.stamp.sec
        cmd.header.stamp.nanosec = state.header.stamp.nanosec
        cmd.step_index = int(k)
        cmd.mode = ServoCommand.MODE_HOLD
        self.command_pub.publish(cmd)
        if advance:
            self.last_step, self.last_command = int(k), cmd

    def raise_fault(self, code, text, k):
        self.faulted = True
        self.get_logger().error(text)
        fault = Fault()
        # sim time of step k: a bag's header stamps are all on the plant's clock (bags.md)
        fault.header.stamp.sec, fault.header.stamp.nanosec = divmod(
            max(int(k), 0) * self.period_ns, 1_000_000_000)
        fault.node = self.get_name()
        fault.severity = Fault.SEVERITY_HOLD
        fault.code = code
        fault.message = text
        fault.step_index = int(k)
        self.fault_pub.publish(fault)


def main(args=None):
    """Spin until Ctrl-C / SIGTERM (exit 0); a bad configuration (also an unknown
    parameter) exits 2. The executor is ros_common.make_executor's (EventsExecutor)."""
    return run_node(ContourControllerNode, NODE_NAME, args=args,
                    config_errors=(RobotConfigError, ControllerConfigError))


if __name__ == '__main__':
    sys.exit(main())
