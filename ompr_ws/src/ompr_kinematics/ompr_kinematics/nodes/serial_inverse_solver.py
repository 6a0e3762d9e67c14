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

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ompr_msgs.msg import Fault, JointReference, TaskReference

from ..conversions import joint_samples_to_msg, msg_to_task_samples
from ..core.robot import OmprRobot, ReachabilityError
from ..core.robot_model import RobotConfigError, load_robot
from ..ros_common import check_parameters

TASK_TOPIC = '/ompr/task_reference'
JOINT_TOPIC = '/ompr/joint_reference'
FAULT_TOPIC = '/ompr/fault'

LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
FAULT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)

METHODS = ('closed_form', 'search')
# Every parameter the node declares (checked by prepare_run and check_parameters).
PARAMETER_NAMES = ('robot_file', 'method', 'exit_on_reject')
EXIT_REJECTED = 3
FAULT_DELIVERY_TIMEOUT = 5.0   # s, for a fault reader to match before exiting


class ReferenceRejected(Exception):
    """Raised out of the executor after a rejection when exit_on_reject is set."""


class SerialInverseSolver(Node):
    def __init__(self, **kwargs):
        kwargs.setdefault('node_name', 'serial_inverse_solver')
        super().__init__(**kwargs)
        self.declare_parameter('robot_file', '', ParameterDescriptor(
            description="robot description YAML; '' = the package's config/ompr_robot.yaml",
            read_only=True))
        self.declare_parameter('method', 'closed_form', ParameterDescriptor(
            description="how O3 is found: 'closed_form' (closest point) or 'search' "
                        "(the paper's numerical search, eqs. 7-8, step serial.search_step)",
            read_only=True))
        self.declare_parameter('exit_on_reject', False, ParameterDescriptor(
            description='exit with status 3 after rejecting a reference (once the fault '
                        'is delivered), instead of waiting for the next one', read_only=True))
        check_parameters(self)
        self.exit_on_reject = self.get_parameter('exit_on_reject').value
        robot_file = self.get_parameter('robot_file').value or None
        self.method = self.get_parameter('method').value
        if self.method not in METHODS:
            raise ValueError("parameter method must be one of %s, got %r"
                             % (', '.join(METHODS), self.method))
        self.robot = OmprRobot(load_robot(robot_file))
        self.solved_count = 0
        self.rejected_count = 0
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
            # The fault is transient local, but it dies with this process: wait (bounded)
            # until a reader has matched (the recorder subscribes once it discovers this
            # publisher) and has acknowledged it, then exit.
            deadline = time.monotonic() + FAULT_DELIVERY_TIMEOUT
            while self._fault_pub.get_subscription_count() < 1 and \
                    time.monotonic() < deadline:
                time.sleep(0.02)
            self._fault_pub.wait_for_all_acked(Duration(seconds=2.0))
            raise ReferenceRejected(text)


def main(args=None):
    status = 0
    try:
        rclpy.init(args=args)
        node = SerialInverseSolver()
        try:
            rclpy.spin(node)
        finally:
            node.destroy_node()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ReferenceRejected:
        status = EXIT_REJECTED
    except (RobotConfigError, ValueError) as error:
        print('serial_inverse_solver: %s' % error, file=sys.stderr)
        status = 1
    finally:
        rclpy.try_shutdown()
    return status


if __name__ == '__main__':
    sys.exit(main())
