"""The viewer scene (core.markers, core.marker_cdr) against computations that share none of
its code: the hinge points against eq. (1) applied to the robot YAML's numbers by hand and
against the recorded leg lengths, the chain lengths against the YAML's d1, d2 and tool
length, the colour scale against its definition, the CDR bytes against the generic
encoder and against rclpy's deserializer."""

import math

import numpy as np
import pytest
import yaml

from ompr_experiments.core import marker_cdr, markers, message_codec
from ompr_kinematics.core.robot import OmprRobot
from ompr_kinematics.core.robot_model import default_robot_file
from support import error_ramp

PERIOD_NS = 1_000_000


@pytest.fixture(scope='module')
def robot_yaml():
    with open(default_robot_file(), encoding='utf-8') as stream:
        return yaml.safe_load(stream)


@pytest.fixture(scope='module')
def short_run():
    """A 0.6 s batch arc (ff_ccc): RunData, extras and the state stamps in ns."""
    from ompr_experiments.cli.batch import batch_parameters
    from ompr_experiments.core.batch import run_batch_parameters
    params = batch_parameters('arc', 'ff_ccc', '/tmp/ompr_markers_unused', duration=0.6, seed=1)
    data, extras = run_batch_parameters(params, full=True)
    assert extras['period_ns'] == PERIOD_NS
    return data, extras, np.arange(data.time.size) * PERIOD_NS


@pytest.fixture(scope='module')
def drawn(short_run):
    data, extras, stamps = short_run
    robot = OmprRobot(extras['model'])
    return list(markers.draw_run(robot, stamps, data.position, data.velocity,
                                 stamps[:-1], data.error_world, data.error_magnitude,
                                 data.task))


def by_ns(array, ns, marker_id=0):
    found = [m for m in array if m.ns == ns and m.id == marker_id]
    assert len(found) == 1, (ns, marker_id, [(m.ns, m.id) for m in array])
    return found[0]


def world_point(p_fixed, robot_yaml):
    """Eq. (1) from the YAML's numbers: P = q1 + Rx(tilt) P1."""
    tilt = robot_yaml['frames']['fixed_platform_tilt']
    c, s = math.cos(tilt), math.sin(tilt)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    return np.asarray(robot_yaml['frames']['fixed_platform_origin']) + rx @ np.asarray(p_fixed)


def test_one_scene_per_viewer_period_stamped_with_the_state(short_run, drawn):
    _, _, stamps = short_run
    period = markers.MarkerOptions().period_ns
    expected = [int(stamps[np.argmax(stamps >= n * period)])
                for n in range(int(stamps[-1] // period) + 1)]
    assert [stamp for _, stamp, _, _ in drawn] == expected
    assert len(drawn) == 34             # 0.6 s + 0.5 s settle at 30 Hz: 0, 1/30 .. 33/30 s
    for _, stamp, array, _ in drawn:
        assert {m.stamp_ns for m in array} == {stamp}
        assert {m.frame_id for m in array} == {'world'}


def test_leg_markers_end_at_the_hinges_of_the_recorded_state(short_run, drawn, robot_yaml):
    data, _, _ = short_run
    u = np.asarray(robot_yaml['parallel']['platform_hinges'])
    for k, _, array, _ in drawn:
        legs = [by_ns(array, 'legs', i) for i in (1, 2, 3)]
        assert all(m.type == markers.LINE_LIST and m.points.shape == (2, 3) for m in legs)
        length = [np.linalg.norm(m.points[1] - m.points[0]) for m in legs]
        assert np.max(np.abs(np.array(length) - data.position[k, :3])) < 1e-6     # 1 um
        for i, m in enumerate(legs):                      # the fixed hinges, eq. (1) by hand
            fixed = world_point(robot_yaml['parallel']['fixed_hinges'][i], robot_yaml)
            assert np.linalg.norm(m.points[0] - fixed) < 1e-12
        top = np.array([m.points[1] for m in legs])       # a rigid platform of the YAML's size
        for i, j in ((0, 1), (1, 2), (0, 2)):
            assert abs(np.linalg.norm(top[i] - top[j]) - np.linalg.norm(u[i] - u[j])) < 1e-9
        assert np.allclose(by_ns(array, 'moving_platform').points, top, rtol=0, atol=0)


def test_chain_wrist_and_spindle_have_the_yaml_lengths(short_run, drawn, robot_yaml):
    data, _, _ = short_run
    d1 = robot_yaml['parallel']['d1']
    d2, tool = robot_yaml['serial']['d2'], robot_yaml['serial']['tool_length']
    for k, _, array, _ in drawn:
        o1, o2, o3 = by_ns(array, 'up_chain').points
        assert np.linalg.norm(o1 - world_point([0, 0, 0], robot_yaml)) < 1e-12
        assert abs(np.linalg.norm(o3 - o2) - d1) < 1e-9
        assert np.linalg.norm(np.cross(o2 - o1, o3 - o1)) < 1e-9      # O1, O2, O3 collinear
        a3, a4 = by_ns(array, 'wrist_arm').points
        s4, tip = by_ns(array, 'spindle').points
        assert np.array_equal(a3, o3) and np.array_equal(a4, s4)
        assert abs(np.linalg.norm(a4 - a3) - d2) < 1e-9
        assert abs(np.linalg.norm(tip - s4) - tool) < 1e-9
        # the drawn tool is the plant's true tool point (no encoder noise in this run)
        assert np.linalg.norm(tip - data.tool_position[k]) < 1e-9


def test_trace_follows_the_drawn_tool_and_its_colours_the_contour_error(short_run, drawn):
    data, _, _ = short_run
    last = drawn[-1][2]
    trace = by_ns(last, 'tool_trace')
    with_error = [k for k, _, _, _ in drawn if k < data.error_magnitude.size]
    assert trace.points.shape == (len(with_error), 3)
    assert np.allclose(trace.points, data.tool_position[with_error], rtol=0, atol=1e-9)
    # the colour scale by its definition: blue, cyan, green, yellow, red at 0..1 of the range
    stops = {0.0: (0, 0, 1), 0.25: (0, 1, 1), 0.5: (0, 1, 0), 0.75: (1, 1, 0), 1.0: (1, 0, 0)}
    span = markers.MarkerOptions().color_range
    for x, rgb in stops.items():
        assert np.allclose(markers.error_color(x * span, span), rgb, atol=1e-12)
    assert np.allclose(markers.error_color(0.125 * span, span), (0, 0.5, 1))
    assert np.allclose(markers.error_color(9 * span, span), (1, 0, 0))
    for point, (k, color) in enumerate(zip(with_error, trace.colors)):
        expected = error_ramp(data.error_magnitude[k], span)
        assert np.allclose(color[:3], expected, atol=1e-12) and color[3] == 1.0, point


def test_error_arrow_is_the_magnified_recorded_error_at_the_tool(short_run, drawn):
    data, _, _ = short_run
    gain = markers.MarkerOptions().error_gain
    for k, _, array, velocity_error in drawn:
        tip = by_ns(array, 'spindle').points[1]
        if k == data.error_magnitude.size:                  # the final state: no command
            assert not [m for m in array if m.ns == 'contour_error']
            continue
        arrow = by_ns(array, 'contour_error')
        assert np.array_equal(arrow.points[0], tip)
        assert np.allclose(arrow.points[1] - tip, gain * data.error_world[k], atol=1e-12)
        assert '%.4f mm' % (data.error_magnitude[k] * 1e3) in by_ns(array, 'legend').text
        # tool velocity of the state minus the reference's: the plant's true velocity minus
        # the task's velocity samples linearly interpolated, within that interpolation's
        # error bound max|jerk| h^2 / 8 (h the sample period, the jerk from the differences
        # of the acceleration samples); at rest after the last sample
        task = data.task
        ref = np.array([np.interp(data.time[k], task.time, task.velocity[:, a]) for a in range(3)])
        if data.time[k] > task.time[-1]:
            ref = np.zeros(3)
        h = task.time[1] - task.time[0]
        jerk = np.abs(np.diff(task.acceleration, axis=0)).max() / h
        bound = 1.2 * jerk * h * h / 8 * np.sqrt(3)
        assert np.linalg.norm(velocity_error - (data.tool_velocity[k] - ref)) < bound + 1e-9


def test_fast_encoder_writes_the_generic_encoders_bytes(drawn):
    from rclpy.serialization import deserialize_message
    from visualization_msgs.msg import MarkerArray
    for _, _, array, _ in (drawn[0], drawn[7], drawn[-1]):
        data = marker_cdr.encode_marker_array(array)
        assert data == message_codec.encode(markers.MARKER_TYPE,
                                            markers.marker_array_fields(array))
        msg = deserialize_message(data, MarkerArray)
        assert [(m.ns, m.id, len(m.points), len(m.colors)) for m in msg.markers] == \
            [(m.ns, m.id, len(m.points), len(m.colors)) for m in array]
    odd = markers.marker(12_345_678_901, 'ns with ünïcode', 7, markers.SPHERE_LIST,
                         [[1.0, 2.0, 3.0]], text='héllo')
    assert marker_cdr.encode_marker_array([odd]) == message_codec.encode(
        markers.MARKER_TYPE, markers.marker_array_fields([odd]))
    assert marker_cdr.encode_marker_array([]) == message_codec.encode(markers.MARKER_TYPE,
                                                                      {'markers': []})


def test_trace_and_path_stay_within_their_point_budget(short_run):
    data, extras, stamps = short_run
    options = markers.MarkerOptions(rate=1000.0, trace_points=50, path_points=10)
    scene = markers.RobotScene(OmprRobot(extras['model']), options, data.task)
    sizes = []
    for k in range(400):
        assert scene.due(stamps[k])
        scene.draw(stamps[k], data.position[k], data.error_world[k], data.error_magnitude[k])
        points, errors = scene.trace
        sizes.append(points.shape[0])
        assert points.shape[0] <= 50 and errors.shape == (points.shape[0],)
    points, _ = scene.trace
    assert np.allclose(points[0], data.tool_position[0], atol=1e-9)    # the first one kept
    stride = round(400 / points.shape[0])
    assert np.allclose(points, data.tool_position[:400:stride], atol=1e-9)
    assert scene.path.shape == (10, 3)
    assert np.array_equal(scene.path[[0, -1]], data.task.position[[0, -1]])


@pytest.mark.parametrize('field, value', [('rate', 0.0), ('rate', math.inf),
                                          ('error_gain', -1.0), ('color_range', 0.0),
                                          ('trace_points', 1), ('path_points', 2.5)])
def test_bad_options_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        markers.MarkerOptions(**{field: value})
    with pytest.raises(ValueError, match=field):
        markers.options_from_parameters({field: value, 'robot_file': '', 'nice': 10})
