"""Message <-> core conversions (no DDS involved)."""

import array
import math

import numpy as np
import pytest

from ompr_kinematics.ros.conversions import (joint_samples_to_msg, msg_to_joint_samples,
                                         msg_to_task_samples, path_parameters_to_yaml,
                                         task_samples_to_msg, yaml_to_path_parameters)
from ompr_kinematics.core.robot import OmprRobot
from ompr_kinematics.core.robot_model import AXIS_NAMES
from ompr_kinematics.core.samples import TaskSamples


def arc_task(n=501):
    t = np.arange(n) * 0.02
    om = 2 * math.pi / 20
    th = om * t + 1.5 * math.pi
    c, s, z = np.cos(th), np.sin(th), np.zeros(n)
    pos = np.column_stack([0.2 * c, 0.2 * s, z + 1.097])
    vel = np.column_stack([-0.2 * om * s, 0.2 * om * c, z])
    acc = np.column_stack([-0.2 * om ** 2 * c, -0.2 * om ** 2 * s, z])
    tangent = vel / np.linalg.norm(vel, axis=1)[:, None]
    normal = -np.column_stack([c, s, z])
    binormal = np.cross(tangent, normal)
    w = np.tile([0.0, 0.0, 1.0], (n, 1))
    return TaskSamples(t, pos, vel, acc, tangent, normal, binormal, np.full(n, 0.2), w, 'arc',
                       {'radius': np.float64(0.2), 'centre': np.array([0.0, 0.0]),
                        'surface': {'type': 'flat', 'z0': 1.097}, 'turns': 1})


def test_task_round_trip():
    task = arc_task()
    task.curvature_radius[:3] = np.inf
    msg = task_samples_to_msg(task)
    assert msg.header.frame_id == 'world'
    assert msg.sample_count == task.sample_count
    assert msg.sample_period == pytest.approx(0.02)
    assert msg.duration == pytest.approx(10.0)
    assert isinstance(msg.position, array.array) and len(msg.position) == 3 * 501
    assert msg.position[3 * 7 + 1] == task.position[7, 1]          # sample-major layout
    back = msg_to_task_samples(msg)
    for name in ('time', 'position', 'velocity', 'acceleration', 'tangent', 'normal',
                 'binormal', 'curvature_radius', 'surface_normal'):
        np.testing.assert_array_equal(getattr(back, name), getattr(task, name))
    assert back.path_name == 'arc'
    assert back.path_parameters == {'radius': 0.2, 'centre': [0.0, 0.0],
                                    'surface': {'type': 'flat', 'z0': 1.097}, 'turns': 1}
    back.position[0, 0] = 99.0                    # a copy, not a view of the message buffer
    assert msg.position[0] != 99.0


@pytest.mark.parametrize('start', [0.0, 3.25])
def test_task_round_trip_duration_and_start(start):
    """samples -> msg -> samples is exact; duration is time[-1] - time[0], also when the
    reference does not start at t = 0 (the planner's, which does, gives time[-1])."""
    task = arc_task(26)
    task.time = task.time + start
    msg = task_samples_to_msg(task)
    assert msg.time[0] == start and msg.time[-1] == pytest.approx(start + 0.5, abs=1e-12)
    assert msg.duration == pytest.approx(0.5, abs=1e-12)            # not time[-1]
    back = msg_to_task_samples(task_samples_to_msg(msg_to_task_samples(msg)))
    for name in ('time', 'position', 'velocity', 'acceleration', 'tangent', 'normal',
                 'binormal', 'curvature_radius', 'surface_normal'):
        np.testing.assert_array_equal(getattr(back, name), getattr(task, name))
    assert back.duration == msg.duration and back.sample_period == msg.sample_period
    assert (back.path_name, back.path_parameters) == ('arc', yaml_to_path_parameters(
        path_parameters_to_yaml(task.path_parameters)))


def test_path_parameters_yaml_is_sorted():
    """One text for one set of parameters, whatever order the dict was built in."""
    forward = {'type': 'arc', 'geometry': {'radius': 0.2, 'center_x': 0.0}, 'duration': 20.0}
    backward = {'duration': 20.0, 'geometry': {'center_x': 0.0, 'radius': 0.2}, 'type': 'arc'}
    text = path_parameters_to_yaml(forward)
    assert text == path_parameters_to_yaml(backward)
    assert text.splitlines()[0] == 'duration: 20.0'
    assert yaml_to_path_parameters(text) == forward


def test_joint_round_trip():
    task = arc_task()
    joints = OmprRobot().inverse_solution(task)
    msg = joint_samples_to_msg(joints)
    assert list(msg.joint_names) == list(AXIS_NAMES)
    assert len(msg.position) == 5 * 501 and msg.position[5 * 3 + 4] == joints.position[3, 4]
    back = msg_to_joint_samples(msg)
    for name in ('time', 'position', 'velocity', 'acceleration', 'platform_position',
                 'up_length', 'jacobian_condition'):
        np.testing.assert_array_equal(getattr(back, name), getattr(joints, name))
    np.testing.assert_array_equal(back.task.position, task.position)


def test_inconsistent_message_is_rejected():
    msg = task_samples_to_msg(arc_task(11))
    msg.sample_count = 12
    with pytest.raises(ValueError, match='time has 11 values, expected 12'):
        msg_to_task_samples(msg)
    msg = task_samples_to_msg(arc_task(11))
    msg.sample_period = 0.5
    with pytest.raises(ValueError, match='sample_period'):
        msg_to_task_samples(msg)
    jmsg = joint_samples_to_msg(OmprRobot().inverse_solution(arc_task(11)))
    jmsg.joint_names = ['a', 'b', 'c', 'd', 'e']
    with pytest.raises(ValueError, match='joint_names'):
        msg_to_joint_samples(jmsg)


def test_path_parameters_yaml():
    assert path_parameters_to_yaml({}) == '' and yaml_to_path_parameters('') == {}
    text = path_parameters_to_yaml({'a': np.int64(3), 'b': (1.5, 2.5)})
    assert yaml_to_path_parameters(text) == {'a': 3, 'b': [1.5, 2.5]}
    with pytest.raises(ValueError, match='mapping'):
        yaml_to_path_parameters('- 1\n- 2\n')
