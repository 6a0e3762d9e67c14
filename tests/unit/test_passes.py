"""Multi-pass references (core/trajectories/passes.py) and per-pass metrics
(ompr_experiments.core.metrics: pass windows, lifted tool left out)."""

import math

import numpy as np
import pytest

from ompr_contour_ctrl.core.trajectories import (PathParameterError, build_trajectory,
                                                 pass_windows, path_from_parameters,
                                                 spec_from_parameters)
from ompr_contour_ctrl.core.trajectories.passes import SEPTIC_PEAK_SLOPE, septic
from ompr_experiments.core import metrics
from ompr_experiments.core.run_data import RunData

SMOOTH = {'time_scaling': 'smooth', 'ramp_time': 0.3}


def test_septic_smoothstep_ends_at_rest():
    s, ds, dds = septic(np.array([0.0, 0.5, 1.0]))
    np.testing.assert_allclose(s, [0.0, 0.5, 1.0], atol=1e-15)
    np.testing.assert_allclose(ds[[0, 2]], 0.0, atol=1e-15)
    np.testing.assert_allclose(dds[[0, 2]], 0.0, atol=1e-15)
    assert ds[1] == pytest.approx(SEPTIC_PEAK_SLOPE)      # the peak slope, at tau = 1/2
    tau = np.linspace(0.0, 1.0, 20001)
    s, ds, _ = septic(tau)
    np.testing.assert_allclose(np.gradient(s, tau), ds, atol=1e-6)
    assert ds.max() == pytest.approx(SEPTIC_PEAK_SLOPE, rel=1e-6)


def test_closed_path_passes_follow_each_other_continuously():
    """Full circle with a smooth start and stop: pass j+1 starts on pass j's last sample,
    no gap; positions, velocities, accelerations continuous; windows on whole samples."""
    single = build_trajectory('arc', duration=2.0, **{'arc.radius': 0.02}, **SMOOTH)
    multi = build_trajectory('arc', duration=2.0, passes=3, **{'arc.radius': 0.02}, **SMOOTH)
    n = single.sample_count
    assert multi.sample_count == 3 * (n - 1) + 1
    p = multi.path_parameters
    assert p['closed_path'] is True and p['passes'] == 3
    assert p['return_duration'] == 0.0 and p['dwell_duration'] == 0.0
    windows = pass_windows(p)
    dt = single.sample_period
    np.testing.assert_allclose(windows, [(0.0, 2.0), (2.0, 4.0), (4.0, 6.0)], atol=1e-12)
    for j, (a, b) in enumerate(windows):
        i0 = int(round(a / dt))
        np.testing.assert_allclose(multi.position[i0:i0 + n], single.position, atol=1e-15)
        np.testing.assert_allclose(multi.velocity[i0:i0 + n], single.velocity, atol=1e-15)
        np.testing.assert_allclose(multi.tangent[i0:i0 + n], single.tangent, atol=1e-15)
    # no jump anywhere: the largest sample-to-sample step is that of one pass
    step = np.linalg.norm(np.diff(multi.position, axis=0), axis=1).max()
    assert step <= np.linalg.norm(np.diff(single.position, axis=0), axis=1).max() + 1e-15
    np.testing.assert_allclose(multi.time, dt * np.arange(multi.sample_count), atol=1e-12)


def test_open_path_returns_at_rest_and_dwells_at_the_start():
    """Line: after each pass but the last, a return move that starts and ends at rest
    (septic: velocity and acceleration zero at both ends, peak speed return_speed), then
    a dwell at rest at the start point; the last pass ends the reference."""
    speed = 0.05
    single = build_trajectory('line', duration=2.0, **{'line.end_x': -0.30}, **SMOOTH)
    multi = build_trajectory('line', duration=2.0, passes=3, pass_dwell=0.2,
                             return_speed=speed, **{'line.end_x': -0.30}, **SMOOTH)
    p = multi.path_parameters
    assert p['closed_path'] is False
    dt = single.sample_period
    chord = 0.05
    expected = math.ceil(max(1.0, SEPTIC_PEAK_SLOPE * chord / speed) / dt - 1e-9) * dt
    assert p['return_duration'] == pytest.approx(expected)
    assert p['dwell_duration'] == pytest.approx(0.2)
    windows = pass_windows(p)
    assert len(windows) == 3
    start, end = single.position[0], single.position[-1]
    t = multi.time
    for j, (a, b) in enumerate(windows):
        inside = (t >= a - 1e-9) & (t <= b + 1e-9)
        np.testing.assert_allclose(multi.position[inside], single.position, atol=1e-15)
        if j + 1 < len(windows):
            gap = (t > b + 1e-9) & (t < windows[j + 1][0] - 1e-9)
            ret = gap & (t < b + p['return_duration'] - 1e-9)
            dwell = gap & ~ret
            v = np.linalg.norm(multi.velocity[ret], axis=1)
            assert v.max() <= speed * (1 + 1e-9)
            assert v.max() > 0.9 * speed * min(1.0, SEPTIC_PEAK_SLOPE * chord / speed
                                               / (p['return_duration']))
            # at rest at both ends of the return move: first and last gap samples slow
            assert v[0] < 1e-3 * speed and np.linalg.norm(multi.velocity[dwell], axis=1).max() \
                == 0.0
            np.testing.assert_allclose(multi.position[dwell], np.broadcast_to(
                start, (dwell.sum(), 3)), atol=1e-15)
            # the return runs on the chord, from the end point back to the start point
            xy = multi.position[ret][:, :2]
            assert np.all(np.diff(xy[:, 0]) <= 1e-15)          # -x: back toward the start
            np.testing.assert_allclose(xy[:, 1], end[1], atol=1e-12)
            assert np.linalg.norm(multi.position[ret][0] - end) < 1e-3 * chord
            # on the mirror surface (flat: z constant)
            np.testing.assert_allclose(multi.position[ret][:, 2], end[2], atol=1e-12)
    # the multi-pass parameters rebuild the one-pass path (metrics) and the whole plan
    path = path_from_parameters(multi.path_name, multi.path_parameters)
    assert path.length == pytest.approx(0.05, rel=1e-9)
    spec = spec_from_parameters(multi.path_name, multi.path_parameters)
    assert (spec.passes, spec.pass_dwell, spec.return_speed) == (3, 0.2, speed)


def test_bad_pass_parameters_are_refused():
    with pytest.raises(PathParameterError, match='passes'):
        build_trajectory('line', passes=0)
    with pytest.raises(PathParameterError, match='passes'):
        build_trajectory('line', passes=2.5)
    with pytest.raises(PathParameterError, match='return_speed'):
        build_trajectory('line', passes=2, return_speed=0.0)


def _synthetic_run(task, offsets_um):
    """A RunData whose tool follows the reference exactly except for a normal offset of
    offsets_um[j] in pass j (and 50 um, far off the path, wherever the tool is lifted)."""
    dt = 1e-3
    t = np.arange(0.0, task.time[-1] + 0.2, dt)
    position, velocity = metrics.reference_at(task, t)
    windows = pass_windows(task.path_parameters)
    tool = position.copy()
    tool[:, 1] += 50e-6                                      # line along x: normal is y
    for (a, b), value in zip(windows, offsets_um):
        inside = (t >= a - 1e-9) & (t <= b + 1e-9)
        tool[inside, 1] = position[inside, 1] + value * 1e-6
    after = t > windows[-1][1] + 1e-9
    tool[after, 1] = position[after, 1] + 0.5e-6
    zeros5 = np.zeros((t.size, 5))
    return RunData(run={'path': 'line', 'strategy': 'ff_ccc_ilc'}, task=task, joints=None,
                   time=t, position=zeros5, velocity=zeros5, effort=zeros5, tool_time=t,
                   tool_position=tool, tool_velocity=velocity)


def test_pass_metrics_measure_each_pass_and_leave_out_the_lifted_tool():
    task = build_trajectory('line', duration=1.0, passes=3, pass_dwell=0.1, return_speed=0.1,
                            **{'line.end_x': -0.33}, **SMOOTH)
    data = _synthetic_run(task, [3.0, 1.0, 0.25])
    per_pass = metrics.pass_metrics(data)
    assert [p['pass'] for p in per_pass] == [1, 2, 3]
    got = [p['max_contour_error_mm'] * 1e3 for p in per_pass]
    np.testing.assert_allclose(got, [3.0, 1.0, 0.25], rtol=1e-6)
    for p, value in zip(per_pass, [3.0, 1.0, 0.25]):
        assert p['rms_contour_error_mm'] * 1e3 == pytest.approx(value, rel=1e-6)
    in_plane, _, _ = metrics.contour_errors(data)
    lifted = ~metrics.contact_mask(data)
    assert lifted.sum() > 0 and np.all(np.isnan(in_plane[lifted]))
    m = metrics.run_metrics(data)
    # the 50 um of the lifted tool is not in the run's maximum; the settle after the last
    # pass (0.5 um, tool lifted too) is reported on its own
    assert m['max_contour_error_mm'] * 1e3 == pytest.approx(3.0, rel=1e-6)
    assert m['settle_max_contour_error_mm'] * 1e3 == pytest.approx(0.5, rel=1e-6)
    assert m['pass_count'] == 3 and len(m['passes']) == 3
    single = build_trajectory('line', duration=1.0, **{'line.end_x': -0.33}, **SMOOTH)
    assert metrics.pass_metrics(_single_run(single)) == []


def _single_run(task):
    t = np.arange(0.0, task.time[-1], 1e-3)
    position, velocity = metrics.reference_at(task, t)
    zeros5 = np.zeros((t.size, 5))
    return RunData(run={'path': 'line'}, task=task, joints=None, time=t, position=zeros5,
                   velocity=zeros5, effort=zeros5, tool_time=t, tool_position=position,
                   tool_velocity=velocity)


def test_a_shared_boundary_sample_is_counted_in_one_pass():
    """Closed path (full circle, passes back to back): the sample at a pass boundary
    belongs to the next pass only (M12), so a spike there is in that pass alone."""
    task = build_trajectory('arc', duration=2.0, passes=3, **{'arc.radius': 0.02}, **SMOOTH)
    t = np.round(np.arange(0.0, task.time[-1] + 0.1, 1e-3), 9)
    position, velocity = metrics.reference_at(task, t)
    radial = np.zeros_like(position)
    radial[:, :2] = position[:, :2] / np.linalg.norm(position[:, :2], axis=1, keepdims=True)
    offset = np.full(t.size, 1e-6)
    offset[np.argmin(np.abs(t - 2.0))] = 5e-6              # the boundary of passes 1 and 2
    zeros5 = np.zeros((t.size, 5))
    data = RunData(run={'path': 'arc'}, task=task, joints=None, time=t, position=zeros5,
                   velocity=zeros5, effort=zeros5, tool_time=t,
                   tool_position=position + offset[:, None] * radial, tool_velocity=velocity)
    per_pass = metrics.pass_metrics(data)
    np.testing.assert_allclose([p['max_contour_error_mm'] * 1e3 for p in per_pass],
                               [1.0, 5.0, 1.0], rtol=1e-4)
    counts = np.bincount(metrics.sample_passes(data)[metrics.contact_mask(data)])
    np.testing.assert_array_equal(counts, [2000, 2000, 2001, 99])
