"""The serial_inverse_solver node in-process: reference in, joint reference (or fault) out."""

import math
import pathlib

import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from ompr_kinematics.ros.conversions import (msg_to_joint_samples, msg_to_task_samples,
                                         task_samples_to_msg)
from ompr_kinematics.core.robot import OmprRobot
from ompr_kinematics.core.robot_model import load_robot
from ompr_kinematics.core.samples import TaskSamples
from ompr_kinematics.nodes.serial_inverse_solver import (FAULT_TOPIC, JOINT_TOPIC, TASK_TOPIC,
                                                         SerialInverseSolver)
from ompr_kinematics.ros.qos import FAULT_QOS, LATCHED
from ompr_msgs.msg import Fault, JointReference, TaskReference

ROBOT_FILE = str(pathlib.Path(__file__).resolve().parents[2] / 'ompr_ws' / 'src' /
                 'ompr_kinematics' / 'config' / 'ompr_robot.yaml')


def line_task(x_end=0.35, n=201, duration=20.0):
    """The paper's line along X at Y = 0, Z = 1097 mm, from X = -0.35 m to x_end."""
    t = np.linspace(0.0, duration, n)
    speed = (x_end + 0.35) / duration
    z = np.zeros(n)
    pos = np.column_stack([-0.35 + speed * t, z, z + 1.097])
    vel = np.column_stack([z + speed, z, z])
    acc = np.zeros((n, 3))
    tangent = np.tile([1.0, 0.0, 0.0], (n, 1))
    normal = np.tile([0.0, 1.0, 0.0], (n, 1))
    w = np.tile([0.0, 0.0, 1.0], (n, 1))
    return TaskSamples(t, pos, vel, acc, tangent, normal, np.cross(tangent, normal),
                       np.full(n, math.inf), w, 'line',
                       {'start': [-0.35, 0.0, 1.097], 'end': [x_end, 0.0, 1.097]})


class Graph:
    def __init__(self, context, **solver_kwargs):
        self.solver = SerialInverseSolver(context=context, **solver_kwargs)
        self.probe = Node('probe', context=context)
        self.joints, self.faults = [], []
        self.probe.create_subscription(JointReference, JOINT_TOPIC, self.joints.append, LATCHED)
        self.probe.create_subscription(Fault, FAULT_TOPIC, self.faults.append, FAULT_QOS)
        self.publisher = self.probe.create_publisher(TaskReference, TASK_TOPIC, LATCHED)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.solver)
        self.executor.add_node(self.probe)

    def close(self):
        self.executor.shutdown()
        self.probe.destroy_node()
        self.solver.destroy_node()


@pytest.fixture
def graph(ros_context):
    created = []

    def make(**kwargs):
        created.append(Graph(ros_context, **kwargs))
        return created[-1]

    yield make
    for g in created:
        g.close()


@pytest.mark.parametrize('method', ['closed_form', 'search'])
def test_reference_in_joint_reference_out(graph, spin_until, method):
    g = graph(parameter_overrides=[Parameter('robot_file', value=ROBOT_FILE),
                                   Parameter('method', value=method)])
    sent = task_samples_to_msg(line_task())
    g.publisher.publish(sent)
    assert spin_until(g.executor, lambda: g.joints, 30.0), 'no joint reference published'
    got = msg_to_joint_samples(g.joints[0])
    expected = OmprRobot(load_robot(ROBOT_FILE)).inverse_solution(msg_to_task_samples(sent),
                                                                  method=method)
    for name in ('time', 'position', 'velocity', 'acceleration', 'platform_position',
                 'up_length', 'jacobian_condition'):
        np.testing.assert_array_equal(getattr(got, name), getattr(expected, name))
    np.testing.assert_array_equal(got.task.position, expected.task.position)
    assert got.task.path_parameters == expected.task.path_parameters
    assert g.joints[0].header.frame_id == 'world'
    assert not g.faults
    assert g.solver.solved_count == 1


def test_unreachable_reference_gives_fault_and_no_joint_reference(graph, spin_until, capfd):
    g = graph()
    task = line_task(x_end=1.1)                    # far beyond the ups2 stroke
    g.publisher.publish(task_samples_to_msg(task))
    assert spin_until(g.executor, lambda: g.faults, 30.0), 'no fault published'
    fault = g.faults[0]
    assert fault.code == 'unreachable_reference'
    assert fault.severity == Fault.SEVERITY_STOP
    assert fault.node.endswith('serial_inverse_solver')
    try:
        OmprRobot().inverse_solution(task)
    except ValueError as error:
        expected = error
    for text in ('sample %d' % expected.sample_index, 't = %.4f s' % expected.time,
                 'ups2', 'stroke', '%.4f' % task.position[expected.sample_index, 0]):
        assert text in fault.message
    # nothing on /ompr/joint_reference: spin on against a deadline, it never comes
    assert not spin_until(g.executor, lambda: g.joints, 1.0)
    assert g.solver.rejected_count == 1 and g.solver.solved_count == 0
    assert 'sample %d' % expected.sample_index in capfd.readouterr().err
    # the node keeps serving: a reachable reference afterwards is solved
    g.publisher.publish(task_samples_to_msg(line_task()))
    assert spin_until(g.executor, lambda: g.joints, 30.0)


def test_invalid_reference_gives_fault(graph, spin_until):
    g = graph()
    msg = task_samples_to_msg(line_task(n=11))
    msg.sample_count = 12
    g.publisher.publish(msg)
    assert spin_until(g.executor, lambda: g.faults, 30.0)
    assert g.faults[0].code == 'invalid_task_reference'
    assert not g.joints


def test_bad_method_parameter(ros_context):
    with pytest.raises(ValueError, match='method'):
        SerialInverseSolver(context=ros_context,
                            parameter_overrides=[Parameter('method', value='newton')])
