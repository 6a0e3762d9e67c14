"""The offline serial inverse solution node (paper section 5: solved on the PC, offline).

    ros2 run ompr_kinematics serial_inverse_solver [--ros-args -p robot_file:=... -p method:=search]

Subscribes /ompr/task_reference (ompr_msgs/TaskReference; reliable, transient local, depth 1),
solves the 5 axes with OmprRobot.inverse_solution and publishes /ompr/joint_reference
(ompr_msgs/JointReference, same QoS). A reference with any sample beyond a limit (leg
stroke, UP length, head range, cond(J), unreachable O3) is rejected before any motion:
an error naming the sample index, time, position and limit is logged and published as
ompr_msgs/Fault on /ompr/fault (transient local, depth 10); nothing goes to
/ompr/joint_reference. The node keeps running and solves the next reference.

Parameters: robot_file (string, '' = the package's config/ompr_robot.yaml),
method ('closed_form' or 'search': how O3 is found, eqs. 7-8), exit_on_reject (bool: exit
with status 3 after a rejection, once the fault is delivered; what a run script wants).
"""

import sys
import time

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ompr_msgs.msg import Fault, JointReference, TaskReference

from ..conversions import joint_samples_to_msg, msg_to_task_samples
from ..core.robot import OmprRobot, ReachabilityError
from ..core.robot_model import RobotConfigError, load_robot
from ..parameter_table import Param, ParameterTable, declare_table
from ..ros_common import check_parameters, run_node

TASK_TOPIC = '/ompr/task_reference'
JOINT_TOPIC = '/ompr/joint_reference'
FAULT_TOPIC = '/ompr/fault'

LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
FAULT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)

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
])
PARAMETER_NAMES = PARAMETERS.names
EXIT_REJECTED = 3
FAULT_DELIVERY_TIMEOUT = 5.0   # s, for a fault reader to match before exiting


class SerialInverseSolver(Node):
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
        self._task_sub = self.create_subscription(TaskReference, TASK_TOPIC, self._on_task,
                                                  LATCHED)
        self.get_logger().info('robot %s (%s), method %s; waiting for %s' % (
            self.robot.model.name, self.robot.model.source, self.method, TASK_TOPIC))

    def _on_task(self, msg):
        try:
            task = msg_to_task_samples(msg)
        except ValueError as error:
            self._reject('invalid_task_reference', 'invalid task reference %r: %s'
                         % (msg.path_name, error))
            return
        try:
            joints = self.robot.inverse_solution(task, method=self.method)
        except ReachabilityError as error:
            self._reject('unreachable_reference', 'task reference %r (%d samples) rejected, '
                         'nothing published on %s: %s' % (task.path_name, task.sample_count,
                                                           JOINT_TOPIC, error))
            return
        except ValueError as error:
            self._reject('invalid_task_reference', 'task reference %r rejected, nothing '
                         'published on %s: %s' % (task.path_name, JOINT_TOPIC, error))
            return
        # stamp 0: it exists before the run, whose clock is the plant's sim time (bags.md)
        out = joint_samples_to_msg(joints)
        self._joint_pub.publish(out)
        self.solved_count += 1
        cond = joints.jacobian_condition
        self.get_logger().info(
            'published %s: %d samples of %r, legs %.4f..%.4f m, cond(J) %.3f..%.3f' % (
                JOINT_TOPIC, joints.sample_count, task.path_name,
                joints.position[:, :3].min(), joints.position[:, :3].max(),
                cond.min() if cond.size else 0.0, cond.max() if cond.size else 0.0))

    def _reject(self, code, text):
        self.rejected_count += 1
        self.get_logger().error(text)
        fault = Fault()
        fault.header.frame_id = 'world'             # stamp 0: before the run (bags.md)
        fault.node = self.get_fully_qualified_name()
        fault.severity = Fault.SEVERITY_STOP
        fault.code = code
        fault.message = text
        fault.step_index = 0
        self._fault_pub.publish(fault)
        if self.exit_on_reject:
            self.exit_code = EXIT_REJECTED
            self.done = True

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
