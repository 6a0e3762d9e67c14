"""The offline serial inverse solution node (paper section 5: solved on the PC, offline).

    ros2 run ompr_kinematics serial_inverse_solver [--ros-args -p robot_file:=... -p method:=search]

Subscribes /ompr/task_reference (ompr_msgs/TaskReference; reliable, transient local, depth 1),
solves the 5 axes with OmprRobot.inverse_solution and publishes /ompr/joint_reference
(ompr_msgs/JointReference, same QoS). A reference with any sample beyond a limit (leg
stroke, UP length, head range, cond(J), unreachable O3) is rejected before any motion:
an error naming the sample index, time, position and limit is logged and published as
ompr_msgs/Fault on /ompr/fault (transient local, depth 10); nothing goes to
/ompr/joint_reference. The node keeps running and solves the next reference.

Inputs (docs/architecture.md, "Validation of the inputs"): the task reference is taken
from one writer, the graph's own (ompr_kinematics.ros.writer_guard: the writer of the first
accepted reference, known by its publisher GID; while the planner is in the graph, only
it); another writer's references are dropped and counted and the writer reported once
(log, Fault foreign_writer, /diagnostics; with foreign_writers: fault a stop fault).
Every field is checked first (ompr_kinematics.core.message_checks: sizes, finiteness,
sample counts against times, uniform increasing times, unit Frenet vectors, curvature
radii), naming the field, the value and the rule. Once a joint reference is published, a
changed task reference is refused (reference_changed), the published one kept.

Parameters: robot_file (string, '' = the package's config/ompr_robot.yaml),
method ('closed_form' or 'search': how O3 is found, eqs. 7-8), exit_on_reject (bool: exit
with status 3 after a rejection, once the fault is delivered; what a run script wants).
"""

import sys
import time

from rclpy.duration import Duration
from rclpy.node import Node

from ompr_msgs.msg import Fault, JointReference, TaskReference

from rclpy.serialization import deserialize_message

from ompr_kinematics.ros.conversions import joint_samples_to_msg, msg_to_task_samples
from ..core.message_checks import check_task_reference
from ..core.robot import OmprRobot, ReachabilityError
from ..core.robot_model import RobotConfigError, load_robot
from ompr_kinematics.ros.parameter_table import Param, ParameterTable, declare_table
from ompr_kinematics.ros.node_runner import check_parameters, run_node
from ompr_kinematics.ros.qos import FAULT_QOS, LATCHED
from ompr_kinematics.ros.writer_guard import POLICIES, GuardedInput, GuardedNode

TASK_TOPIC = '/ompr/task_reference'
JOINT_TOPIC = '/ompr/joint_reference'
FAULT_TOPIC = '/ompr/fault'

NODE_NAME = 'serial_inverse_solver'
METHODS = ('closed_form', 'search')
# The node's parameters (declared at once; prepare_run checks parameter files against
# the table before any node starts; ompr_experiments.cli.catalog lists it).
PARAMETERS = ParameterTable(NODE_NAME, [
    Param('robot_file', '', "Robot description YAML; '' = the package's "
          'config/ompr_robot.yaml'),
    Param('method', 'closed_form', "How O3 is found: 'closed_form' (closest point) or "
          "'search' (the paper's numerical search, eqs. 7-8, step serial.search_step)",
          choices=METHODS),
    Param('exit_on_reject', False, 'Exit with status 3 after rejecting a reference (once '
          'the fault is delivered), instead of waiting for the next one'),
    Param('foreign_writers', 'reject', "A second publisher on /ompr/task_reference: 'reject' "
          "(drop and count its messages, warn once) or 'fault' (the same, with a stop "
          'fault, and exit 1 with exit_on_reject)', choices=POLICIES),
])
PARAMETER_NAMES = PARAMETERS.names
EXIT_REJECTED = 3
FAULT_DELIVERY_TIMEOUT = 5.0   # s, for a fault reader to match before exiting


class SerialInverseSolver(GuardedNode, Node):
    """Solves every task reference it receives (see the module docstring). With
    exit_on_reject, `done` turns true after a rejection (exit_code 3) and
    `deliver_pending()` delivers the fault before the process exits."""

    def __init__(self, **kwargs):
        kwargs.setdefault('node_name', NODE_NAME)
        super().__init__(**kwargs)
        values = declare_table(self, PARAMETERS)
        check_parameters(self)
        self.exit_on_reject = values['exit_on_reject']
        self.method = values['method']
        self.robot = OmprRobot(load_robot(values['robot_file'] or None))
        self.solved_count = 0
        self.rejected_count = 0
        self.done = False
        self.exit_code = None
        self._joint_pub = self.create_publisher(JointReference, JOINT_TOPIC, LATCHED)
        self._fault_pub = self.create_publisher(Fault, FAULT_TOPIC, FAULT_QOS)
        self.published_data = None      # CDR bytes of the task reference solved
        self.inputs = GuardedInput(self, values['foreign_writers'], self._on_foreign_writer)
        self.inputs.publish_diagnostics('ompr_kinematics')
        self.inputs.subscribe(TaskReference, TASK_TOPIC, LATCHED, self._on_raw_task)
        self.get_logger().info('robot %s (%s), method %s; waiting for %s' % (
            self.robot.model.name, self.robot.model.source, self.method, TASK_TOPIC))

    def _on_foreign_writer(self, topic, writer):
        text = self.inputs.foreign_text(topic, writer)
        self.get_logger().warning(text)
        fatal = self.inputs.policy == 'fault'
        self._publish_fault('foreign_writer', text,
                            Fault.SEVERITY_STOP if fatal else Fault.SEVERITY_WARN)
        self.inputs.publish_status()
        if fatal and self.exit_on_reject:
            self.exit_code = 1
            self.done = True

    def _on_raw_task(self, data, writer):
        if self.published_data is not None:
            if data != self.published_data:
                text = ('a changed task reference (%d bytes, %s) after %s was published: '
                        'refused, the published one kept' % (len(data), writer, JOINT_TOPIC))
                self.inputs.refuse(TASK_TOPIC, 'changed', text)
                self._publish_fault('reference_changed', text, Fault.SEVERITY_WARN)
            return
        try:
            msg = deserialize_message(data, TaskReference)
        except Exception as error:           # rclpy raises RMWError / RuntimeError
            self._reject('invalid_task_reference', '%s: %d bytes that are no '
                         'ompr_msgs/TaskReference (%s)' % (TASK_TOPIC, len(data), error),
                         writer, 'undecodable')
            return
        self._on_task(msg, data, writer)

    def _on_task(self, msg, data, writer):
        try:
            check_task_reference(msg, topic=TASK_TOPIC)
            task = msg_to_task_samples(msg)
        except ValueError as error:          # MessageProblem is one
            self._reject('invalid_task_reference', 'invalid task reference %r, nothing '
                         'published on %s: %s' % (msg.path_name, JOINT_TOPIC, error), writer)
            return
        if not self.inputs.accept(TASK_TOPIC, writer):
            return
        try:
            joints = self.robot.inverse_solution(task, method=self.method)
        except ReachabilityError as error:
            self._reject('unreachable_reference', 'task reference %r (%d samples) rejected, '
                         'nothing published on %s: %s' % (task.path_name, task.sample_count,
                                                           JOINT_TOPIC, error), writer)
            return
        except (ValueError, ArithmeticError, IndexError) as error:
            self._reject('invalid_task_reference', 'task reference %r rejected, nothing '
                         'published on %s: %s' % (task.path_name, JOINT_TOPIC, error), writer)
            return
        # stamp 0: it exists before the run, whose clock is the plant's sim time (bags.md)
        out = joint_samples_to_msg(joints)
        self._joint_pub.publish(out)
        self.published_data = data
        self.solved_count += 1
        cond = joints.jacobian_condition
        self.get_logger().info(
            'published %s: %d samples of %r, legs %.4f..%.4f m, cond(J) %.3f..%.3f' % (
                JOINT_TOPIC, joints.sample_count, task.path_name,
                joints.position[:, :3].min(), joints.position[:, :3].max(),
                cond.min() if cond.size else 0.0, cond.max() if cond.size else 0.0))

    def _reject(self, code, text, writer=None, reason='invalid'):
        """A refused task reference: counted and a stop fault (the run cannot start); with
        exit_on_reject the node exits 3, unless the reference came from a stranger while
        the graph's own planner is there (a stranger cannot stop the experiment)."""
        self.rejected_count += 1
        stranger = writer is not None and not self.inputs.may_pin(TASK_TOPIC, writer)
        if stranger:
            self.inputs.refuse(TASK_TOPIC, reason, '%s (from %s, not taken)' % (text, writer))
            return
        self.inputs.refuse(TASK_TOPIC, reason, text, warn=False)
        self._publish_fault(code, text, Fault.SEVERITY_STOP)
        if self.exit_on_reject:
            self.exit_code = EXIT_REJECTED
            self.done = True

    def _publish_fault(self, code, text, severity):
        fault = Fault()
        fault.header.frame_id = 'world'             # stamp 0: before the run (bags.md)
        fault.node = self.get_fully_qualified_name()
        fault.severity = severity
        fault.code = code
        fault.message = text
        fault.step_index = 0
        self._fault_pub.publish(fault)

    def deliver_pending(self, timeout=FAULT_DELIVERY_TIMEOUT):
        """Before exiting after a rejection: the fault is transient local, but it dies
        with this process. Wait (bounded, ending early when a signal shuts the context
        down) until a reader has matched (the recorder subscribes once it discovers this
        publisher) and has acknowledged it."""
        deadline = time.monotonic() + timeout
        while self._fault_pub.get_subscription_count() < 1 and self.context.ok() and \
                time.monotonic() < deadline:
            time.sleep(0.02)
        if self.context.ok():
            self._fault_pub.wait_for_all_acked(Duration(seconds=2.0))


def main(args=None):
    """Solve references until Ctrl-C / SIGTERM (exit 0); exit 3 after a rejection with
    exit_on_reject; a bad configuration (also an unknown parameter) exits 2."""
    return run_node(SerialInverseSolver, NODE_NAME, args=args,
                    config_errors=(RobotConfigError,))


if __name__ == '__main__':
    sys.exit(main())
