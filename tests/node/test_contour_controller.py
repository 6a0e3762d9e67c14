"""The contour_controller node through topics: it answers a joint state with a command
whose compensation reduces the contour error, answers a repeated state identically, and
rejects bad joint states (NaN/Inf, wrong names, a missing axis, bytes that are no
JointState) with a fault and MODE_HOLD commands only, never a command computed from bad
data."""

import math

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, QoSReliabilityPolicy
from sensor_msgs.msg import JointState

from ompr_contour_ctrl.core.trajectories import build_trajectory, path_from_parameters
from ompr_contour_ctrl.nodes.contour_controller import ContourControllerNode
from ompr_kinematics.ros.conversions import joint_samples_to_msg
from ompr_kinematics.core.robot import OmprRobot
from ompr_kinematics.core.robot_model import AXIS_NAMES, load_robot
from ompr_msgs.msg import ContourError, Fault, JointReference, ServoCommand
from ompr_kinematics.ros.qos import FAULT_QOS, LATCHED

STREAM = QoSProfile(depth=100, reliability=QoSReliabilityPolicy.RELIABLE)
MODEL = load_robot()
ROBOT = OmprRobot(MODEL)
TASK = build_trajectory('arc')
REFERENCE = ROBOT.inverse_solution(TASK)
EXACT = path_from_parameters(TASK.path_name, TASK.path_parameters)


class Graph:
    """The controller node plus a test node playing planner/solver and plant."""

    def __init__(self, context, strategy='ccc'):
        self.controller = ContourControllerNode(
            context=context, parameter_overrides=[Parameter('strategy', value=strategy)])
        self.peer = rclpy.create_node('test_peer', context=context)
        self.reference_pub = self.peer.create_publisher(JointReference,
                                                        '/ompr/joint_reference', LATCHED)
        self.state_pub = self.peer.create_publisher(JointState, '/joint_states', STREAM)
        self.commands, self.errors, self.faults = [], [], []
        self.peer.create_subscription(ServoCommand, '/ompr/servo_command',
                                      self.commands.append, STREAM)
        self.peer.create_subscription(ContourError, '/ompr/contour_error',
                                      self.errors.append, STREAM)
        self.peer.create_subscription(Fault, '/ompr/fault', self.faults.append, FAULT_QOS)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.controller)
        self.executor.add_node(self.peer)

    def start(self, spin_until):
        self.reference_pub.publish(joint_samples_to_msg(REFERENCE))
        assert spin_until(self.executor, lambda: self.controller.controller is not None, 20.0)
        assert spin_until(self.executor, lambda: self.state_pub.get_subscription_count() > 0
                          and self.commands_matched(), 10.0)

    def commands_matched(self):
        return self.controller.command_pub.get_subscription_count() > 0

    def send(self, k, q, qdot=None, names=AXIS_NAMES):
        msg = JointState()
        msg.header.stamp.sec, nanosec = divmod(k * 1_000_000, 1_000_000_000)
        msg.header.stamp.nanosec = nanosec
        msg.name = list(names)
        msg.position = [float(v) for v in q]
        msg.velocity = [float(v) for v in (np.zeros(len(q)) if qdot is None else qdot)]
        msg.effort = [0.0] * len(q)
        self.state_pub.publish(msg)

    def close(self):
        self.executor.shutdown()
        self.controller.destroy_node()
        self.peer.destroy_node()


@pytest.fixture
def graph(ros_context, spin_until):
    g = Graph(ros_context)
    g.start(spin_until)
    yield g
    g.close()


def _reference_at(k):
    return REFERENCE.position[0] if k == 0 else np.array(
        [np.interp(k * 1e-3, REFERENCE.time, REFERENCE.position[:, j]) for j in range(5)])


def test_command_compensation_reduces_the_contour_error(graph, spin_until):
    k = 5000
    q = _reference_at(k) + np.array([4e-5, -3e-5, 2e-5, 0.0, 0.0])
    graph.send(k, q)
    assert spin_until(graph.executor, lambda: graph.commands and graph.errors, 10.0)
    cmd, err = graph.commands[0], graph.errors[0]
    assert cmd.step_index == k and err.step_index == k and cmd.mode == ServoCommand.MODE_RUN
    before = EXACT.nearest(ROBOT.forward(q).position).distance
    assert err.magnitude == pytest.approx(before, rel=0.02)
    after = EXACT.nearest(ROBOT.forward(q + 0.1 * np.asarray(cmd.compensation)).position)
    assert after.distance < before
    assert not np.any(cmd.torque_feedforward)            # ccc: no feedforward


def test_repeated_state_gets_the_same_answer_without_integrating_twice(graph, spin_until):
    q = _reference_at(100) + np.array([1e-4, 0.0, 0.0, 0.0, 0.0])
    graph.send(100, q)
    assert spin_until(graph.executor, lambda: len(graph.commands) == 1, 10.0)
    integral = graph.controller.controller.cross_coupling.integral.copy()
    graph.send(100, q)
    assert spin_until(graph.executor, lambda: len(graph.commands) == 2, 10.0)
    np.testing.assert_array_equal(graph.commands[0].compensation, graph.commands[1].compensation)
    np.testing.assert_array_equal(graph.controller.controller.cross_coupling.integral, integral)
    assert len(graph.errors) == 1                          # the error sample is not repeated
    graph.send(99, q)                                     # an older state: ignored
    graph.send(101, q)
    assert spin_until(graph.executor, lambda: len(graph.commands) == 3, 10.0)
    assert graph.commands[2].step_index == 101


@pytest.mark.parametrize('case', ['nan_position', 'inf_velocity', 'wrong_names',
                                  'missing_axis'])
def test_bad_joint_state_faults_and_holds(graph, spin_until, case):
    good = _reference_at(10)
    graph.send(9, good)
    assert spin_until(graph.executor, lambda: len(graph.commands) == 1, 10.0)
    q, qdot, names = good.copy(), np.zeros(5), list(AXIS_NAMES)
    if case == 'nan_position':
        q[1] = math.nan
    elif case == 'inf_velocity':
        qdot[4] = math.inf
    elif case == 'wrong_names':
        names[2] = 'ups_three'
    else:
        names, q, qdot = names[:4], q[:4], qdot[:4]
    graph.send(10, q, qdot, names)
    assert spin_until(graph.executor, lambda: graph.faults and len(graph.commands) == 2, 10.0)
    fault = graph.faults[0]
    assert fault.code == 'bad_joint_state' and fault.severity == Fault.SEVERITY_HOLD
    assert fault.step_index == 10
    # the message names the topic, the field, the value and the rule
    expected = {'nan_position': '/joint_states: position[1] (ups2) = nan: must be finite',
                'inf_velocity': '/joint_states: velocity[4] (head_phi) = inf: must be finite',
                'wrong_names': "/joint_states: name = ['ups1', 'ups2', 'ups_three', 'head_psi', "
                               "'head_phi']: must be the 5 axes ups1, ups2, ups3, head_psi, "
                               "head_phi, each once (it misses axis ups3)",
                'missing_axis': 'misses axis head_phi'}[case]
    assert expected in fault.message, fault.message
    hold = graph.commands[1]
    assert hold.mode == ServoCommand.MODE_HOLD and hold.step_index == 10
    assert not np.any(hold.position_reference) and not np.any(hold.torque_feedforward)
    assert len(graph.errors) == 1                          # no contour error from bad data
    graph.send(11, good)                                   # the fault is latched
    assert spin_until(graph.executor, lambda: len(graph.commands) == 3, 10.0)
    assert graph.commands[2].mode == ServoCommand.MODE_HOLD


def test_malformed_joint_state_faults_and_holds(graph, spin_until):
    good = _reference_at(10)
    graph.send(9, good)
    assert spin_until(graph.executor, lambda: len(graph.commands) == 1, 10.0)
    graph.state_pub.publish(b'\x00\x01\x00\x00' + b'\xff' * 40)   # CDR header, no JointState
    assert spin_until(graph.executor, lambda: graph.faults, 10.0)
    fault = graph.faults[0]
    assert fault.code == 'bad_joint_state' and fault.severity == Fault.SEVERITY_HOLD
    assert 'malformed joint state (44 bytes' in fault.message and fault.step_index == 9
    graph.send(10, good)                                   # the node lives on, holding
    assert spin_until(graph.executor, lambda: len(graph.commands) == 2, 10.0)
    assert graph.commands[1].mode == ServoCommand.MODE_HOLD
    assert len(graph.errors) == 1


def test_states_before_the_reference_are_not_answered(ros_context, spin_until):
    g = Graph(ros_context)
    try:
        assert spin_until(g.executor, lambda: g.state_pub.get_subscription_count() > 0, 10.0)
        g.send(0, REFERENCE.position[0])
        spin_until(g.executor, lambda: bool(g.commands), 0.5)
        assert g.commands == []
    finally:
        g.close()


def test_unknown_strategy_is_refused(ros_context):
    with pytest.raises(ValueError, match="parameter strategy of node contour_controller: "
                       "'mpc' is not one of pid, ccc, ff_ccc, ff_ccc_ilc"):
        ContourControllerNode(context=ros_context,
                              parameter_overrides=[Parameter('strategy', value='mpc')])
