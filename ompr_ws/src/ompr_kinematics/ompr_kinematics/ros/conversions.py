"""ompr_msgs <-> core data (TaskSamples, JointSamples). The only module outside nodes/ that
imports message packages, and the one converter of each message type: the planner
publishes, the solver, controller, viewer and bag readers read, through these functions.
Arrays travel flat and sample-major ([3 k + j] is component j of sample k; see
ompr_msgs/msg/*.msg); the copies go through array.array / numpy buffers, with no
per-sample Python loop.

TaskReference: duration = time[-1] - time[0] (TaskSamples.duration), path_parameters_yaml
the sorted-key YAML of core.samples.path_parameters_yaml (as batch bags write it).

API (stable):
    task_samples_to_msg(task, stamp=None, frame_id='world') -> ompr_msgs/TaskReference
    msg_to_task_samples(msg) -> TaskSamples          (ValueError on inconsistent lengths)
    joint_samples_to_msg(joints, stamp=None, frame_id='world') -> ompr_msgs/JointReference
    msg_to_joint_samples(msg) -> JointSamples        (task from msg.task)
    path_parameters_to_yaml(params) -> str, yaml_to_path_parameters(text) -> dict
"""

import array
import math

import numpy as np
import yaml

from ompr_msgs.msg import JointReference, TaskReference

from ompr_kinematics.core.samples import AXIS_NAMES, JointSamples, TaskSamples, path_parameters_yaml

__all__ = ['task_samples_to_msg', 'msg_to_task_samples', 'joint_samples_to_msg',
           'msg_to_joint_samples', 'path_parameters_to_yaml', 'yaml_to_path_parameters']

_TASK_VECTORS = ('position', 'velocity', 'acceleration', 'tangent', 'normal', 'binormal',
                 'surface_normal')


def _flat(values):
    """A float64 array.array of the values (sample-major), via one buffer copy."""
    out = array.array('d')
    out.frombytes(np.ascontiguousarray(values, dtype=np.float64).tobytes())
    return out


def _read(seq, name, shape):
    values = np.frombuffer(seq, dtype=np.float64) if isinstance(seq, array.array) \
        else np.asarray(seq, dtype=np.float64)
    expected = int(np.prod(shape))
    if values.size != expected:
        raise ValueError('%s has %d values, expected %d for shape %s'
                         % (name, values.size, expected, shape))
    return values.reshape(shape).copy()


path_parameters_to_yaml = path_parameters_yaml


def yaml_to_path_parameters(text) -> dict:
    """The path_parameters dict of a TaskReference's path_parameters_yaml ({} for '');
    ValueError when the YAML is not a mapping."""
    if not text or not text.strip():
        return {}
    data = yaml.safe_load(text)
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ValueError('path_parameters_yaml must hold a mapping, got %s'
                         % type(data).__name__)
    return data


def _header(msg, stamp, frame_id):
    if stamp is not None:
        msg.header.stamp = stamp
    msg.header.frame_id = frame_id


def task_samples_to_msg(task: TaskSamples, stamp=None, frame_id='world') -> TaskReference:
    """ompr_msgs/TaskReference of a TaskSamples.

    Parameters
    ----------
    task : TaskSamples
        The reference (world frame, SI units).
    stamp : builtin_interfaces/Time, optional
        header.stamp (default zero: sim time, the reference exists before the run).
    frame_id : str
        header.frame_id.

    Returns
    -------
    TaskReference
        With duration = time[-1] - time[0] s and the path parameters as sorted YAML.
    """
    msg = TaskReference()
    _header(msg, stamp, frame_id)
    n = task.sample_count
    msg.path_name = str(task.path_name or '')
    msg.path_parameters_yaml = path_parameters_to_yaml(task.path_parameters)
    msg.sample_count = n
    msg.sample_period = float(task.sample_period)
    msg.duration = task.duration
    msg.time = _flat(task.time)
    for name in _TASK_VECTORS:
        setattr(msg, name, _flat(getattr(task, name)))
    msg.curvature_radius = _flat(task.curvature_radius)
    return msg


def msg_to_task_samples(msg: TaskReference) -> TaskSamples:
    """TaskSamples of a TaskReference (copies of its arrays). Raises ValueError when an
    array's length does not match sample_count or sample_period the time stamps."""
    n = int(msg.sample_count)
    fields = {'time': _read(msg.time, 'time', (n,)),
              'curvature_radius': _read(msg.curvature_radius, 'curvature_radius', (n,))}
    for name in _TASK_VECTORS:
        fields[name] = _read(getattr(msg, name), name, (n, 3))
    if n > 1 and not math.isclose(float(msg.sample_period),
                                  float(fields['time'][1] - fields['time'][0]),
                                  rel_tol=1e-6, abs_tol=1e-12):
        raise ValueError('sample_period %r does not match the time stamps (%r)'
                         % (msg.sample_period, fields['time'][1] - fields['time'][0]))
    return TaskSamples(path_name=msg.path_name,
                       path_parameters=yaml_to_path_parameters(msg.path_parameters_yaml),
                       **fields)


def joint_samples_to_msg(joints: JointSamples, stamp=None, frame_id='world') -> JointReference:
    msg = JointReference()
    _header(msg, stamp, frame_id)
    n = joints.sample_count
    msg.joint_names = list(AXIS_NAMES)
    msg.sample_count = n
    msg.sample_period = float(joints.time[1] - joints.time[0]) if n > 1 else 0.0
    msg.time = _flat(joints.time)
    msg.position = _flat(joints.position)
    msg.velocity = _flat(joints.velocity)
    msg.acceleration = _flat(joints.acceleration)
    msg.platform_position = _flat(joints.platform_position)
    msg.up_length = _flat(joints.up_length)
    msg.jacobian_condition = _flat(joints.jacobian_condition)
    if joints.task is not None:
        msg.task = task_samples_to_msg(joints.task, stamp, frame_id)
    return msg


def msg_to_joint_samples(msg: JointReference) -> JointSamples:
    names = tuple(msg.joint_names)
    if names != AXIS_NAMES:
        raise ValueError('joint_names %s differ from %s' % (list(names), list(AXIS_NAMES)))
    n = int(msg.sample_count)
    task = msg_to_task_samples(msg.task) if msg.task.sample_count else None
    return JointSamples(time=_read(msg.time, 'time', (n,)),
                        position=_read(msg.position, 'position', (n, 5)),
                        velocity=_read(msg.velocity, 'velocity', (n, 5)),
                        acceleration=_read(msg.acceleration, 'acceleration', (n, 5)),
                        platform_position=_read(msg.platform_position, 'platform_position',
                                                (n, 3)),
                        up_length=_read(msg.up_length, 'up_length', (n,)),
                        jacobian_condition=_read(msg.jacobian_condition, 'jacobian_condition',
                                                 (n,)),
                        task=task)
