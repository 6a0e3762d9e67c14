"""The checks of every field of the graph's messages (ompr_kinematics.core.message_checks):
each field of each message broken once; the refusal names the topic, the field, the value
and the limit. Messages are real ones (rclpy message classes) built from a planned path
and its inverse solution."""

import copy
import math

import numpy as np
import pytest
from sensor_msgs.msg import JointState

from ompr_contour_ctrl.core.trajectories import PATH_TYPES, build_trajectory
from ompr_kinematics.ros.conversions import joint_samples_to_msg, task_samples_to_msg
from ompr_kinematics.core.message_checks import (Bounds, MessageProblem, check_contour_error,
                                                 check_joint_reference, check_joint_state,
                                                 check_servo_command, check_task_reference)
from ompr_kinematics.core.robot import OmprRobot
from ompr_kinematics.core.robot_model import AXIS_NAMES, load_robot
from ompr_msgs.msg import ContourError, ServoCommand

MODEL = load_robot()
BOUNDS = Bounds.from_model(MODEL)
TASK = build_trajectory('line', duration=0.2, sample_period=0.02)
JOINTS = OmprRobot(MODEL).inverse_solution(TASK)
T_NS = 1_000_000
Q0 = JOINTS.position[0]


def problem(check, *args, **kwargs):
    with pytest.raises(MessageProblem) as info:
        check(*args, **kwargs)
    return info.value


def state(k=3, **fields):
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * T_NS, 10 ** 9)
    msg.name = list(AXIS_NAMES)
    msg.position, msg.velocity, msg.effort = list(Q0), [0.0] * 5, [0.0] * 5
    for name, value in fields.items():
        setattr(msg, name, value)
    return msg


def test_bounds_are_the_robot_models_limits():
    assert BOUNDS.low.tolist() == list(MODEL.limits.leg_length[:, 0]) + [
        MODEL.limits.head_psi[0], MODEL.limits.head_phi[0]]
    assert BOUNDS.high[2] == MODEL.limits.leg_length[2, 1]


def test_the_graphs_own_messages_pass():
    assert check_joint_state(state(), BOUNDS, T_NS) == (3, None)
    reordered = state(name=list(AXIS_NAMES[::-1]), position=list(Q0[::-1]))
    assert check_joint_state(reordered, BOUNDS, T_NS) == (3, [4, 3, 2, 1, 0])
    assert check_task_reference(task_samples_to_msg(TASK), PATH_TYPES) == TASK.sample_count
    assert check_joint_reference(joint_samples_to_msg(JOINTS), BOUNDS, PATH_TYPES) == \
        TASK.sample_count


@pytest.mark.parametrize('fields, field, value, limit', [
    (dict(position=[Q0[0], math.nan] + list(Q0[2:])), 'position[1] (ups2)', 'nan',
     'must be finite'),
    (dict(velocity=[0.0] * 4 + [math.inf]), 'velocity[4] (head_phi)', 'inf', 'must be finite'),
    (dict(effort=[math.nan] + [0.0] * 4), 'effort[0] (ups1)', 'nan', 'must be finite'),
    (dict(position=list(Q0[:4])), 'position', '4 values', 'must have one per name (5)'),
    (dict(velocity=[0.0] * 6), 'velocity', '6 values', 'must have one per name (5)'),
    (dict(effort=[0.0] * 2), 'effort', '2 values', 'must have none or one per name (5)'),
    (dict(name=['ups1', 'ups2', 'ups3', 'head_psi', 'elbow']), 'name', "'elbow'",
     'misses axis head_phi'),
    (dict(name=['ups1', 'ups1', 'ups2', 'ups3', 'head_psi', 'head_phi']), 'name', "'ups1'",
     'each once'),
    (dict(position=[5.0] + list(Q0[1:])), 'position[0] (ups1)', '5.0',
     'outside the stroke of ups1 [0.6, 1.05] m'),
    (dict(position=list(Q0[:3]) + [0.1, Q0[4]]), 'position[3] (head_psi)', '0.1',
     'outside the range of head_psi'),
])
def test_joint_state_fields(fields, field, value, limit):
    p = problem(check_joint_state, state(**fields), BOUNDS, T_NS)
    assert p.topic == '/joint_states' and p.field == field
    assert value in p.value and limit in p.limit
    assert str(p).startswith('/joint_states: %s = ' % field)


def test_joint_state_stamps():
    msg = state()
    msg.header.stamp.nanosec += 1
    p = problem(check_joint_state, msg, BOUNDS, T_NS)
    assert p.field == 'header.stamp' and 'multiple of the control period 1000000 ns' in p.limit
    msg.header.stamp.sec = -1
    assert problem(check_joint_state, msg, BOUNDS, T_NS).field == 'header.stamp.sec'


def command(k=7, **fields):
    msg = ServoCommand()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * T_NS, 10 ** 9)
    msg.step_index = k
    msg.position_reference[:] = Q0
    for name, value in fields.items():
        if name == 'mode':
            msg.mode = value
        else:
            getattr(msg, name)[:] = value
    return msg


@pytest.mark.parametrize('field', ['position_reference', 'compensation',
                                   'velocity_feedforward', 'torque_feedforward'])
def test_servo_command_arrays_finite(field):
    values = np.array(Q0 if field == 'position_reference' else np.zeros(5))
    values[2] = math.nan
    p = problem(check_servo_command, command(**{field: values}), BOUNDS, T_NS)
    assert (p.field, p.value, p.limit) == ('%s[2]' % field, 'nan', 'must be finite')


def test_servo_command_rules():
    assert check_servo_command(command(), BOUNDS, T_NS) == 7
    p = problem(check_servo_command, command(mode=5), BOUNDS, T_NS)
    assert (p.field, p.value) == ('mode', '5') and 'MODE_RUN (0) or MODE_HOLD (1)' in p.limit
    far = np.array(Q0)
    far[1] = 0.2
    p = problem(check_servo_command, command(position_reference=far), BOUNDS, T_NS)
    assert p.field.startswith('position_reference[1]') and 'stroke of ups2' in p.limit
    p = problem(check_servo_command, command(compensation=[0.0, 0.0, 1.0, 0.0, 0.0]), BOUNDS,
                T_NS)
    assert p.field.startswith('position_reference + compensation[2]')
    hold = command(mode=1, position_reference=np.zeros(5))      # a hold: no reference
    assert check_servo_command(hold, BOUNDS, T_NS) == 7
    wrong = command()
    wrong.step_index = 9
    p = problem(check_servo_command, wrong, BOUNDS, T_NS)
    assert p.field == 'header.stamp' and 'step_index (9)' in p.limit
    assert check_servo_command(wrong, BOUNDS, T_NS, stamp=False) == 9


def _task(**changes):
    msg = task_samples_to_msg(TASK)
    for name, value in changes.items():
        setattr(msg, name, value)
    return msg


def _flat(name, index, value, source=None):
    values = np.array(getattr(source or task_samples_to_msg(TASK), name), dtype=float)
    values[index] = value
    return values.tolist()


@pytest.mark.parametrize('changes, field, limit', [
    (dict(path_name=''), 'path_name', 'must name the path'),
    (dict(path_name='zigzag'), 'path_name', 'must be a known path'),
    (dict(path_parameters_yaml='[1, 2'), 'path_parameters_yaml', 'must be YAML'),
    (dict(path_parameters_yaml='- 1\n- 2\n'), 'path_parameters_yaml', 'must be a YAML mapping'),
    (dict(sample_count=0), 'sample_count', 'must be in [2, '),
    (dict(sample_count=12), 'time', 'must have 12 entries (sample_count)'),
    (dict(sample_period=0.0), 'sample_period', 'must be finite and > 0 s'),
    (dict(sample_period=math.nan), 'sample_period', 'must be finite and > 0 s'),
    (dict(time=_flat('time', 4, 0.085)), 'time[4]', 'must be uniform'),
    (dict(time=_flat('time', 4, 0.0)), 'time[4]', 'must increase'),
    (dict(time=_flat('time', 3, math.nan)), 'time[3]', 'must be finite'),
    (dict(duration=5.0), 'duration', 'must be time[N-1] - time[0]'),
    (dict(position=_flat('position', 5, math.inf)), 'position[5]', 'must be finite'),
    (dict(velocity=_flat('velocity', slice(0, 3), 0.0)[:-3]), 'velocity',
     'must have 3N = 33 values'),
    (dict(acceleration=_flat('acceleration', 1, math.nan)), 'acceleration[1]', 'finite'),
    (dict(tangent=_flat('tangent', 0, 2.0)), 'tangent[0:3]', 'must be a unit vector'),
    (dict(normal=_flat('normal', 4, 0.5)), 'normal[3:6]', 'must be a unit vector'),
    (dict(binormal=_flat('binormal', 8, 3.0)), 'binormal[6:9]', 'must be a unit vector'),
    (dict(surface_normal=_flat('surface_normal', 2, 0.0)), 'surface_normal[0:3]',
     'must be a unit vector'),
    (dict(curvature_radius=_flat('curvature_radius', 2, -1.0)), 'curvature_radius[2]',
     'must be > 0 m or +inf'),
    (dict(curvature_radius=_flat('curvature_radius', 2, math.nan)), 'curvature_radius[2]',
     'must be > 0 m or +inf'),
    (dict(curvature_radius=[1.0]), 'curvature_radius', 'must have N = 11 values'),
])
def test_task_reference_fields(changes, field, limit):
    p = problem(check_task_reference, _task(**changes), PATH_TYPES)
    assert p.topic == '/ompr/task_reference' and p.field == field, str(p)
    assert limit in p.limit, str(p)


def test_task_reference_frame_and_the_empty_one():
    msg = _task()
    msg.header.frame_id = 'map'
    assert problem(check_task_reference, msg).field == 'header.frame_id'
    from ompr_msgs.msg import TaskReference
    empty = TaskReference()
    empty.header.frame_id = 'world'
    empty.path_name = 'arc'
    p = problem(check_task_reference, empty)           # the solver's zero-size crash
    assert (p.field, p.value) == ('sample_count', '0')


def _joints(**changes):
    msg = joint_samples_to_msg(JOINTS)
    for name, value in changes.items():
        setattr(msg, name, value)
    return msg


def _jflat(name, index, value):
    values = np.array(getattr(joint_samples_to_msg(JOINTS), name), dtype=float)
    values[index] = value
    return values.tolist()


@pytest.mark.parametrize('changes, field, limit', [
    (dict(joint_names=list(AXIS_NAMES[::-1])), 'joint_names', 'in this order'),
    (dict(sample_count=1), 'sample_count', 'must be in [2, '),
    (dict(time=_jflat('time', 2, 1.0)), 'time[2]', 'must be uniform'),
    (dict(position=_jflat('position', 7, math.nan)), 'position[7]', 'must be finite'),
    (dict(position=_jflat('position', 5, 2.0)), 'position[5] (ups1, sample 1)', 'stroke of ups1'),
    (dict(velocity=_jflat('velocity', 3, math.inf)), 'velocity[3]', 'must be finite'),
    (dict(acceleration=_jflat('acceleration', slice(0, 5), 0.0)[:-5]), 'acceleration',
     'must have 5N = 55 values'),
    (dict(platform_position=_jflat('platform_position', 0, math.nan)),
     'platform_position[0]', 'must be finite'),
    (dict(up_length=_jflat('up_length', 1, 3.0)), 'up_length[1]', 'UP chain length'),
    (dict(jacobian_condition=_jflat('jacobian_condition', 0, 0.5)), 'jacobian_condition[0]',
     'must be in [1, 50]'),
    (dict(jacobian_condition=_jflat('jacobian_condition', 0, 1e3)), 'jacobian_condition[0]',
     'max_jacobian_condition'),
])
def test_joint_reference_fields(changes, field, limit):
    p = problem(check_joint_reference, _joints(**changes), BOUNDS)
    assert p.topic == '/ompr/joint_reference' and p.field == field, str(p)
    assert limit in p.limit, str(p)


def test_joint_reference_task_is_checked_and_shares_the_time_base():
    msg = _joints()
    msg.task.tangent = _flat('tangent', 0, 5.0)
    p = problem(check_joint_reference, msg, BOUNDS)
    assert p.topic == '/ompr/joint_reference task' and p.field == 'tangent[0:3]'
    msg = _joints()
    task = copy.deepcopy(msg.task)
    task.time = (np.asarray(task.time) + 0.5).tolist()
    msg.task = task
    p = problem(check_joint_reference, msg, BOUNDS)
    assert p.field.startswith('task.time[')


def error(**fields):
    msg = ContourError()
    msg.header.frame_id = 'world'
    msg.header.stamp.sec = 1
    msg.step_index = 1000
    msg.estimator = 'osculating_circle'
    msg.error_frenet = [0.0, 3e-6, 4e-6]
    msg.magnitude = 5e-6
    msg.curvature_radius = 0.2
    for name, value in fields.items():
        setattr(msg, name, value)
    return msg


@pytest.mark.parametrize('fields, field, limit', [
    (dict(estimator='guess'), 'estimator', 'must be one of'),
    (dict(error_world=[0.0, math.nan, 0.0]), 'error_world[1]', 'must be finite'),
    (dict(tracking_error_world=[math.inf, 0.0, 0.0]), 'tracking_error_world[0]', 'finite'),
    (dict(leg_tracking_error=[0.0, 0.0, math.nan]), 'leg_tracking_error[2]', 'finite'),
    (dict(compensation_world=[math.nan, 0.0, 0.0]), 'compensation_world[0]', 'finite'),
    (dict(magnitude=1.0), 'magnitude', 'must be |error_frenet|'),
    (dict(magnitude=math.nan), 'magnitude', 'must be |error_frenet|'),
    (dict(curvature_radius=0.0), 'curvature_radius', 'must be > 0 m or +inf'),
])
def test_contour_error_fields(fields, field, limit):
    assert check_contour_error(error(), T_NS) == 1000
    p = problem(check_contour_error, error(**fields), T_NS)
    assert p.topic == '/ompr/contour_error' and p.field == field and limit in p.limit
    wrong = error(step_index=999)
    assert problem(check_contour_error, wrong, T_NS).field == 'header.stamp'
