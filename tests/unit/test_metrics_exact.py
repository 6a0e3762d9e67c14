"""The contour-error metric (ompr_experiments.core.metrics) against exact nearest-point
distances computed independently of its window: on every path family, constant and
smooth timing, single and multi-pass, at path ends and pass boundaries.

- Synthetic tool traces with a known contour error: the reference lagged along the path
  by LAG s plus a known in-plane normal offset (the exact answer is the offset), checked
  also against a dense local polyline of the curve (spacing bound h^2 kappa / 8).
- Short real batch runs against the analytic circle / a dense polyline, including the
  cases of issue 14 (constant-timing arc: 0.0028 mm, not 0.1827; ILC 3 passes:
  2.83 / 1.75 / 0.53 um, settle 1.0 um; a closed CSV loop's end: 0, not the lag).
"""

import math

import numpy as np
import pytest

from ompr_contour_ctrl.core.time_scaling import make_time_scaling
from ompr_contour_ctrl.core.trajectories import pass_of_samples, plan_trajectory
from ompr_experiments.core import metrics
from ompr_experiments.core.batch import run_batch
from ompr_experiments.core.run_data import RunData

LAG = 0.05                 # s, the tool behind the reference
OFFSET = 30e-6             # m, largest normal offset of the synthetic tool
LIFTED = 5e-3              # m, offset where the tool is lifted (must not be measured)
DT = 0.01                  # s, tool sample period of the synthetic traces
SETTLE = 0.2               # s after the last reference sample

# Small variants of every path family (flat mirror), 4 s per pass.
FAMILIES = {
    'line': {},
    'arc': {},
    'arc_two_turns': {'arc.sweep': 4.0 * math.pi},     # closed, runs over itself
    'spiral': {'spiral.turns': 1.25},
    'raster': {'mirror_diameter': 0.1},
    'concentric': {'mirror_diameter': 0.1},
    'archimedean': {'mirror_diameter': 0.1},
    'ellipse': {},
    'lissajous': {},
    'rose': {},
}
CLOSED = {'arc', 'arc_two_turns', 'ellipse', 'lissajous', 'rose', 'csv_closed'}


def _waypoints_file(tmp_path, closed):
    """A CSV loop around the origin (closed: first point repeated at the end)."""
    angle = np.linspace(0.0, 2.0 * math.pi, 9)[:-1]
    xy = np.stack([0.08 * np.cos(angle) + 0.01 * np.cos(3 * angle),
                   0.05 * np.sin(angle)], axis=1)
    if closed:
        xy = np.vstack([xy, xy[:1]])
    else:
        xy = xy[:6]
    name = tmp_path / ('loop.csv' if closed else 'open.csv')
    np.savetxt(name, xy, delimiter=',', header='x,y', comments='')
    return 'csv:%s' % name


def _plan(family, tmp_path, timing, passes):
    overrides = {'duration': 4.0, 'passes': passes, 'pass_dwell': 0.5}
    if timing == 'smooth':
        overrides.update(time_scaling='smooth', ramp_time=0.5)
    if family.startswith('csv'):
        return plan_trajectory(_waypoints_file(tmp_path, family == 'csv_closed'), **overrides)
    return plan_trajectory(family.split('_')[0], **dict(overrides, **FAMILIES[family]))


def _windows(task):
    """Pass windows of the reference, computed here from its path_parameters."""
    p = task.path_parameters
    if int(p.get('passes', 1)) > 1:
        return [tuple(w) for w in p['pass_windows']]
    return [(float(task.time[0]), float(task.time[-1]))]


def _pass_of(windows, t):
    """Half-open where passes meet, -1 between passes, len(windows) after the last."""
    out = np.full(t.shape, -1)
    for j, (a, b) in enumerate(windows):
        inside = (t >= a - 1e-9) & (t <= b + 1e-9)
        if j + 1 < len(windows):
            inside &= t < windows[j + 1][0] - 1e-9
        out[inside] = j
    out[t > windows[-1][1] + 1e-9] = len(windows)
    return out


def _progress_parameter(path, task, windows, t):
    """Native parameter of the planned point at times t (the planner's rule, T1/T2):
    sigma of the time scaling inside a pass, the end after the last pass, the start
    before the first and in the dwell between passes (at rest there)."""
    p = task.path_parameters
    scaling = make_time_scaling(p['time_scaling'], p['duration'], p['ramp_time'])
    sigma = np.zeros(t.shape)
    for a, b in windows:
        inside = (t >= a - 1e-12) & (t <= b + 1e-12)
        sigma[inside] = scaling.evaluate(t[inside] - a)[0]
    sigma[t > windows[-1][1]] = 1.0
    if p['timing'] == 'arc_length':
        return path.parameter_at(path.length * sigma)
    return path.u_start + (path.u_end - path.u_start) * sigma


def _offset(t):
    """Known signed normal offset, m: varies along the run, changes side every second."""
    return OFFSET * (0.55 + 0.45 * np.cos(5.0 * t)) * np.where(np.floor(t) % 2 == 0, 1, -1)


def _tool_run(task, t, tool, velocity=None):
    """RunData of a tool trace (K, 3) at times t (joints unused by the metric)."""
    zeros = np.zeros((t.size, 5))
    return RunData(run={'path': task.path_name, 'strategy': 'ff_ccc'}, task=task,
                   joints=None, time=t, position=zeros, velocity=zeros, effort=zeros,
                   tool_time=t, tool_position=tool,
                   tool_velocity=np.zeros((t.size, 3)) if velocity is None else velocity)


def _lagged_run(plan):
    """RunData of a tool LAG s behind the reference with the in-plane normal offset
    _offset(t) (and LIFTED where the tool is lifted); returns (data, u, expected)."""
    task, path = plan.samples, plan.path
    windows = _windows(task)
    t = np.round(np.arange(0.0, task.time[-1] + SETTLE, DT), 9)
    where = _pass_of(windows, t)
    lifted = where == -1
    u = _progress_parameter(path, task, windows, t - LAG)
    c, d1, _ = path.evaluate(u)
    w = path.surface_normal(u)
    normal = np.cross(w, d1)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    offset = np.where(lifted, LIFTED, _offset(t))
    tool = c + offset[:, None] * normal + 2e-5 * w        # 20 um along w: not in-plane
    return _tool_run(task, t, tool), u, np.where(lifted, np.nan, np.abs(offset))


def _local_polyline_distance(path, points, u, half_length=5e-4, count=101):
    """In-plane (X-Y, flat mirror) distance of points (M, 3) to the polyline of `count`
    curve samples over about +-half_length of arc length around their own parameter u
    (M,), wrapping across a closed path's seam. Returns (distance (M,), bound): the
    polyline is within h^2 kappa_max / 8 of the curve (h its longest chord)."""
    speed = path.speed(u)
    span = path.u_end - path.u_start
    uu = u[:, None] + (half_length / speed)[:, None] * np.linspace(-1.0, 1.0, count)[None, :]
    if path.closed:
        uu = path.u_start + np.mod(uu - path.u_start, span)
    else:
        uu = np.clip(uu, path.u_start, path.u_end)
    q = path.point(uu.ravel()).reshape(uu.shape + (3,))[..., :2]
    a, b = q[:, :-1], q[:, 1:]
    ab = b - a
    ap = points[:, None, :2] - a
    length2 = np.sum(ab * ab, axis=-1)
    x = np.clip(np.sum(ap * ab, axis=-1) / np.where(length2 > 0, length2, 1.0), 0.0, 1.0)
    distance = np.min(np.linalg.norm(ap - x[..., None] * ab, axis=-1), axis=1)
    kappa = path.frames(np.linspace(path.u_start, path.u_end, 20001)).curvature.max()
    return distance, float(np.max(length2)) * kappa / 8.0 + 1e-13


@pytest.mark.parametrize('passes', [1, 2])
@pytest.mark.parametrize('timing', ['constant', 'smooth'])
@pytest.mark.parametrize('family', list(FAMILIES) + ['csv_open', 'csv_closed'])
def test_lagged_tool_with_a_known_offset(tmp_path, family, timing, passes):
    plan = _plan(family, tmp_path, timing, passes)
    assert plan.path.closed == (family in CLOSED)
    data, u, expected = _lagged_run(plan)
    in_plane, spatial, _ = metrics.contour_errors(data)
    measured = ~np.isnan(expected)
    np.testing.assert_array_equal(np.isnan(in_plane), ~measured)    # lifted: not measured
    # the exact answer is the offset: lag along the path is no contour error, at the
    # path's ends, its seam and the pass boundaries too
    np.testing.assert_allclose(in_plane[measured], expected[measured], rtol=0, atol=1e-11)
    np.testing.assert_allclose(spatial[measured], np.hypot(expected[measured], 2e-5),
                               rtol=0, atol=1e-11)
    # an independent exact distance: a dense polyline of the curve around the tool's
    # own parameter (not the metric's window)
    exact, bound = _local_polyline_distance(plan.path, data.tool_position[measured],
                                            u[measured])
    assert np.all(np.abs(in_plane[measured] - exact) <= bound)
    # the figures: the motion (each sample in one pass), the settle apart
    windows = _windows(plan.samples)
    where = _pass_of(windows, data.tool_time)
    m = metrics.run_metrics(data)
    motion = (where >= 0) & (where < len(windows))
    assert m['max_contour_error_mm'] == pytest.approx(expected[motion].max() * 1e3, abs=1e-8)
    assert m['rms_contour_error_mm'] == pytest.approx(
        np.sqrt(np.mean(expected[motion] ** 2)) * 1e3, abs=1e-8)
    settle = where == len(windows)
    assert m['settle_max_contour_error_mm'] == pytest.approx(
        expected[settle].max() * 1e3, abs=1e-8)
    per_pass = m.get('passes', [])
    assert len(per_pass) == (passes if passes > 1 else 0)
    for j, entry in enumerate(per_pass):
        assert entry['max_contour_error_mm'] == pytest.approx(
            expected[where == j].max() * 1e3, abs=1e-8)


def test_the_metric_progress_is_the_reference(tmp_path):
    """The planned progress the metric centres its window on is the reference itself: at
    the reference's own sample times, every family, both timings, multi-pass."""
    for family in list(FAMILIES) + ['csv_closed']:
        for timing in ('constant', 'smooth'):
            plan = _plan(family, tmp_path, timing, 2)
            task, path = plan.samples, plan.path
            t = task.time
            passes = pass_of_samples(metrics.motion_windows(task), t)
            measured = passes >= 0
            s = metrics.reference_progress(task, path, t[measured], passes[measured])
            u = path.parameter_at(s)
            np.testing.assert_allclose(path.point(u), task.position[measured], rtol=0,
                                       atol=2e-7)


def test_pass_of_samples_puts_every_sample_in_one_pass():
    t = np.round(np.arange(0.0, 6.3, 0.001), 9)
    closed = [(0.0, 2.0), (2.0, 4.0), (4.0, 6.0)]
    where = pass_of_samples(closed, t)
    assert where[t == 2.0][0] == 1 and where[t == 4.0][0] == 2 and where[t == 6.0][0] == 2
    np.testing.assert_array_equal(np.bincount(where[where < 3]), [2000, 2000, 2001])
    assert np.all(where[t > 6.0 + 1e-9] == 3) and np.all(where >= 0)
    opened = [(0.0, 2.0), (3.0, 5.0)]
    where = pass_of_samples(opened, np.round(np.arange(0.0, 5.5, 0.001), 9))
    assert where[2000] == 0 and where[2001] == -1 and where[3000] == 1 and where[5000] == 1
    assert where[5001] == 2


def test_overshoot_beyond_an_open_end_is_measured_to_the_end_point():
    """Open path (line): a tool past the end point (M10: the path ends there) is at its
    distance from the end point; a lagging one is at its distance from the line."""
    plan = plan_trajectory('line', duration=2.0, **{'line.end_x': -0.25})
    task, path = plan.samples, plan.path
    t = np.round(np.arange(0.0, 2.3, 0.001), 9)
    reference, velocity = metrics.reference_at(task, t)
    tool = reference.copy()
    beyond = t > 2.0
    tool[beyond, 0] += 10e-6 * np.minimum((t[beyond] - 2.0) / 0.1, 1.0)   # 10 um past
    tool[:, 1] += 3e-6
    m = metrics.run_metrics(_tool_run(task, t, tool, velocity))
    assert m['max_contour_error_mm'] == pytest.approx(3e-3, rel=1e-9)
    assert m['settle_max_contour_error_mm'] == pytest.approx(math.hypot(10, 3) * 1e-3, rel=1e-9)
    assert path.continuations() == (None, None)


def test_concentric_path_goes_on_along_its_last_circle():
    """The concentric tool path ends where its last circle began: a tool past the end,
    on that circle, is on the path (distance 0), not at its distance from the end point."""
    plan = plan_trajectory('concentric', mirror_diameter=0.1, duration=4.0)
    path = plan.path
    before, after = path.continuations()
    assert before is None and not path.closed
    u_join = float(path.parameter_at(after)[0])
    assert u_join == pytest.approx(2.0 * math.pi * (len(path.curve.radii) - 1), abs=1e-9)
    past = path.point(np.array([u_join + 0.02]))            # 1 mm along the last circle
    near = path.nearest_along(past, np.array([path.length]), 0.005)
    assert float(near.distance[0]) < 1e-12
    assert float(near.parameter[0]) == pytest.approx(u_join + 0.02, abs=1e-9)


def test_nearest_along_wraps_across_a_closed_seam():
    """On the full circle the window around the reference at the end (s = L) reaches the
    start: a point just past the seam is at its exact distance, found either side."""
    path = plan_trajectory('arc').path
    for u_true in (1e-4, 2e-3, path.u_end - 2e-3):
        for s_centre in (0.0, path.length):
            c = path.point(np.array([u_true]))[0]
            radial = c[:2] / np.linalg.norm(c[:2])
            point = c + np.array([*(7e-6 * radial), 0.0])
            near = path.nearest_along(point, s_centre, 0.01)
            assert float(near.distance) == pytest.approx(7e-6, abs=1e-14)
    # the old question, nearest(near=end, window), wraps too
    point = path.point(np.array([1e-3])) + [0.0, -5e-6, 0.0]     # 5 um outward at (0, -R)
    near = path.nearest(point, near=np.array([path.u_end]), window=0.01)
    exact = np.hypot(point[0, 0], point[0, 1]) - 0.2
    assert float(near.distance[0]) == pytest.approx(exact, abs=1e-14)
    assert float(near.parameter[0]) == pytest.approx(1e-3, abs=1e-6)


def test_nearest_along_in_blocks_equals_one_query(monkeypatch):
    import dataclasses
    import ompr_contour_ctrl.core.trajectories.path as path_module
    path = plan_trajectory('arc').path
    u = np.linspace(path.u_start, path.u_end, 3000)
    rng = np.random.default_rng(5)
    points = path.point(u) + rng.normal(scale=1e-4, size=(3000, 3))
    s = path.arc_length(u)
    window = rng.uniform(1e-3, 0.02, 3000)
    whole = path.nearest_along(points, s, window)
    monkeypatch.setattr(path_module, '_ALONG_CANDIDATES', 5000)
    blocked = path.nearest_along(points, s, window)
    for field in dataclasses.fields(path_module.NearestPoint):
        np.testing.assert_allclose(getattr(blocked, field.name), getattr(whole, field.name),
                                   rtol=0.0, atol=1e-12)
    assert path.nearest_along(points[:0], s[:0], 0.01).distance.shape == (0,)


# -- real runs (batch mode) ----------------------------------------------------------------

def _circle_distance(data):
    """Exact in-plane distance to the R 200 mm circle about the mirror axis, m."""
    return np.abs(np.hypot(data.tool_position[:, 0], data.tool_position[:, 1]) - 0.2)


@pytest.fixture(scope='module')
def constant_arc():
    """`batch --path arc --strategy ff_ccc` (constant timing, 20 s): issue 14's case."""
    return run_batch('arc', 'ff_ccc')


def test_constant_timing_arc_is_measured_to_the_circle(constant_arc):
    data = constant_arc
    in_plane, _, _ = metrics.contour_errors(data)
    np.testing.assert_allclose(in_plane, _circle_distance(data), rtol=0, atol=1e-12)
    m = metrics.run_metrics(data)
    exact = _circle_distance(data)
    motion = data.tool_time <= 20.0 + 1e-9
    assert m['max_contour_error_mm'] == pytest.approx(exact[motion].max() * 1e3, rel=1e-9)
    assert 0.0025 < m['max_contour_error_mm'] < 0.0031        # was 0.1827 (the lag at the end)
    k = int(np.argmin(np.abs(data.tool_time - 20.006)))        # the old spike
    assert in_plane[k] < 2e-6
    assert m['settle_max_contour_error_mm'] == pytest.approx(exact[~motion].max() * 1e3,
                                                             rel=1e-9)


def test_ilc_passes_of_the_constant_arc():
    """`batch --path arc --strategy ff_ccc_ilc --passes 3`: 2.83 / 1.75 / 0.53 um and a
    settle of 1.0 um (was 31.45 / 31.45 / 9.44 um and 211 um), pass boundaries counted
    once (the shared sample in the later pass)."""
    data = run_batch('arc', 'ff_ccc_ilc', path_parameters={'passes': 3})
    exact = _circle_distance(data)
    m = metrics.run_metrics(data)
    t = data.tool_time
    windows = _windows(data.task)
    where = _pass_of(windows, t)
    got = [p['max_contour_error_mm'] * 1e3 for p in m['passes']]
    want = [exact[where == j].max() * 1e6 for j in range(3)]
    np.testing.assert_allclose(got, want, rtol=1e-9)
    np.testing.assert_allclose(got, [2.83, 1.75, 0.53], atol=0.01)
    assert m['settle_max_contour_error_mm'] * 1e3 == pytest.approx(exact[where == 3].max()
                                                                   * 1e6, rel=1e-9)
    assert 0.9 < m['settle_max_contour_error_mm'] * 1e3 < 1.1
    assert m['max_contour_error_mm'] == pytest.approx(max(got) * 1e-3, rel=1e-12)


def test_closed_csv_loop_run(tmp_path):
    """A closed CSV loop (periodic spline), ff_ccc at constant speed: every sample at its
    exact distance (dense polyline of the curve), the end at the loop's start too."""
    path_name = _waypoints_file(tmp_path, closed=True)
    data = run_batch(path_name, 'ff_ccc', path_parameters={'duration': 4.0})
    plan = plan_trajectory(path_name, duration=4.0)
    path = plan.path
    assert path.closed and path.continuations() == (path.length, 0.0)
    in_plane, _, _ = metrics.contour_errors(data)
    u = path.nearest(data.tool_position).parameter           # global: the loop is simple
    exact, bound = _local_polyline_distance(path, data.tool_position, u)
    assert np.all(np.abs(in_plane - exact) <= bound)
    # at the end the reference waits at the loop's start while the tool still lags:
    # the lag is no contour error
    reference, _ = metrics.reference_at(plan.samples, data.tool_time)
    k = int(np.argmin(np.abs(data.tool_time - 4.0)))
    lag = np.linalg.norm(data.tool_position[k] - reference[k])
    assert in_plane[k] < 0.05 * lag
