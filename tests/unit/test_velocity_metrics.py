"""Velocity error definitions (core.velocity_metrics) against computations of their own:
the chord of a circle, the task's own samples differenced over the data interval, the
norms of the X-Y velocities."""

import math

import numpy as np
import pytest

from ompr_contour_ctrl.core.trajectories import build_trajectory
from ompr_experiments.core import velocity_metrics as vm
from ompr_experiments.core.batch import run_batch

ARC = {'arc.sweep': 2.0 * math.pi * 2.0 / 20.0, 'duration': 2.0, 'time_scaling': 'smooth',
       'ramp_time': 0.5}


@pytest.fixture(scope='module')
def run():
    return run_batch('arc', 'pid', path_parameters=ARC, settle_time=0.1)


def test_reference_mean_velocity_is_the_chord_over_the_period():
    task = build_trajectory('arc')                        # constant speed: R omega
    period = 1e-3
    times = np.linspace(1.0, 19.0, 7)
    mean = vm.reference_mean_velocity(task, times, period)
    omega = 2.0 * math.pi / 20.0
    chord = 2.0 * 0.2 * math.sin(omega * period / 2.0) / period
    assert np.allclose(np.linalg.norm(mean, axis=1), chord, rtol=1e-9)
    assert chord < 0.2 * omega                            # shorter than the arc's speed


def test_interval_definitions_against_the_task_samples(run):
    defs = vm.velocity_error_definitions(run)
    assert set(defs) == set(vm.DEFINITIONS)
    interval = 0.02
    assert vm.data_interval(run) == pytest.approx(interval)
    task = run.task
    steps = np.round(run.tool_time / 1e-3).astype(int)
    index = {k: i for i, k in enumerate(steps)}
    # the reference sampled on the 20 ms grid is the task's own samples
    ends = [j for j in range(1, task.sample_count)]
    a = [index[round(task.time[j - 1] / 1e-3)] for j in ends]
    b = [index[round(task.time[j] / 1e-3)] for j in ends]
    v = (run.tool_position[b] - run.tool_position[a]) / interval
    v_ref = np.diff(task.position, axis=0) / interval
    error = np.abs(v - v_ref).max(axis=0) * 1e3
    assert defs['true_interval'][0] == pytest.approx(error[0], rel=1e-6)
    assert defs['true_interval'][1] == pytest.approx(error[1], rel=1e-6)
    # a rigid plant with exact encoders: the paper's method sees the true tool
    assert defs['encoder_interval'] == pytest.approx(defs['true_interval'], rel=1e-7)
    speed = np.abs(np.linalg.norm(v[:, :2], axis=1) - np.linalg.norm(v_ref[:, :2], axis=1))
    assert defs['encoder_interval_speed'][0] >= speed.max() * 1e3 * (1 - 1e-6)
    # the steady part leaves the start and stop ramps (0.5 s each) out
    t = task.time[ends]
    steady = (t >= 0.5 - 1e-9) & (t <= 1.5 + 1e-9)
    assert defs['encoder_interval_steady'][0] == pytest.approx(
        np.abs(v - v_ref)[steady, 0].max() * 1e3, rel=1e-6)
    assert defs['encoder_interval_speed_steady'][0] == pytest.approx(
        speed[steady].max() * 1e3, rel=1e-6)
    # sampling at 20 ms keeps a subset of the 1 ms samples; the figures cover the motion
    assert defs['encoder_sampled'][0] <= defs['true_period'][0] * (1 + 1e-6) + 1e-9
    from ompr_experiments.core.metrics import run_metrics
    assert defs['true_period'][0] == pytest.approx(run_metrics(run)['max_velocity_error_x_mm_s'],
                                                   rel=1e-12)


def test_the_papers_view_follows_the_joint_states_when_tool_samples_are_missing(run):
    """A graph bag may miss a few tool poses (the recorder is off the critical path):
    the encoder view is on the joint states' own stamps."""
    import dataclasses
    keep = np.ones(run.tool_time.size, dtype=bool)
    keep[[100, 500, 900]] = False
    holed = dataclasses.replace(run, tool_time=run.tool_time[keep],
                                tool_position=run.tool_position[keep],
                                tool_velocity=run.tool_velocity[keep])
    view = vm.encoder_view(holed)
    assert view.tool_time.size == run.time.size
    assert np.abs(view.tool_position - run.tool_position).max() < 1e-11   # rounding of FK
    defs = vm.velocity_error_definitions(holed, view=view)
    assert all(np.isfinite(v).all() for v in defs.values())
