"""Write a batch run (core.batch.simulate) as the bag the node graph records, without ROS.

Same layout (rosbag2 Jazzy MCAP directory, core.bag_writer.BagWriter), same topics, types
and offered QoS as the graph's recorder (core.recorded_topics), messages encoded to CDR by
core.message_codec from their ros2msg schemas:

  /ompr/task_reference, /ompr/joint_reference, /ompr/path     (once, at the start)
  /joint_states, /ompr/tool_pose, /ompr/tool_twist            (states 0..K)
  /ompr/servo_command, /ompr/contour_error                    (commands 0..K-1)
  /ompr/run_description                                       (mode 'batch')
  /ompr/markers, /ompr/velocity_error                         (at the viewer rate,
                                                               core.markers)

Stamps are sim time k*T as in the graph; log (receive) times are the wall time at the
start of writing plus the sim time, so the bag plays back at the simulated speed. Not
written: /clock, /diagnostics and /ompr/fault (a batch run has no middleware clock, no
drive diagnostics and stops on an exception instead of a fault). bag_tool report /
compare / plot / export read these bags like the graph's.
"""

import os
import time

import numpy as np

from ompr_kinematics.core.frames import quaternion_from_matrix
from ompr_kinematics.core.samples import path_parameters_yaml

from .bag_writer import BagWriter
from .marker_cdr import encode_marker_array
from .markers import MARKER_TOPIC, VELOCITY_ERROR_TOPIC, MarkerOptions, RobotScene
from .recorded_topics import GRAPH_TOPICS_BY_NAME

NS = 1_000_000_000
_TASK_VECTORS = ('position', 'velocity', 'acceleration', 'tangent', 'normal', 'binormal',
                 'surface_normal')


def _stamp(ns):
    return {'sec': int(ns // NS), 'nanosec': int(ns % NS)}


def _header(ns, frame_id=''):
    return {'stamp': _stamp(ns), 'frame_id': frame_id}


def _flat(values):
    return np.ascontiguousarray(values, dtype=np.float64).reshape(-1).tolist()


def task_reference(task, stamp_ns, frame_id='world'):
    """ompr_msgs/TaskReference fields of a TaskSamples (as ompr_kinematics.ros.conversions)."""
    n = task.sample_count
    msg = {'header': _header(stamp_ns, frame_id), 'path_name': str(task.path_name or ''),
           'path_parameters_yaml': path_parameters_yaml(task.path_parameters),
           'sample_count': n, 'sample_period': float(task.sample_period),
           'duration': task.duration,
           'time': _flat(task.time), 'curvature_radius': _flat(task.curvature_radius)}
    for name in _TASK_VECTORS:
        msg[name] = _flat(getattr(task, name))
    return msg


def joint_reference(joints, stamp_ns, frame_id='world'):
    """ompr_msgs/JointReference fields of a JointSamples."""
    from ompr_kinematics.core.robot_model import AXIS_NAMES
    n = joints.sample_count
    msg = {'header': _header(stamp_ns, frame_id), 'joint_names': list(AXIS_NAMES),
           'sample_count': n,
           'sample_period': float(joints.time[1] - joints.time[0]) if n > 1 else 0.0,
           'time': _flat(joints.time), 'position': _flat(joints.position),
           'velocity': _flat(joints.velocity), 'acceleration': _flat(joints.acceleration),
           'platform_position': _flat(joints.platform_position),
           'up_length': _flat(joints.up_length),
           'jacobian_condition': _flat(joints.jacobian_condition)}
    msg['task'] = task_reference(joints.task, stamp_ns, frame_id) if joints.task is not None \
        else task_reference_empty(stamp_ns, frame_id)
    return msg


def task_reference_empty(stamp_ns, frame_id):
    msg = {'header': _header(stamp_ns, frame_id), 'path_name': '', 'path_parameters_yaml': '',
           'sample_count': 0, 'sample_period': 0.0, 'duration': 0.0, 'time': [],
           'curvature_radius': []}
    msg.update({name: [] for name in _TASK_VECTORS})
    return msg


def quaternions(rotations):
    """Unit quaternions (N, 4) x, y, z, w (w >= 0) of rotation matrices (N, 3, 3)
    (core.frames.quaternion_from_matrix, as the plant node); NaN rows -> 0 0 0 1."""
    r = np.asarray(rotations, dtype=float).reshape(-1, 3, 3)
    q = np.zeros((r.shape[0], 4))
    q[:, 3] = 1.0
    for i, m in enumerate(r):
        if np.all(np.isfinite(m)):
            q[i] = quaternion_from_matrix(m)
    return q


def path_message(task, stamp_ns, frame_id='world'):
    """nav_msgs/Path: one pose per sample, oriented by the Frenet frame [t n b]."""
    frames = np.stack([task.tangent, task.normal, task.binormal], axis=-1)
    quats = quaternions(frames).tolist()
    poses = []
    for k, ((x, y, z), (qx, qy, qz, qw)) in enumerate(zip(task.position.tolist(), quats)):
        ns = stamp_ns + int(round(float(task.time[k]) * 1e9))
        poses.append({'header': _header(ns, frame_id),
                      'pose': {'position': {'x': x, 'y': y, 'z': z},
                               'orientation': {'x': qx, 'y': qy, 'z': qz, 'w': qw}}})
    return {'header': _header(stamp_ns, frame_id), 'poses': poses}


DEFAULT_MARKERS = MarkerOptions()      # the marker_publisher node's defaults


def write_bag(data, extras, bag_dir, *, run_id=None, parameters_yaml='', versions_yaml='',
              robot_yaml=None, gains_yaml=None, start_wall_ns=None, chunk_size=None,
              markers=DEFAULT_MARKERS):
    """Write the run (RunData + simulate's extras) as a graph-format bag in `bag_dir`
    (created; refused when it exists and is not empty). Returns the BagMetadata.
    `markers`: the viewer scene's options (core.markers; what the marker_publisher node
    draws in a graph run), None for a bag without /ompr/markers and /ompr/velocity_error."""
    from ompr_kinematics.core.robot import OmprRobot
    from ompr_kinematics.core.robot_model import AXIS_NAMES
    start = time.time_ns() if start_wall_ns is None else int(start_wall_ns)
    period_ns = int(extras['period_ns'])
    run = data.run
    bag_dir = os.path.abspath(bag_dir)
    run_id = run_id or os.path.basename(bag_dir)
    custom = {'run_id': run_id, 'strategy': run['strategy'], 'path': run['path'],
              'mode': 'batch', 'seed': str(run['seed']),
              'control_rate': repr(float(run['control_rate'])),
              'robot_file': run.get('robot_file') or '', 'gains_file': run.get('gains_file') or '',
              'recorder': 'ompr_experiments batch'}
    kwargs = {'custom_data': custom}
    if chunk_size:
        kwargs['chunk_size'] = chunk_size
    robot_yaml = _read(run.get('robot_file')) if robot_yaml is None else robot_yaml
    gains_yaml = _read(run.get('gains_file')) if gains_yaml is None else gains_yaml

    with BagWriter(bag_dir, **kwargs) as bag:
        def write(topic, message, log_time):
            info = GRAPH_TOPICS_BY_NAME[topic]
            bag.write_message(topic, info.type, message, log_time, log_time,
                              [info.offered_profile()])

        scene = None
        if markers is not None:
            scene = RobotScene(OmprRobot(extras['model']), markers, data.task)
            info = GRAPH_TOPICS_BY_NAME[MARKER_TOPIC]
            bag.add_topic(MARKER_TOPIC, info.type, [info.offered_profile()])

        # header stamps on the simulated clock: 0 for what exists before the run (bags.md)
        bag.write_run_description(
            {'header': _header(0), 'run_id': run_id, 'strategy': run['strategy'],
             'path': run['path'], 'mode': 'batch', 'seed': int(run['seed']),
             'control_rate': float(run['control_rate']),
             'robot_file': run.get('robot_file') or '', 'robot_yaml': robot_yaml,
             'gains_yaml': gains_yaml, 'parameters_yaml': parameters_yaml,
             'versions_yaml': versions_yaml}, log_time=start,
            offered_qos_profiles=[GRAPH_TOPICS_BY_NAME['/ompr/run_description']
                                  .offered_profile()])
        write('/ompr/task_reference', task_reference(data.task, 0), start)
        write('/ompr/path', path_message(data.task, 0), start)
        write('/ompr/joint_reference', joint_reference(data.joints, 0), start)

        names = list(AXIS_NAMES)
        quats = quaternions(extras['tool_rotation'])
        steps = data.position.shape[0] - 1
        for k in range(steps + 1):
            stamp = k * period_ns
            log = start + stamp
            header = _header(stamp)
            write('/joint_states', {'header': header, 'name': names,
                                    'position': data.position[k].tolist(),
                                    'velocity': data.velocity[k].tolist(),
                                    'effort': data.effort[k].tolist()}, log)
            if scene is not None and scene.due(stamp):
                draw_scene(scene, bag, write, data, k, stamp, log, steps)
            world = _header(stamp, 'world')
            write('/ompr/tool_pose', tool_pose(world, data.tool_position[k], quats[k]), log)
            write('/ompr/tool_twist', tool_twist(world, data.tool_velocity[k],
                                                 extras['tool_angular_velocity'][k]), log)
            if k == steps:
                break
            write('/ompr/servo_command', servo_command(data, k, header), log)
            write('/ompr/contour_error', contour_error(data, extras, k, world), log)
    return bag.close()


def tool_pose(header, position, quaternion):
    """geometry_msgs/PoseStamped fields: the tool point (m) and orientation (x, y, z, w)."""
    p, q = position, quaternion
    return {'header': header, 'pose': {
        'position': {'x': float(p[0]), 'y': float(p[1]), 'z': float(p[2])},
        'orientation': {'x': float(q[0]), 'y': float(q[1]), 'z': float(q[2]),
                        'w': float(q[3])}}}


def tool_twist(header, velocity, angular_velocity):
    """geometry_msgs/TwistStamped fields: the tool velocity (m/s) and angular velocity
    (rad/s), world frame."""
    v, w = velocity, angular_velocity
    return {'header': header, 'twist': {
        'linear': {'x': float(v[0]), 'y': float(v[1]), 'z': float(v[2])},
        'angular': {'x': float(w[0]), 'y': float(w[1]), 'z': float(w[2])}}}


def servo_command(data, k, header):
    """ompr_msgs/ServoCommand fields of step k of the run (RunData `data`)."""
    return {'header': header, 'step_index': k, 'mode': 0,
            'position_reference': data.position_reference[k].tolist(),
            'compensation': data.compensation[k].tolist(),
            'velocity_feedforward': data.velocity_feedforward[k].tolist(),
            'torque_feedforward': data.torque_feedforward[k].tolist() or [0.0] * 5}


def contour_error(data, extras, k, header):
    """ompr_msgs/ContourError fields of step k (RunData `data`, simulate's `extras`)."""
    return {'header': header, 'step_index': k, 'estimator': extras['estimator'],
            'error_frenet': extras['error_frenet'][k].tolist(),
            'error_world': data.error_world[k].tolist(),
            'magnitude': float(data.error_magnitude[k]),
            'tracking_error_world': extras['tracking_error_world'][k].tolist(),
            'leg_tracking_error': extras['leg_tracking_error'][k].tolist(),
            'compensation_world': extras['compensation_world'][k].tolist(),
            'curvature_radius': float(extras['curvature_radius'][k])}


def draw_scene(scene, bag, write, data, k, stamp, log, steps):
    """/ompr/markers and /ompr/velocity_error of state k (its contour error: step k's,
    none for the final state), at the state's log time."""
    error = (data.error_world[k], float(data.error_magnitude[k])) if k < steps else (None,
                                                                                      None)
    bag.write(MARKER_TOPIC, encode_marker_array(scene.draw(stamp, data.position[k], *error)),
              log)
    velocity_error = scene.velocity_error(stamp, data.position[k], data.velocity[k])
    if velocity_error is not None:
        write(VELOCITY_ERROR_TOPIC, {'header': _header(stamp, 'world'), 'vector': {
            'x': float(velocity_error[0]), 'y': float(velocity_error[1]),
            'z': float(velocity_error[2])}}, log)


def _read(filename):
    if not filename:
        return ''
    try:
        with open(filename, encoding='utf-8') as stream:
            return stream.read()
    except OSError:
        return ''
