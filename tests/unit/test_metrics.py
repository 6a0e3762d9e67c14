"""Run metrics from recorded signals: known tool deviations give known contour and
velocity errors (in the surface tangent plane and in 3-D)."""

import numpy as np
import pytest

from ompr_contour_ctrl.core.trajectories import build_trajectory
from ompr_experiments.core.metrics import reference_at, run_metrics
from ompr_experiments.core.run_data import RunData


def _run(task, position, velocity, time):
    zeros = np.zeros((time.size, 5))
    return RunData(run={'path': task.path_name, 'strategy': 'pid', 'control_rate': 1000.0},
                   task=task, joints=None,
                   time=time, position=zeros, velocity=zeros, effort=zeros, tool_time=time,
                   tool_position=position, tool_velocity=velocity)


def test_radial_and_vertical_offsets_on_the_arc():
    task = build_trajectory('arc')
    time = np.arange(0.0, 20.0, 0.001)
    reference, velocity = reference_at(task, time)
    radial = reference[:, :2] / np.linalg.norm(reference[:, :2], axis=1, keepdims=True)
    offset = 1e-4 * (1.0 + np.sin(time))                  # 0 .. 0.2 mm outward
    actual = reference.copy()
    actual[:, :2] += radial * offset[:, None]
    actual[:, 2] += 5e-5                                  # 0.05 mm in Z: not in-plane
    dv = np.zeros_like(velocity)
    dv[:, 0] = 2e-5 * np.cos(time)                        # 0.02 mm/s in X
    dv[:, 1] = -3e-5                                      # 0.03 mm/s in Y
    # a recorded twist is the mean over the period ending at its stamp (P19)
    mean = (reference - reference_at(task, time - 0.001)[0]) / 0.001
    mean[0] = velocity[0]
    m = run_metrics(_run(task, actual, mean + dv, time))
    assert m['max_contour_error_mm'] == pytest.approx(offset.max() * 1e3, rel=1e-6)
    assert m['rms_contour_error_mm'] == pytest.approx(np.sqrt(np.mean(offset ** 2)) * 1e3,
                                                      rel=1e-6)
    assert m['max_contour_error_3d_mm'] == pytest.approx(
        np.hypot(offset, 5e-5).max() * 1e3, rel=1e-6)
    assert m['max_velocity_error_x_mm_s'] == pytest.approx(0.02, rel=1e-6)
    assert m['max_velocity_error_y_mm_s'] == pytest.approx(0.03, rel=1e-6)
    assert m['duration_s'] == pytest.approx(time[-1])


def test_lag_along_the_path_is_no_contour_error():
    task = build_trajectory('line')
    time = np.arange(0.0, 20.0, 0.001)
    lagged, _ = reference_at(task, np.clip(time - 0.05, 0.0, None))   # 50 ms behind
    _, velocity = reference_at(task, time)
    m = run_metrics(_run(task, lagged, velocity, time))
    assert m['max_contour_error_mm'] < 1e-9


def test_the_settle_is_reported_apart_for_a_single_pass_run():
    """One rule for single- and multi-pass runs (M11): the figures cover the motion, the
    settle after the last reference sample is settle_max_contour_error_mm."""
    task = build_trajectory('line', duration=2.0, **{'line.end_x': -0.25})
    time = np.round(np.arange(0.0, 2.5, 0.001), 9)
    reference, velocity = reference_at(task, time)
    actual = reference.copy()
    settle = time > 2.0 + 1e-9
    actual[:, 1] += np.where(settle, 7e-6, 2e-6)          # line along X: Y is the normal
    m = run_metrics(_run(task, actual, velocity, time))
    assert m['max_contour_error_mm'] == pytest.approx(2e-3, rel=1e-9)
    assert m['rms_contour_error_mm'] == pytest.approx(2e-3, rel=1e-9)
    assert m['settle_max_contour_error_mm'] == pytest.approx(7e-3, rel=1e-9)
    assert 'passes' not in m



def test_a_run_cache_builds_the_exact_path_once_and_keeps_the_last_few():
    from ompr_experiments.core.run_cache import DIRECT, RunCache
    cache = RunCache(plans_kept=3)
    arcs = [build_trajectory('arc', duration=1.0, **{'arc.radius': 0.1 + 0.01 * i})
            for i in range(4)]
    first = cache.path(arcs[0].path_name, arcs[0].path_parameters)
    again = build_trajectory('arc', duration=1.0, **{'arc.radius': 0.1})
    assert cache.path(again.path_name, again.path_parameters) is first  # however sampled
    assert first.length == pytest.approx(2 * np.pi * 0.1, rel=1e-9)    # the full circle
    for task in arcs[1:]:
        path = cache.path(task.path_name, task.path_parameters)
        assert path is not first
        assert path.length == pytest.approx(
            2 * np.pi * task.path_parameters['geometry']['radius'], rel=1e-9)
    assert cache.path(arcs[0].path_name, arcs[0].path_parameters) is not first   # dropped
    assert DIRECT.path(arcs[1].path_name, arcs[1].path_parameters) is not \
        DIRECT.path(arcs[1].path_name, arcs[1].path_parameters)             # plain building
    time = np.arange(0.0, 1.0, 0.001)                     # a kept path measures the same
    reference, velocity = reference_at(arcs[1], time)
    reference[:, :2] *= 1.0 + 1e-3 * np.sin(time)[:, None]
    run = _run(arcs[1], reference, velocity, time)
    assert run_metrics(run, cache=cache) == run_metrics(run) == run_metrics(run, cache=cache)
