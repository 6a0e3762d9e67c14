"""trajectory_planner node: latched TaskReference and Path per preset, parameter errors."""

import math
import os
import signal
import subprocess

import numpy as np
import pytest
import yaml
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSDurabilityPolicy, QoSReliabilityPolicy

from nav_msgs.msg import Path as PathMsg
from ompr_msgs.msg import TaskReference
from support import installed_executable, kill_if_running, read_until

from ompr_contour_ctrl.conversions import path_positions
from ompr_contour_ctrl.core.frenet import archimedean_length
from ompr_contour_ctrl.core.trajectories import PathParameterError, path_from_parameters
from ompr_contour_ctrl.nodes.trajectory_planner import TrajectoryPlanner
from ompr_kinematics.ros.conversions import msg_to_task_samples
from ompr_kinematics.ros.qos import LATCHED

SPIRAL_LENGTH = float(archimedean_length(0.04 / math.pi, 5 * math.pi))


def _parameters(**values):
    return [Parameter(name, value=value) for name, value in values.items()]


def _receive(context, spin_until, overrides, timeout=30.0):
    """Start a planner, then (late) a listener; return planner, TaskReference, Path."""
    planner = TrajectoryPlanner(context=context, parameter_overrides=overrides)
    listener = Node('planner_listener', context=context)
    got = {}
    listener.create_subscription(TaskReference, '/ompr/task_reference',
                                 lambda m: got.setdefault('reference', m), LATCHED)
    listener.create_subscription(PathMsg, '/ompr/path',
                                 lambda m: got.setdefault('path', m), LATCHED)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(planner)
    executor.add_node(listener)
    try:
        assert spin_until(executor, lambda: len(got) == 2, timeout), 'no latched messages'
        publishers = planner.get_publishers_info_by_topic('/ompr/task_reference')
    finally:
        executor.shutdown()
        listener.destroy_node()
        planner.destroy_node()
    return planner, got['reference'], got['path'], publishers


def _length(points):
    return float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))


@pytest.mark.parametrize('preset, duration, count, length', [
    ('line', 20.0, 1001, 0.7),
    ('arc', 20.0, 1001, 2 * math.pi * 0.2),
    ('spiral', 40.0, 1001, SPIRAL_LENGTH),
])
def test_paper_presets(ros_context, spin_until, preset, duration, count, length):
    _, ref, path, publishers = _receive(ros_context, spin_until, _parameters(path=preset))
    assert ref.header.frame_id == 'world' and path.header.frame_id == 'world'
    assert ref.path_name == preset
    assert ref.sample_count == count and len(ref.time) == count
    assert ref.duration == pytest.approx(duration, abs=1e-12)
    assert ref.time[-1] == pytest.approx(duration, abs=1e-12)
    assert len(ref.position) == 3 * count and len(ref.curvature_radius) == count
    samples = msg_to_task_samples(ref)
    assert _length(samples.position) == pytest.approx(length, rel=2e-5)
    parameters = yaml.safe_load(ref.path_parameters_yaml)
    assert parameters['length'] == pytest.approx(length, rel=1e-12)
    # the exact path can be rebuilt from the message alone
    rebuilt = path_from_parameters(ref.path_name, parameters)
    assert np.max(rebuilt.nearest(samples.position).distance) < 1e-12
    # the Path has the same poses
    assert len(path.poses) == count
    np.testing.assert_array_equal(path_positions(path), samples.position)
    assert all(p.header.frame_id == 'world' for p in path.poses[:5])
    # latched QoS
    assert len(publishers) == 1
    qos = publishers[0].qos_profile
    assert qos.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL
    assert qos.reliability == QoSReliabilityPolicy.RELIABLE
    assert LATCHED.depth == 1          # (the depth is not part of the discovery data)


@pytest.mark.parametrize('preset', ['raster', 'concentric', 'archimedean'])
def test_tool_path_presets(ros_context, spin_until, preset):
    planner, ref, path, _ = _receive(ros_context, spin_until,
                                     _parameters(path=preset, pitch=0.05))
    plan = planner.plan
    samples = msg_to_task_samples(ref)
    assert ref.sample_count == samples.sample_count == len(path.poses)
    # default duration: length at 35 mm/s rounded up to whole 20 ms samples
    expected = math.ceil(plan.path.length / 0.035 / 0.02 - 1e-9) * 0.02
    assert ref.duration == pytest.approx(expected, abs=1e-9)
    assert ref.sample_count == round(expected / 0.02) + 1
    assert _length(samples.position) == pytest.approx(plan.path.length, rel=1e-4)
    assert planner.get_parameter('duration').value == pytest.approx(expected)
    assert planner.get_parameter('pitch').value == 0.05
    np.testing.assert_array_equal(path_positions(path), samples.position)


def test_overrides_and_smooth_time_scaling(ros_context, spin_until):
    planner, ref, _, _ = _receive(ros_context, spin_until, _parameters(
        path='arc', duration=10.0, sample_period=0.01, time_scaling='smooth', ramp_time=1.0,
        **{'arc.radius': 0.1}))
    samples = msg_to_task_samples(ref)
    assert ref.sample_count == 1001 and ref.duration == pytest.approx(10.0)
    np.testing.assert_allclose(samples.curvature_radius, 0.1, rtol=1e-12)
    assert np.linalg.norm(samples.velocity[0]) == 0.0
    assert _length(samples.position) == pytest.approx(2 * math.pi * 0.1, rel=2e-5)
    params = yaml.safe_load(ref.path_parameters_yaml)
    assert params['time_scaling'] == 'smooth' and params['ramp_time'] == 1.0
    descriptor = planner.describe_parameter('arc.radius')
    assert descriptor.read_only and 'Radius' in descriptor.description
    assert descriptor.floating_point_range[0].from_value > 0.0


def test_csv_path(ros_context, spin_until, tmp_path):
    file = tmp_path / 'square.csv'
    file.write_text('x,y\n0,0\n0.1,0\n0.1,0.1\n0,0.1\n0,0\n')
    _, ref, _, _ = _receive(ros_context, spin_until, _parameters(
        path='csv:%s' % file, duration=10.0))
    assert ref.path_name == 'csv' and ref.sample_count == 501
    params = yaml.safe_load(ref.path_parameters_yaml)
    assert params['geometry']['waypoints'][2] == [0.1, 0.1]


def _csv(tmp_path, text):
    file = tmp_path / 'bad.csv'
    file.write_text(text)
    return 'csv:%s' % file


@pytest.mark.parametrize('values, parameter', [
    ({'path': 'helix'}, 'path'),
    ({'path': 'line', 'duration': -20.0}, 'duration'),
    ({'path': 'line', 'duration': 0.0}, 'duration'),
    ({'path': 'line', 'duration': 20}, 'duration'),                 # an integer
    ({'path': 'raster', 'mirror_diameter': 0.4, 'pitch': 0.5}, 'pitch'),
    ({'path': 'concentric', 'mirror_diameter': 0.1, 'pitch': 0.2}, 'pitch'),
    ({'path': 'arc', 'arc.radius': -0.2}, 'arc.radius'),
    ({'path': 'spiral', 'time_scaling': 'sudden'}, 'time_scaling'),
    ({'path': 'spiral', 'time_scaling': 'smooth', 'ramp_time': 25.0}, 'ramp_time'),
    ({'path': 'line', 'surface.type': 'torus'}, 'surface.type'),
    ({'path': 'csv:/nonexistent/path.csv'}, 'path'),
    ({'path': 'arc', 'sweep': 1.0}, 'sweep'),                      # needs arc.sweep
    ({'path': 'line', 'arc.radius': 0.1}, 'arc.radius'),            # another type's
])
def test_bad_parameters_raise_naming_the_parameter(ros_context, values, parameter):
    with pytest.raises(PathParameterError) as error:
        TrajectoryPlanner(context=ros_context, parameter_overrides=_parameters(**values))
    assert error.value.parameter == parameter
    assert "'%s'" % parameter in str(error.value)


@pytest.mark.parametrize('text', ['0,0\n0.1,0.1\n0.2,0\n', '0,0\n0.1,nan\n0.2,0\n0.3,0.1\n'])
def test_bad_csv_files(ros_context, tmp_path, text):
    with pytest.raises(PathParameterError) as error:
        TrajectoryPlanner(context=ros_context,
                          parameter_overrides=_parameters(path=_csv(tmp_path, text)))
    assert error.value.parameter == 'path'


# -- the executable ---------------------------------------------------------------------

def _start(*ros_args):
    executable = installed_executable('ompr_contour_ctrl', 'trajectory_planner')
    return subprocess.Popen([str(executable), '--ros-args', *ros_args],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=dict(os.environ))


@pytest.mark.parametrize('args, parameter', [
    (['-p', 'path:=helix'], 'path'),
    (['-p', 'path:=line', '-p', 'duration:=-1.0'], 'duration'),
    (['-p', 'path:=raster', '-p', 'pitch:=0.5'], 'pitch'),
    (['-p', 'path:=csv:/nonexistent/waypoints.csv'], 'path'),
])
def test_executable_exits_non_zero_naming_the_parameter(args, parameter):
    process = _start(*args)
    try:
        output, _ = process.communicate(timeout=60)
    finally:
        kill_if_running(process)
    assert process.returncode == 2
    assert "trajectory_planner: error: parameter '%s'" % parameter in output
    assert 'Traceback' not in output


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_executable_stops_cleanly(signum):
    process = _start('-p', 'path:=arc')
    try:
        output = read_until(process, 'published arc', timeout=60)
        assert 'published arc' in output
        process.send_signal(signum)
        rest, _ = process.communicate(timeout=30)
    finally:
        kill_if_running(process)
    assert process.returncode == (0 if signum == signal.SIGINT else 143)
    assert 'Traceback' not in output + rest


def test_path_orientations_are_the_frenet_frames():
    from ompr_contour_ctrl.conversions import frame_quaternions
    from ompr_contour_ctrl.core.trajectories import plan_trajectory
    for name in ('spiral', 'lissajous'):
        s = plan_trajectory(name).samples
        q = frame_quaternions(s.tangent, s.normal, s.binormal)
        x, y, z, w = q.T
        # rotation matrix of the quaternion, columns compared with t, n, b
        r = np.stack([
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w)], 1),
            np.stack([2 * (x * y - z * w), 1 - 2 * (x * x + z * z), 2 * (y * z + x * w)], 1),
            np.stack([2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y)], 1)],
            axis=1)
        np.testing.assert_allclose(r[:, 0], s.tangent, atol=1e-12)
        np.testing.assert_allclose(r[:, 1], s.normal, atol=1e-12)
        np.testing.assert_allclose(r[:, 2], s.binormal, atol=1e-12)
