"""Node `contour_controller`: the contour controller of Fig. 7 between the joint
reference and the servo plant.

    ros2 run ompr_contour_ctrl contour_controller --ros-args -p strategy:=ff_ccc

Subscribes /ompr/joint_reference (latched) and /joint_states; answers every joint state
of step k with one ompr_msgs/ServoCommand (step_index k) on /ompr/servo_command and one
ompr_msgs/ContourError on /ompr/contour_error (the lock-step protocol of
docs/architecture.md; against a real-time plant the same answers are simply the latest
command).

Inputs (docs/architecture.md, "Validation of the inputs"): both topics are taken from one
writer each, the graph's own (ompr_kinematics.ros.writer_guard: the writer of the first
accepted message, known by its publisher GID); another writer's messages are dropped and
counted and the writer is reported once (log, Fault foreign_writer, /diagnostics), and
with foreign_writers: fault the controller holds. Every field is checked
(ompr_kinematics.core.message_checks). A bad joint state or joint reference of the
graph's own writer (NaN/Inf, wrong names or sizes, a stamp off the period, a position
beyond the stroke, bytes that are no message at all) latches a fault (/ompr/fault): from
then on the controller answers with MODE_HOLD commands only; it never sends a command
computed from bad data. A changed joint reference once one is held is refused
(reference_changed), the held one kept.
"""

import sys

import numpy as np
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from ompr_kinematics.ros.conversions import msg_to_joint_samples
from ompr_kinematics.core.message_checks import (Bounds, MessageProblem, check_joint_reference,
                                                 check_joint_state, check_stamp)
from ompr_kinematics.core.robot_model import RobotConfigError, load_robot
from ompr_kinematics.core.samples import control_period_ns
from ompr_kinematics.ros.parameter_table import Param, ParameterTable, declare_table
from ompr_kinematics.ros.node_runner import check_parameters, run_node
from ompr_kinematics.ros.qos import FAULT_QOS, LATCHED, STREAM
from ompr_kinematics.ros.wire import STAMP_FIELDS, CdrError, JointStateReader, MessageImage
from ompr_kinematics.ros.writer_guard import POLICIES, GuardedInput, GuardedNode
from ompr_msgs.msg import ContourError, Fault, JointReference, ServoCommand

from ompr_contour_ctrl.core.controller import ContourController
from ompr_contour_ctrl.core.trajectories import PATH_TYPES
from ompr_contour_ctrl.core.controller_config import (STRATEGIES, ControllerConfigError,
                                                      load_controller_config)
from ompr_contour_ctrl.core.strategies import StrategyFault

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
    Param('strategy', 'ff_ccc', 'Control strategy, any registered one (docs/strategies.md; '
          '`catalog strategies` lists them): %s; the literature\'s baselines vgcc, ecc, mpcc; '
          'and those other packages register' % '; '.join(
              '%s: %s' % item for item in STRATEGY_DESCRIPTIONS.items()),
          choices=STRATEGIES),
    Param('robot_file', '', 'Robot description YAML (empty: the package default)'),
    Param('gains_file', '', 'Controller gains YAML (empty: the package default)'),
    Param('control_rate', 1000.0, "Control rate; must equal the plant's", unit='Hz',
          range=(10.0, 20000.0)),
    Param('wait_for_recorder', False, 'Answer the first joint state only once a recorder '
          'subscribes to both output topics (so the bag holds every command)'),
    Param('foreign_writers', 'reject', 'A second publisher on /joint_states or '
          "/ompr/joint_reference: 'reject' (drop and count its messages, warn once) or "
          "'fault' (the same, and hold)", choices=POLICIES),
])
PARAMETER_NAMES = PARAMETERS.names
JOINT_STATES = '/joint_states'
JOINT_REFERENCE = '/ompr/joint_reference'
_STAMP_FIELDS = dict(STAMP_FIELDS, step_index=('step_index', 'u8', 1))
_COMMAND_FIELDS = ('position_reference', 'compensation', 'velocity_feedforward',
                   'torque_feedforward')
_ERROR_FIELDS = {'error_frenet': 3, 'error_world': 3, 'magnitude': 1,
                 'tracking_error_world': 3, 'leg_tracking_error': 3,
                 'compensation_world': 3, 'curvature_radius': 1}


class ContourControllerNode(GuardedNode, Node):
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
        try:
            self.period_ns = control_period_ns(rate)
        except ValueError as error:
            raise ValueError("parameter 'control_rate': %s" % error) from None
        self.wait_for_recorder = values['wait_for_recorder']

        self.controller = None
        self.last_step = -1
        self.last_command = None
        self.last_error = None
        self.faulted = False
        # the per-step outputs as serialized messages written in place (MODE_RUN commands;
        # hold commands are ordinary messages), joint states taken raw: no Python message
        # objects per step (ompr_kinematics.ros.wire)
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
        self.bounds = Bounds.from_model(self.model)
        self.reference_data = None      # CDR bytes of the joint reference held

        self.command_pub = self.create_publisher(ServoCommand, '/ompr/servo_command', STREAM)
        self.error_pub = self.create_publisher(ContourError, '/ompr/contour_error', STREAM)
        self.fault_pub = self.create_publisher(Fault, '/ompr/fault', FAULTS)
        self.inputs = None
        check_parameters(self)
        self.inputs = GuardedInput(self, values['foreign_writers'], self.on_foreign_writer)
        self.inputs.publish_diagnostics('ompr_contour_ctrl')
        self.inputs.subscribe(JointReference, JOINT_REFERENCE, LATCHED, self.on_raw_reference)
        self.inputs.subscribe(JointState, JOINT_STATES, STREAM, self.on_raw_joint_state)
        self.get_logger().info('strategy %s, %g Hz, estimator %s, waiting for the joint '
                               'reference' % (strategy, rate, self.config.estimator))

    # -- inputs -----------------------------------------------------------------------
    def on_foreign_writer(self, topic, writer):
        text = self.inputs.foreign_text(topic, writer)
        if self.inputs.policy == 'fault':
            if not self.faulted:
                self.raise_fault('foreign_writer', text + ': holding', max(self.last_step, 0))
            return
        self.get_logger().warning(text)
        self.publish_fault('foreign_writer', text, Fault.SEVERITY_WARN, max(self.last_step, 0))
        self.inputs.publish_status()

    def refuse(self, topic, writer, reason, text, k=None):
        """A message refused: from the graph's own writer (pinned) a fault (hold from now
        on), from any other writer (none pinned yet) counted and logged only."""
        own = self.inputs.pinned(topic)
        if own is not None and writer.gid == own.gid:
            self.inputs.refuse(topic, reason, text, warn=False)
            if not self.faulted:
                code = 'bad_reference' if topic == JOINT_REFERENCE else 'bad_joint_state'
                self.raise_fault(code, text + ': holding', max(self.last_step, 0) if k is None
                                 else k)
            return
        self.inputs.refuse(topic, reason, '%s (from %s, not taken)' % (text, writer))

    # -- reference --------------------------------------------------------------------
    def on_raw_reference(self, data, writer):
        if self.reference_data is not None:
            if data != self.reference_data:
                self.inputs.refuse(JOINT_REFERENCE, 'changed', 'a changed joint reference '
                                   'while one is held: refused, the held one kept')
                self.publish_fault('reference_changed', 'a changed joint reference (%d '
                                   'bytes, %s) while one is held: refused, the held one kept'
                                   % (len(data), writer), Fault.SEVERITY_WARN,
                                   max(self.last_step, 0))
            return
        try:
            msg = deserialize_message(data, JointReference)
        except Exception as error:           # rclpy raises RMWError / RuntimeError
            self.refuse(JOINT_REFERENCE, writer, 'undecodable', '%d bytes that are no '
                        'ompr_msgs/JointReference (%s)' % (len(data), error))
            return
        try:
            check_joint_reference(msg, self.bounds, PATH_TYPES)
            reference = msg_to_joint_samples(msg)
            controller = ContourController(self.model, reference, self.config, self.strategy,
                                           self.period_ns * 1e-9)
        except (ValueError, np.linalg.LinAlgError) as error:   # MessageProblem is one
            self.refuse(JOINT_REFERENCE, writer, 'invalid', 'joint reference rejected: %s'
                        % error)
            if self.inputs.may_pin(JOINT_REFERENCE, writer) and not self.faulted:
                self.raise_fault('bad_reference', 'joint reference rejected: %s' % error, 0)
            return
        if not self.inputs.accept(JOINT_REFERENCE, writer):
            return
        self.reference_data = data
        self.controller = controller
        self.last_step = -1
        self.get_logger().info('joint reference of %d samples (%.3f s) received: %s ready'
                               % (reference.sample_count, reference.time[-1], self.strategy))

    # -- joint states -----------------------------------------------------------------
    def on_raw_joint_state(self, data, writer):
        try:
            msg = self.read_joint_state(data)
        except CdrError:                     # another sender's layout: the message path
            try:
                msg = deserialize_message(data, JointState)
            except Exception as error:       # not a JointState at all (rclpy's RMWError)
                self.refuse(JOINT_STATES, writer, 'undecodable', 'malformed joint state (%d '
                            'bytes: %s)' % (len(data), error))
                return
        try:
            k, index = check_joint_state(msg, self.bounds, self.period_ns)
        except MessageProblem as problem:
            k = None
            try:
                k = check_stamp(JOINT_STATES, msg.header.stamp) // self.period_ns
            except MessageProblem:
                pass
            self.refuse(JOINT_STATES, writer, 'invalid', str(problem), k)
            own = self.inputs.pinned(JOINT_STATES)
            if own is not None and writer.gid == own.gid and k is not None and \
                    k >= self.last_step and self.controller is not None:
                # the graph's own state, unusable: answered with hold, the exchange not
                # moved on (the plant's next states get hold answers)
                self.publish_hold(msg, k, advance=False)
            return
        self.on_joint_state(msg, k, index, writer)

    def on_joint_state(self, msg, k, index, writer):
        """A checked JointState of step k (or a view of one, its arrays numpy:
        ompr_kinematics.ros.wire); `index`: the position of each AXIS_NAMES entry in its
        arrays, None for that order."""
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
        if not self.inputs.accept(JOINT_STATES, writer):   # pins the writer answered first
            return
        if self.faulted:
            self.publish_hold(msg, k)
            return
        if index is None:                            # AXIS_NAMES order: buffer copies
            q = np.array(msg.position, dtype=np.float64)
            qdot = np.array(msg.velocity, dtype=np.float64)
        else:
            q = np.array([msg.position[i] for i in index])
            qdot = np.array([msg.velocity[i] for i in index])
        try:
            out = self.controller.step(k, q, qdot)
        except StrategyFault as fault:       # the strategy raised or gave NaN: contained
            self.raise_fault('strategy_error', '%s: holding' % fault, k)
            self.publish_hold(msg, k)
            return
        self.publish_output(msg, out)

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
        """Latch a fault: hold from now on."""
        self.faulted = True
        self.get_logger().error(text)
        self.publish_fault(code, text, Fault.SEVERITY_HOLD, k)

    def publish_fault(self, code, text, severity, k):
        fault = Fault()
        # sim time of step k: a bag's header stamps are all on the plant's clock (bags.md)
        fault.header.stamp.sec, fault.header.stamp.nanosec = divmod(
            max(int(k), 0) * self.period_ns, 1_000_000_000)
        fault.node = self.get_name()
        fault.severity = severity
        fault.code = code
        fault.message = text
        fault.step_index = int(k)
        self.fault_pub.publish(fault)


def main(args=None):
    """Spin until Ctrl-C / SIGTERM (exit 0); a bad configuration (also an unknown
    parameter) exits 2. The executor is node_runner.make_executor's (EventsExecutor)."""
    return run_node(ContourControllerNode, NODE_NAME, args=args,
                    config_errors=(RobotConfigError, ControllerConfigError))


if __name__ == '__main__':
    sys.exit(main())
