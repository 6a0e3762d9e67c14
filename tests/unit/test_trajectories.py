"""Trajectory library: presets of eq. (57) with the section-5 timings, Fig. 4 tool paths,
time scaling, Frenet frames (eqs. 29-33) and the exact path's nearest point."""

import math

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad
from scipy.special import ellipe

from ompr_contour_ctrl.core import frenet
from ompr_contour_ctrl.core.time_scaling import ConstantRate, SmoothRamp, make_time_scaling
from ompr_contour_ctrl.core.trajectories import (PATH_TYPES, PathParameterError, TaskSamples,
                                                 load_presets, plan_from_parameters,
                                                 plan_trajectory, resolve_spec)

Z0 = 1.097
PRESETS = ('line', 'arc', 'spiral', 'raster', 'concentric', 'archimedean', 'ellipse',
           'lissajous', 'rose')


@pytest.fixture(scope='module')
def plans():
    return {name: plan_trajectory(name) for name in PRESETS}


def polyline_length(points):
    return float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))


def spiral_speed_quad():
    """Length of eq. (57)'s spiral by quadrature of |ds/dt3| (mm -> m)."""
    def speed(t3):
        w = math.pi / 2.0
        a = t3 * w + w
        dx = 20.0 * math.cos(a) - 20.0 * t3 * w * math.sin(a)
        dy = 20.0 * math.sin(a) + 20.0 * t3 * w * math.cos(a)
        return math.hypot(dx, dy)
    value, _ = quad(speed, 0.0, 10.0, epsabs=1e-12, epsrel=1e-13, limit=200)
    return value * 1e-3


def _path_motion(plan, t):
    sigma, rate, acc = plan.time_scaling.evaluate(t)
    path = plan.path
    if plan.spec.timing == 'native':
        span = path.u_end - path.u_start
        u = path.u_start + span * sigma
        _, d1, d2 = path.evaluate(u)
        return path.point(u), d1 * (span * rate)[:, None], \
            d2 * ((span * rate) ** 2)[:, None] + d1 * (span * acc)[:, None]
    _, c, c_s, c_ss = path.evaluate_by_length(path.length * sigma)
    ds, dds = path.length * rate, path.length * acc
    return c, c_s * ds[:, None], c_ss * (ds * ds)[:, None] + c_s * dds[:, None]


def position_at(plan, t):
    return _path_motion(plan, t)[0]


def velocity_at(plan, t):
    return _path_motion(plan, t)[1]


def acceleration_at(plan, t):
    return _path_motion(plan, t)[2]


# -- presets (eq. 57, section 5, A8) ----------------------------------------------------

@pytest.mark.parametrize('name, duration, period, count, length', [
    ('line', 20.0, 0.02, 1001, 0.7),
    ('arc', 20.0, 0.02, 1001, 2.0 * math.pi * 0.2),
    ('spiral', 40.0, 0.04, 1001, None),
])
def test_paper_presets_duration_count_length(plans, name, duration, period, count, length):
    samples = plans[name].samples
    if length is None:
        length = spiral_speed_quad()
    assert isinstance(samples, TaskSamples)
    assert samples.sample_count == count
    assert samples.time[0] == 0.0
    assert samples.time[-1] == pytest.approx(duration, abs=1e-12)
    assert samples.sample_period == pytest.approx(period, abs=1e-15)
    assert plans[name].path.length == pytest.approx(length, rel=1e-12)
    # the samples themselves: chord sum of 1000 chords, within the chord error
    assert polyline_length(samples.position) == pytest.approx(length, rel=2e-5)
    assert samples.path_name == name
    assert samples.path_parameters['length'] == pytest.approx(length, rel=1e-12)
    assert samples.path_parameters['duration'] == pytest.approx(duration)


def test_paper_presets_follow_eq57_pointwise(plans):
    """Eq. (57) with t_i = 0..10 over the section-5 durations (A8), mm -> m."""
    s = plans['line'].samples
    t1 = s.time / 2.0
    np.testing.assert_allclose(s.position[:, 0], (70.0 * t1 - 350.0) * 1e-3, atol=1e-15)
    np.testing.assert_allclose(s.position[:, 1:], [[0.0, Z0]] * s.sample_count, atol=0)
    np.testing.assert_allclose(s.velocity, [[0.035, 0.0, 0.0]] * s.sample_count, atol=1e-15)
    s = plans['arc'].samples
    a2 = 0.2 * math.pi * (s.time / 2.0) + 1.5 * math.pi
    np.testing.assert_allclose(s.position[:, 0], 0.2 * np.cos(a2), atol=1e-14)
    np.testing.assert_allclose(s.position[:, 1], 0.2 * np.sin(a2), atol=1e-14)
    s = plans['spiral'].samples
    t3 = s.time / 4.0
    a3 = 0.5 * math.pi * t3 + 0.5 * math.pi
    np.testing.assert_allclose(s.position[:, 0], 0.02 * t3 * np.cos(a3), atol=1e-14)
    np.testing.assert_allclose(s.position[:, 1], 0.02 * t3 * np.sin(a3), atol=1e-14)
    np.testing.assert_allclose(s.position[:, 2], Z0, atol=0)
    # exact analytic derivatives of eq. (57) through dt3/dt = 1/4
    w = 0.5 * math.pi
    vx = 0.02 * (np.cos(a3) - t3 * w * np.sin(a3)) / 4.0
    vy = 0.02 * (np.sin(a3) + t3 * w * np.cos(a3)) / 4.0
    ax = 0.02 * (-2.0 * w * np.sin(a3) - t3 * w * w * np.cos(a3)) / 16.0
    ay = 0.02 * (2.0 * w * np.cos(a3) - t3 * w * w * np.sin(a3)) / 16.0
    np.testing.assert_allclose(s.velocity[:, :2], np.stack([vx, vy], -1), atol=1e-15)
    np.testing.assert_allclose(s.acceleration[:, :2], np.stack([ax, ay], -1), atol=1e-15)
    # spiral ends at R 200 mm
    assert np.hypot(*s.position[-1, :2]) == pytest.approx(0.2, abs=1e-14)


def test_presets_file_matches_the_paper_and_type_defaults():
    presets = load_presets()
    assert set(PRESETS) <= set(presets)
    line, arc, spiral = presets['line'], presets['arc'], presets['spiral']
    assert (line['start_x'], line['end_x'], line['duration'], line['sample_period']) == \
        (-0.35, 0.35, 20.0, 0.02)
    assert arc['radius'] == 0.2 and arc['start_angle'] == pytest.approx(1.5 * math.pi)
    assert arc['sweep'] == pytest.approx(2 * math.pi) and arc['duration'] == 20.0
    assert spiral['pitch'] * spiral['turns'] == pytest.approx(0.2)      # to R 200 mm
    assert (spiral['duration'], spiral['sample_period']) == (40.0, 0.04)
    for name in ('line', 'arc', 'spiral'):
        from_type = resolve_spec(name, presets={})           # the built-in defaults
        from_file = resolve_spec(name)
        assert from_type.geometry == pytest.approx(from_file.geometry)
        assert (from_type.duration, from_type.sample_period) == \
            (from_file.duration, from_file.sample_period)


@pytest.mark.parametrize('name', PRESETS)
def test_every_preset_is_consistent(plans, name):
    plan = plans[name]
    s = plan.samples
    n = s.sample_count
    for field in ('position', 'velocity', 'acceleration', 'tangent', 'normal', 'binormal',
                  'surface_normal'):
        value = getattr(s, field)
        assert value.shape == (n, 3), field
        assert np.all(np.isfinite(value)), field
    assert s.curvature_radius.shape == (n,)
    assert not np.any(np.isnan(s.curvature_radius))
    assert np.all(s.curvature_radius > 0)
    np.testing.assert_allclose(s.time, s.sample_period * np.arange(n), atol=1e-12)
    # velocity along the tangent, the acceleration's normal part = v^2 / rho (eq. 31)
    speed = np.linalg.norm(s.velocity, axis=1)
    np.testing.assert_allclose(np.sum(s.velocity * s.tangent, axis=1), speed, atol=1e-15)
    centripetal = np.sum(s.acceleration * s.normal, axis=1)
    with np.errstate(divide='ignore'):
        expected = np.where(np.isfinite(s.curvature_radius), speed ** 2 / s.curvature_radius, 0)
    np.testing.assert_allclose(centripetal, expected, atol=1e-12)
    # velocity and acceleration are the time derivatives of position: central differences
    # (step h = 1e-4 s) of the position at any time, from the path and the time scaling
    # (steps: 3e-5 s for the velocity, 1e-3 s for the acceleration; errors O(h^2))
    amax = np.max(np.linalg.norm(s.acceleration, axis=1))
    vmax = np.max(speed)
    for h, check, derivative, atol in ((3e-5, 'v', velocity_at, 1e-6 * vmax),
                                       (1e-3, 'a', acceleration_at, 2e-3 * amax + 1e-9)):
        t = np.clip(s.time, h, s.time[-1] - h)
        ahead, here, behind = (position_at(plan, t + d) for d in (h, 0.0, -h))
        if check == 'v':
            estimate = (ahead - behind) / (2 * h)
        else:
            estimate = (ahead - 2 * here + behind) / h ** 2
        np.testing.assert_allclose(estimate, derivative(plan, t), atol=atol)
    np.testing.assert_allclose(position_at(plan, s.time), s.position, atol=1e-15)
    np.testing.assert_allclose(velocity_at(plan, s.time), s.velocity, atol=1e-15)
    np.testing.assert_allclose(acceleration_at(plan, s.time), s.acceleration, atol=1e-14)
    # every sample on the exact path and on the flat mirror
    assert np.max(plan.path.nearest(s.position).distance) < 1e-12
    np.testing.assert_allclose(s.position[:, 2], Z0, atol=0)
    np.testing.assert_allclose(s.surface_normal, [[0, 0, 1]] * n, atol=0)


@pytest.mark.parametrize('name', PRESETS)
def test_frenet_frames_orthonormal_right_handed(plans, name):
    s = plans[name].samples
    frames = frenet.FrenetFrames(s.tangent, s.normal, s.binormal, None, s.curvature_radius)
    assert frenet.check_frames(frames) < 1e-12
    # on the flat mirror the binormal is +-w, the normal lies in the mirror plane
    np.testing.assert_allclose(np.abs(s.binormal[:, 2]), 1.0, atol=1e-12)
    np.testing.assert_allclose(s.normal[:, 2], 0.0, atol=1e-12)


def test_frenet_of_the_paper_paths(plans):
    line = plans['line'].samples
    assert np.all(np.isinf(line.curvature_radius))
    np.testing.assert_allclose(line.tangent, [[1, 0, 0]] * 1001, atol=0)
    np.testing.assert_allclose(line.normal, [[0, 1, 0]] * 1001, atol=0)     # w x t
    np.testing.assert_allclose(line.binormal, [[0, 0, 1]] * 1001, atol=0)
    arc = plans['arc'].samples
    np.testing.assert_allclose(arc.curvature_radius, 0.2, rtol=1e-13)       # 1 / R
    centre = np.array([0.0, 0.0, Z0])
    np.testing.assert_allclose(arc.position + 0.2 * arc.normal, [centre] * 1001, atol=1e-14)
    np.testing.assert_allclose(arc.binormal, [[0, 0, 1]] * 1001, atol=1e-15)
    spiral = plans['spiral']
    theta = 0.5 * math.pi * spiral.samples.time / 4.0
    kappa = frenet.archimedean_curvature(0.04 / math.pi, theta)
    np.testing.assert_allclose(1.0 / spiral.samples.curvature_radius, kappa, rtol=1e-12)
    np.testing.assert_allclose(spiral.samples.binormal, [[0, 0, 1]] * 1001, atol=1e-15)


def test_frenet_numeric_matches_analytic(plans):
    s = plans['spiral'].samples
    numeric = frenet.frenet_frames_numeric(s.position[100:-100])
    np.testing.assert_allclose(numeric.tangent[2:-2], s.tangent[102:-102], atol=1e-4)
    np.testing.assert_allclose(numeric.curvature_radius[2:-2], s.curvature_radius[102:-102],
                               rtol=1e-3)


def test_ellipse_length_and_curvature(plans):
    plan = plans['ellipse']
    a, b = 0.2, 0.1
    assert plan.path.length == pytest.approx(4 * a * ellipe(1 - (b / a) ** 2), rel=1e-12)
    tau = np.linspace(0, 2 * math.pi, 1001)
    kappa = a * b / (a * a * np.sin(tau) ** 2 + b * b * np.cos(tau) ** 2) ** 1.5
    np.testing.assert_allclose(1 / plan.path.frames(tau).curvature_radius, kappa, rtol=1e-12)
    speed = np.linalg.norm(plan.samples.velocity, axis=1)      # arc-length timing
    np.testing.assert_allclose(speed, plan.path.length / 20.0, rtol=1e-9)


def test_no_flip_flop_at_inflections(plans):
    """Lissajous 3:2 has inflections: n changes side exactly once at each of them."""
    plan = plans['lissajous']
    s = plan.samples
    u = plan.path.nearest(s.position).parameter
    _, d1, d2 = plan.path.evaluate(u)
    signed = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    side = np.sign(np.sum(s.normal * np.cross(s.surface_normal, s.tangent), axis=1))
    assert np.all(side != 0)
    flips = np.count_nonzero(np.diff(side))
    inflections = np.count_nonzero(np.diff(np.sign(signed[np.abs(signed) > 0])))
    assert flips == inflections > 0
    # and n follows the true Frenet normal wherever it is defined
    curved = np.isfinite(s.curvature_radius)
    assert np.all(np.sign(signed[curved]) == side[curved])


def test_straight_and_nearly_straight_paths_keep_their_normal(tmp_path):
    xs = np.linspace(-0.2, 0.2, 9)
    ys = 1e-13 * np.array([1, -1, 1, -1, 1, -1, 1, -1, 1])     # rounding-level wiggle
    file = tmp_path / 'straight.csv'
    file.write_text('\n'.join('%.17g,%.17g' % (x, y) for x, y in zip(xs, ys)))
    s = plan_trajectory('csv:%s' % file).samples
    assert np.all(np.isinf(s.curvature_radius))
    np.testing.assert_allclose(s.normal, [[0, 1, 0]] * s.sample_count, atol=1e-9)
    assert not np.any(np.isnan(s.normal))


# -- time scaling ------------------------------------------------------------------------

@settings(max_examples=60, deadline=None)
@given(duration=st.floats(0.5, 200.0), fraction=st.floats(0.01, 0.5))
def test_smooth_ramp_properties(duration, fraction):
    ramp = fraction * duration
    scaling = SmoothRamp(duration, ramp)
    t = np.linspace(0.0, duration, 4001)
    sigma, rate, acc = scaling.evaluate(t)
    assert sigma[0] == 0.0 and sigma[-1] == pytest.approx(1.0, abs=1e-14)
    assert rate[0] == 0.0 and rate[-1] == pytest.approx(0.0, abs=1e-14)
    assert acc[0] == 0.0 and abs(acc[-1]) < 1e-12 * scaling.max_acceleration()
    assert np.all(np.diff(sigma) >= -1e-15) and np.all(rate >= 0)
    assert np.max(rate) == pytest.approx(1.0 / (duration - ramp), rel=1e-12)
    jerk = scaling.jerk(t)
    assert np.max(np.abs(jerk)) <= scaling.max_jerk() * (1 + 1e-12)
    assert np.max(np.abs(acc)) <= scaling.max_acceleration() * (1 + 1e-12)
    # derivatives consistent (continuity of rate and acceleration included)
    h = t[1] - t[0]
    np.testing.assert_allclose(np.gradient(sigma, h)[1:-1], rate[1:-1],
                               atol=2 * scaling.max_jerk() * h * h + 1e-12)
    np.testing.assert_allclose(np.gradient(rate, h)[1:-1], acc[1:-1],
                               atol=2 * scaling.max_jerk() * h + 1e-12)
    # jerk continuous: no step larger than the largest jerk change over one step
    assert np.max(np.abs(np.diff(jerk))) <= 400 * scaling.max_jerk() * h / ramp + 1e-12


def test_constant_rate_and_factory():
    scaling = make_time_scaling('constant', 20.0)
    assert isinstance(scaling, ConstantRate)
    sigma, rate, acc = scaling.evaluate([0.0, 10.0, 20.0])
    np.testing.assert_allclose(sigma, [0, 0.5, 1])
    np.testing.assert_allclose(rate, 0.05)
    assert isinstance(make_time_scaling('smooth', 20.0, 0.0), ConstantRate)
    with pytest.raises(ValueError):
        make_time_scaling('smooth', 20.0, 11.0)
    with pytest.raises(ValueError):
        make_time_scaling('cubic', 20.0)


def test_smooth_trajectory_keeps_duration_and_geometry():
    plan = plan_trajectory('spiral', time_scaling='smooth', ramp_time=4.0)
    s = plan.samples
    assert s.sample_count == 1001 and s.time[-1] == pytest.approx(40.0)
    assert np.linalg.norm(s.velocity[0]) == 0.0 and np.linalg.norm(s.velocity[-1]) == 0.0
    assert np.linalg.norm(s.acceleration[0]) == 0.0
    assert np.linalg.norm(s.acceleration[-1]) < 1e-15
    np.testing.assert_allclose(s.position[[0, -1]], plan_trajectory('spiral').samples.position[
        [0, -1]], atol=1e-15)
    assert np.max(plan.path.nearest(s.position).distance) < 1e-12
    # frames defined at rest (computed from the geometry, not from the velocity)
    assert np.all(np.isfinite(s.tangent)) and frenet.check_frames(
        frenet.FrenetFrames(s.tangent, s.normal, s.binormal, None, s.curvature_radius)) < 1e-12
    assert s.path_parameters['time_scaling'] == 'smooth'
    assert s.path_parameters['ramp_time'] == 4.0


def test_arc_length_timing_gives_constant_speed():
    plan = plan_trajectory('spiral', timing='arc_length')
    speed = np.linalg.norm(plan.samples.velocity, axis=1)
    np.testing.assert_allclose(speed, plan.path.length / 40.0, rtol=1e-10)
    assert polyline_length(plan.samples.position) == pytest.approx(plan.path.length, rel=1e-4)


# -- Fig. 4 tool paths --------------------------------------------------------------------

def _curvature_along(path, count=200001):
    u = np.linspace(path.u_start, path.u_end, count)
    return u, path.frames(u), path.point(u)


def largest_curvature_step(path, count):
    """max |signed curvature difference| between neighbours of `count` samples: halves
    with the sample step if the curvature is continuous, stays if it jumps."""
    _, frames, _ = _curvature_along(path, count)
    side = np.sign(np.sum(frames.normal * np.cross([0, 0, 1], frames.tangent), axis=1))
    return float(np.max(np.abs(np.diff(frames.curvature * side))))


def test_curvature_step_detects_a_jump():
    """The G2 check above does see a G1-only joint: a line followed by an arc."""
    from ompr_contour_ctrl.core.trajectories.curves import ArcCurve, LineCurve, PlanarCurve
    from ompr_contour_ctrl.core.trajectories.path import Path
    from ompr_kinematics.core.surface import FlatSurface

    class LineThenArc(PlanarCurve):
        line = LineCurve((-0.1, -0.05), (0.0, -0.05))
        arc = ArcCurve((0.0, 0.0), 0.05, -0.5 * math.pi, math.pi)
        u_end = line.u_end + arc.u_end

        @property
        def breakpoints(self):
            return np.array([0.0, self.line.u_end, self.u_end])

        def derivatives(self, u):
            u = np.atleast_1d(u)
            first = self.line.derivatives(np.minimum(u, self.line.u_end))
            second = self.arc.derivatives(np.maximum(u - self.line.u_end, 0.0))
            on_line = (u <= self.line.u_end)[:, None]
            return tuple(np.where(on_line, a, b) for a, b in zip(first, second))

    path = Path(LineThenArc(), FlatSurface())
    assert largest_curvature_step(path, 100001) > 0.9 * largest_curvature_step(path, 50001)


def test_raster_covers_the_mirror_with_g2_turnarounds(plans):
    plan = plans['raster']
    curve = plan.path.curve
    lines = curve.y0[~curve.is_turn]
    np.testing.assert_allclose(np.diff(lines), 0.02, atol=1e-15)
    assert lines[0] == pytest.approx(-0.19) and lines[-1] == pytest.approx(0.19)
    # every line spans the disc's chord at its y
    x_ends = np.stack([curve.x0, curve.x0 + curve.ax], axis=1)[~curve.is_turn]
    chord = np.sqrt(0.2 ** 2 - lines ** 2)
    assert np.all(np.min(x_ends, axis=1) <= -chord + 1e-15)
    assert np.all(np.max(x_ends, axis=1) >= chord - 1e-15)
    # G2: the signed curvature is continuous: its largest step halves with the sample step
    assert largest_curvature_step(plan.path, 100001) < 0.6 * largest_curvature_step(
        plan.path, 50001)
    points = _curvature_along(plan.path, 20001)[2]
    joints = np.arange(1, curve.u_end)
    assert np.max(plan.path.frames(joints).curvature) < 1e-9
    np.testing.assert_allclose(np.abs(plan.path.frames(joints).tangent[:, 0]), 1.0, atol=1e-12)
    # stays within the pitch/2 bulge beyond the line ends
    assert np.max(np.abs(points[:, 0])) <= 0.2 + 0.3125 * 1.6 * 0.02 + 1e-12


def test_concentric_circles_and_transitions(plans):
    plan = plans['concentric']
    curve = plan.path.curve
    np.testing.assert_allclose(curve.radii, 0.02 * np.arange(1, 11), atol=1e-15)
    theta = np.linspace(0, curve.u_end, 400001)
    r = np.hypot(*plan.path.point(theta)[:, :2].T)
    on_circle = (theta % (2 * math.pi)) < (2 * math.pi - curve.transition_angle) - 1e-9
    k = np.minimum((theta // (2 * math.pi)).astype(int), 9)
    np.testing.assert_allclose(r[on_circle], curve.radii[k[on_circle]], atol=1e-15)
    frames = plan.path.frames(theta)
    assert largest_curvature_step(plan.path, 100001) < 0.6 * largest_curvature_step(
        plan.path, 50001)                                          # continuous (G2)
    assert frenet.check_frames(frames) < 1e-12
    assert np.max(r) == pytest.approx(0.2, abs=1e-15)
    inward = plan_trajectory('concentric', inward=True).path.curve
    np.testing.assert_allclose(inward.radii, curve.radii[::-1])


def test_archimedean_tool_path(plans):
    plan = plans['archimedean']
    s = plan.samples
    assert np.hypot(*s.position[0, :2]) == 0.0
    assert np.hypot(*s.position[-1, :2]) == pytest.approx(0.2, abs=1e-13)
    assert plan.path.length == pytest.approx(
        float(frenet.archimedean_length(0.02 / (2 * math.pi), 20 * math.pi)), rel=1e-12)
    np.testing.assert_allclose(np.linalg.norm(s.velocity, axis=1), 0.035, rtol=1e-3)
    # automatic duration: length / speed rounded up to whole samples
    assert s.time[-1] == pytest.approx(math.ceil(plan.path.length / 0.035 / 0.02) * 0.02)
    theta = plan.path.nearest(s.position).parameter
    np.testing.assert_allclose(1 / s.curvature_radius,
                               frenet.archimedean_curvature(0.02 / (2 * math.pi), theta),
                               rtol=1e-9)


def test_pitch_equal_to_diameter_is_one_line():
    plan = plan_trajectory('raster', mirror_diameter=0.1, pitch=0.1)
    assert plan.path.length == pytest.approx(0.1)


# -- CSV --------------------------------------------------------------------------------

def test_csv_spline_is_c2_and_interpolates(tmp_path):
    points = np.array([[0.0, 0.0], [0.05, 0.03], [0.1, 0.0], [0.15, -0.04], [0.2, 0.0],
                       [0.25, 0.05]])
    file = tmp_path / 'wave.csv'
    file.write_text('# a wave\nx, y\n' + '\n'.join('%.17g, %.17g' % tuple(p) for p in points))
    plan = plan_trajectory('csv:%s' % file, speed=0.02)
    curve = plan.path.curve
    np.testing.assert_allclose(curve.derivatives(curve.knots)[0], points, atol=1e-15)
    eps = 1e-9
    inner = curve.knots[1:-1]
    for order in (1, 2):
        left = curve.derivatives(inner - eps)[order]
        right = curve.derivatives(inner + eps)[order]
        assert np.max(np.abs(left - right)) < 1e-5, order
    # the third derivative does jump (so the test above can see a C2 break)
    d3 = curve.spline.derivative(3)
    assert np.max(np.abs(d3(inner - eps) - d3(inner + eps))) > 1.0
    # reparametrised by arc length: constant speed, geometry in path_parameters
    s = plan.samples
    np.testing.assert_allclose(np.linalg.norm(s.velocity, axis=1), plan.path.length
                               / s.time[-1], rtol=1e-9)
    assert s.path_parameters['geometry']['waypoints'] == points.tolist()
    # rebuilt from the recorded parameters alone (file gone)
    file.unlink()
    again = plan_from_parameters(s.path_name, s.path_parameters).samples
    np.testing.assert_array_equal(again.position, s.position)


def test_csv_closed_loop_is_periodic(tmp_path):
    angles = np.linspace(0, 2 * math.pi, 9)
    file = tmp_path / 'loop.csv'
    file.write_text('\n'.join('%.17g %.17g %.17g' % (0.1 * math.cos(a), 0.1 * math.sin(a), Z0)
                              for a in angles))
    path = plan_trajectory('csv:%s' % file).path
    assert path.curve.closed
    start, end = path.frames(np.array([path.u_start])), path.frames(np.array([path.u_end]))
    np.testing.assert_allclose(start.tangent, end.tangent, atol=1e-12)
    np.testing.assert_allclose(start.curvature, end.curvature, rtol=1e-9)


@pytest.mark.parametrize('text, fragment', [
    ('0,0\n1,1\n2,0\n', 'at least 4'),
    ('0,0\n0.1,nan\n0.2,0\n0.3,0.1\n', 'NaN'),
    ('0,0\n0.1,0.1\n0.2,inf\n0.3,0.1\n', 'NaN or infinite'),
    ('0,0\n0,0\n0.2,0\n0.3,0.1\n', 'coincide'),
    ('0,0\n0.1,0.1,1.097\n0.2,0\n0.3,0.1\n', 'values'),
    ('0,0,1.097\n0.1,0.1,1.2\n0.2,0,1.097\n0.3,0.1,1.097\n', 'off the surface'),
    ('x,y\n0,0\nfoo,1\n0.2,0\n0.3,0.1\n', 'not numbers'),
])
def test_csv_errors_name_the_path_parameter(tmp_path, text, fragment):
    file = tmp_path / 'bad.csv'
    file.write_text(text)
    with pytest.raises(PathParameterError) as error:
        plan_trajectory('csv:%s' % file)
    assert error.value.parameter == 'path'
    assert fragment in error.value.reason


def test_csv_missing_file():
    with pytest.raises(PathParameterError) as error:
        plan_trajectory('csv:/nonexistent/waypoints.csv')
    assert error.value.parameter == 'path' and 'does not exist' in error.value.reason


# -- parameters ----------------------------------------------------------------------------

@pytest.mark.parametrize('path, overrides, parameter', [
    ('helix', {}, 'path'),
    ('line', {'duration': -1.0}, 'duration'),
    ('line', {'duration': 0.0}, 'duration'),
    ('arc', {'sample_period': 0.03}, 'duration'),
    ('raster', {'pitch': 0.5}, 'pitch'),
    ('concentric', {'pitch': 0.41}, 'pitch'),
    ('archimedean', {'mirror_diameter': -0.4}, 'mirror_diameter'),
    ('arc', {'radius': 0.0}, 'arc.radius'),
    ('arc', {'arc.sweep': 0.0}, 'arc.sweep'),
    ('line', {'end_x': -0.35}, 'line.end_x'),
    ('lissajous', {'frequency_x': 1.0, 'frequency_y': 1.0, 'phase': 0.0}, 'lissajous.phase'),
    ('ellipse', {'semi_minor': float('nan')}, 'ellipse.semi_minor'),
    ('spiral', {'time_scaling': 'jerky'}, 'time_scaling'),
    ('spiral', {'time_scaling': 'smooth', 'ramp_time': 30.0}, 'ramp_time'),
    ('raster', {'timing': 'native'}, 'timing'),
    ('line', {'radius': 0.2}, 'radius'),
    ('line', {'surface': {'type': 'sphere'}}, 'surface.type'),
])
def test_invalid_parameters_are_named(path, overrides, parameter):
    with pytest.raises(PathParameterError) as error:
        plan_trajectory(path, **overrides)
    assert error.value.parameter == parameter
    assert parameter in str(error.value)


def test_every_type_declares_described_bounded_parameters():
    for kind in PATH_TYPES.values():
        for spec in kind.params:
            assert spec.description
            if isinstance(spec.default, float):
                assert spec.minimum is not None and spec.maximum is not None
                assert spec.minimum <= spec.default <= spec.maximum


def test_parameters_round_trip_through_yaml(plans):
    for name in PRESETS:
        s = plans[name].samples
        parameters = yaml.safe_load(yaml.safe_dump(s.path_parameters))
        again = plan_from_parameters(s.path_name, parameters).samples
        np.testing.assert_array_equal(again.position, s.position)
        np.testing.assert_array_equal(again.velocity, s.velocity)


# -- paths on a curved mirror -------------------------------------------------------------

def test_paths_on_a_paraboloid():
    surface = {'type': 'paraboloid', 'z0': Z0, 'radius': 2.0}
    for name in ('arc', 'raster', 'spiral'):
        extra = {'pitch': 0.05} if name == 'raster' else {}
        plan = plan_trajectory(name, surface=surface, **extra)
        s = plan.samples
        x, y = s.position[:, 0], s.position[:, 1]
        np.testing.assert_allclose(s.position[:, 2], Z0 + (x * x + y * y) / 4.0, atol=1e-15)
        g = np.stack([-x / 2.0, -y / 2.0, np.ones_like(x)], axis=1)
        np.testing.assert_allclose(s.surface_normal, g / np.linalg.norm(g, axis=1)[:, None],
                                   atol=1e-15)
        assert np.max(np.abs(np.sum(s.velocity * s.surface_normal, axis=1))) < 1e-15
        frames = frenet.FrenetFrames(s.tangent, s.normal, s.binormal, None, s.curvature_radius)
        assert frenet.check_frames(frames) < 1e-12
    # the arc on the paraboloid: 3-D radius of curvature of a circle of radius 0.2 lifted to
    # z = r^2 / 4 stays the horizontal circle of radius 0.2: rho = 0.2
    arc = plan_trajectory('arc', surface=surface).samples
    np.testing.assert_allclose(arc.curvature_radius, 0.2, rtol=1e-12)


# -- nearest point (the exact path) --------------------------------------------------------

@pytest.mark.parametrize('name', ['arc', 'spiral', 'raster', 'concentric', 'archimedean',
                                  'lissajous', 'rose'])
def test_nearest_matches_brute_force(plans, name):
    path = plans[name].path
    rng = np.random.default_rng(7)
    base = path.point(rng.uniform(path.u_start, path.u_end, 150))
    scales = np.repeat([1e-6, 1e-4, 1e-3, 1e-2, 5e-2], 30)[:, None]
    points = base + scales * rng.normal(size=(150, 3))
    result = path.nearest(points)
    u_bf, d_bf, spacing = path.nearest_brute_force(points, count=1000001)
    # never worse than the dense brute force, and at most its discretisation better
    assert np.all(result.distance <= d_bf + 1e-13)
    kappa_max = float(np.max(path.frames(np.linspace(path.u_start, path.u_end, 20001))
                             .curvature))
    gap = (1.0 + kappa_max * result.distance) * (0.51 * spacing) ** 2
    assert np.all(d_bf <= np.sqrt(result.distance ** 2 + gap) + 1e-13)
    np.testing.assert_allclose(np.linalg.norm(result.vector, axis=1), result.distance)
    np.testing.assert_allclose(result.point, path.point(result.parameter), atol=0)
    # first-order optimality: the vector is normal to the path (or an end point)
    _, d1, _ = path.evaluate(result.parameter)
    inner = (result.parameter > path.u_start) & (result.parameter < path.u_end)
    cosine = np.sum(result.vector * d1, axis=1) / np.linalg.norm(d1, axis=1)
    assert np.all(np.abs(cosine[inner]) <= 1e-9 * np.maximum(result.distance[inner], 1e-9)
                  + 1e-14)


def test_nearest_in_plane_distance_and_single_point(plans):
    path = plans['spiral'].path
    u = np.linspace(0.5, path.u_end - 0.5, 50)
    frames = path.frames(u)
    lateral = 1e-4 * np.linspace(-1, 1, 50)
    dz = 3e-4
    points = path.point(u) + lateral[:, None] * frames.normal + [0, 0, dz]
    result = path.nearest(points)
    np.testing.assert_allclose(result.parameter, u, atol=1e-9)
    np.testing.assert_allclose(result.in_plane_distance, np.abs(lateral), atol=1e-15)
    np.testing.assert_allclose(result.distance, np.hypot(lateral, dz), atol=1e-15)
    np.testing.assert_allclose(result.arc_length, path.arc_length(u), atol=1e-12)
    one = path.nearest(points[3])
    assert one.point.shape == (3,) and float(one.distance) == pytest.approx(result.distance[3])


def test_nearest_within_a_window_picks_the_local_turn(plans):
    """Near the spiral centre, a point between two turns: the windowed search returns the
    piece of path around the reference, the global one the nearest overall."""
    path = plans['spiral'].path
    u_ref = np.array([2 * math.pi + 1.0])
    frames = path.frames(u_ref)
    point = path.point(u_ref) - 0.045 * frames.normal      # 45 mm outward (pitch 80 mm)
    local = path.nearest(point[0], near=u_ref, window=0.01)
    assert abs(float(local.parameter) - u_ref[0]) < 0.05
    assert float(local.distance) == pytest.approx(0.045, rel=1e-3)
    global_ = path.nearest(point[0])
    assert float(global_.distance) < float(local.distance)
    assert float(global_.parameter) > u_ref[0] + math.pi


def test_nearest_in_blocks_equals_one_query(monkeypatch):
    """Path.nearest splits long queries into blocks (bounded memory on long runs): the
    answers are those of one query, global and windowed (arc lengths to an ulp: numpy
    sums the quadrature in another order for another block size)."""
    import dataclasses
    import ompr_contour_ctrl.core.trajectories.path as path_module
    from ompr_contour_ctrl.core.trajectories import plan_trajectory
    path = plan_trajectory('spiral').path
    u = np.linspace(path.u_start, path.u_end, 5000)
    points = path.point(u) + np.random.default_rng(3).normal(scale=1e-4, size=(5000, 3))
    whole = path.nearest(points), path.nearest(points, near=u, window=0.01)
    monkeypatch.setattr(path_module, '_NEAREST_BLOCK', 777)
    blocked = path.nearest(points), path.nearest(points, near=u, window=0.01)
    for one, other in zip(whole, blocked):
        for field in dataclasses.fields(path_module.NearestPoint):
            np.testing.assert_allclose(getattr(other, field.name), getattr(one, field.name),
                                       rtol=0.0, atol=1e-12)
    assert blocked[0].point.shape == (5000, 3)
