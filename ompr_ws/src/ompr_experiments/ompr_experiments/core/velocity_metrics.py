"""Velocity errors under several definitions, and the contour error the paper's own
method gives (the measured joints through the forward kinematics). Pure numpy.

The recorded velocities (/joint_states, /ompr/tool_twist) are means over the control
period that ends at their stamp (docs/assumptions.md P19), so the velocity error of a
recorded sample is taken against the reference's mean over the same period:
v_ref(t) = (S_ref(t) - S_ref(t - T)) / T (`tool_velocity_errors`, the figure of
`metrics.run_metrics`).

The paper (section 5) says only that "the displacement and velocity of five axes ... are
collected, and the position and velocity of the end execution point are calculated
through the forward kinematics model", with a sampling period of 20 ms (line, arc) and
40 ms (spiral), and reports the maximum velocity error in X and in Y. That leaves the
definition open; `velocity_error_definitions` computes the candidates (DEFINITIONS, each
with its reason) so that they can be set beside the paper's figures (docs/results.md).
`encoder_view` is the run seen the paper's way (its contour error too: the run_metrics
of that view).
"""

import numpy as np

from ompr_kinematics.core.robot import OmprRobot
from ompr_kinematics.core.robot_model import load_robot

from .metrics import reference_at

__all__ = ['DEFINITIONS', 'period_of', 'reference_mean_velocity', 'tool_velocity_errors',
           'encoder_view', 'velocity_error_definitions', 'data_interval']

# name -> what it measures. The paper computes the tool's position and velocity from the
# axes' measured data through the forward kinematics ("encoder"); the project's own figure
# uses the true tool ("true", a laser tracker's view). "interval" velocities are position
# differences over the paper's data interval (20 ms; 40 ms spiral), i.e. the velocity of
# its sampled positions (a 20 ms / 40 ms moving average); "steady" leaves out the smooth
# start and stop (ramp_time at each end, docs/assumptions.md A10), where the reference
# accelerates along the path; "speed" is the error of the speed |v| - |v_ref| in X-Y
# (a scalar: both columns).
DEFINITIONS = {
    'true_period': 'true tool velocity (mean over each 1 ms period) - reference, every '
                   "period (the project's figure, metrics.run_metrics)",
    'encoder_sampled': 'tool velocity from the measured joint positions and velocities '
                       'through the forward kinematics, sampled at the data interval, - '
                       "the reference's mean over the period (the paper's words, read "
                       'literally)',
    'encoder_interval': 'tool positions from the measured joints, differenced over the data '
                        'interval, - the reference\'s over the same interval',
    'true_interval': 'true tool positions differenced over the data interval - reference',
    'encoder_interval_steady': 'encoder_interval without the start and stop ramps',
    'encoder_interval_speed': 'speed error of encoder_interval',
    'encoder_interval_speed_steady': 'encoder_interval_speed without the ramps',
}


def period_of(data):
    """The control period T (s) of a run: 1 / control_rate of its description, else the
    median spacing of its tool samples."""
    rate = float(data.run.get('control_rate') or 0.0)
    if rate > 0.0:
        return round(1e9 / rate) * 1e-9
    return float(np.median(np.diff(np.asarray(data.tool_time, dtype=float))))


def reference_mean_velocity(task, times, period):
    """The reference tool velocity averaged over [t - period, t] for each t (N, 3), m/s,
    world: (S_ref(t) - S_ref(t - period)) / period; at the first sample of a run (t equal
    to the reference's start or before, where a recorded state has no previous period)
    the reference velocity at t.

    Parameters
    ----------
    task : TaskSamples
    times : (N,) array, s
    period : float, s
    """
    times = np.asarray(times, dtype=float)
    now, velocity = reference_at(task, times)
    before, _ = reference_at(task, times - period)
    out = (now - before) / period
    first = times <= float(task.time[0]) + 1e-12
    out[first] = velocity[first]
    return out


def tool_velocity_errors(data):
    """Recorded minus reference tool velocity (K, 3), m/s, world: each recorded twist (the
    mean over the period ending at its stamp) against the reference's mean over the same
    period (reference_mean_velocity)."""
    reference = reference_mean_velocity(data.task, data.tool_time, period_of(data))
    return np.asarray(data.tool_velocity, dtype=float) - reference


def data_interval(data):
    """The paper's data interval of a run: the task's sample period (20 ms for the paper's
    line and arc, 40 ms for its spiral, section 5)."""
    return float(data.task.sample_period)


def _robot(data, robot):
    if robot is not None:
        return robot
    return OmprRobot(load_robot(data.run.get('robot_file') or None))


def encoder_view(data, robot=None):
    """The run as the paper computes it (section 5: "the position and velocity of the end
    execution point are calculated through the forward kinematics model" from the axes'
    collected displacement and velocity): a RunData whose tool position and velocity
    (world) are the forward kinematics of the measured /joint_states, at their stamps."""
    import dataclasses
    machine = _robot(data, robot)
    q = np.asarray(data.position, dtype=float)
    pose = machine.forward(q)
    twist = machine.tool_velocity(q, np.asarray(data.velocity, dtype=float))
    return dataclasses.replace(data, tool_time=np.asarray(data.time, dtype=float).copy(),
                               tool_position=pose.position, tool_velocity=twist.velocity)


def _interval_samples(data, interval):
    """Indices of the tool samples on the data-interval grid (t = j * interval)."""
    t = np.asarray(data.tool_time, dtype=float)
    period = period_of(data)
    step = max(1, int(round(interval / period)))
    k = np.round((t - t[0]) / period).astype(np.int64)
    return np.flatnonzero(k % step == 0), step


def _in_motion(data, t):
    """Samples up to the last reference sample (the figures' rule, metrics M11)."""
    return t <= float(data.task.time[-1]) + 1e-9


def _steady(data, t):
    p = data.task.path_parameters or {}
    ramp = float(p.get('ramp_time', 0.0)) if p.get('time_scaling') == 'smooth' else 0.0
    t0, t1 = float(data.task.time[0]), float(data.task.time[-1])
    return (t >= t0 + ramp - 1e-9) & (t <= t1 - ramp + 1e-9)


def _interval_velocity(data, step):
    """(stamps (M,), velocity (M, 3), reference velocity (M, 3)) of the tool positions
    differenced over `step` periods, at the data-interval samples of the motion that have
    a sample `step` periods before."""
    t = np.asarray(data.tool_time, dtype=float)
    position = np.asarray(data.tool_position, dtype=float)
    period = period_of(data)
    k = np.round((t - t[0]) / period).astype(np.int64)
    at = {int(kk): i for i, kk in enumerate(k)}
    ends = [i for i in np.flatnonzero((k % step == 0) & _in_motion(data, t))
            if int(k[i]) - step in at]
    b = np.array(ends, dtype=np.int64)
    a = np.array([at[int(k[i]) - step] for i in ends], dtype=np.int64)
    span = (t[b] - t[a])[:, None]
    ref_now, _ = reference_at(data.task, t[b])
    ref_before, _ = reference_at(data.task, t[a])
    return t[b], (position[b] - position[a]) / span, (ref_now - ref_before) / span


def _speed(v, v_ref):
    e = np.linalg.norm(v[:, :2], axis=1) - np.linalg.norm(v_ref[:, :2], axis=1)
    return np.column_stack([e, e])


def velocity_error_definitions(data, interval=None, robot=None, view=None):
    """{definition: (max |error X|, max |error Y|) in mm/s} for the DEFINITIONS, over the
    motion (up to the last reference sample, as the project's figures, metrics M11).

    Parameters
    ----------
    data : RunData
    interval : float, optional
        The data interval, s (default: data_interval(data)).
    robot : OmprRobot, optional
        For the forward kinematics of the measured joints (default: the run's robot file).
    view : RunData, optional
        encoder_view(data) if already computed.
    """
    interval = data_interval(data) if interval is None else float(interval)
    step = max(1, int(round(interval / period_of(data))))
    view = encoder_view(data, robot) if view is None else view
    t = np.asarray(data.tool_time, dtype=float)
    out = {'true_period': tool_velocity_errors(data)[_in_motion(data, t)]}
    tv = np.asarray(view.tool_time, dtype=float)
    idx, _ = _interval_samples(view, interval)
    idx = idx[_in_motion(view, tv[idx])]
    reference = reference_mean_velocity(view.task, tv[idx], period_of(view))
    out['encoder_sampled'] = np.asarray(view.tool_velocity)[idx] - reference
    stamps, v, v_ref = _interval_velocity(view, step)
    steady = _steady(view, stamps)
    out['encoder_interval'] = v - v_ref
    _, v_true, v_true_ref = _interval_velocity(data, step)
    out['true_interval'] = v_true - v_true_ref
    out['encoder_interval_steady'] = out['encoder_interval'][steady]
    out['encoder_interval_speed'] = _speed(v, v_ref)
    out['encoder_interval_speed_steady'] = out['encoder_interval_speed'][steady]
    return {name: (float(np.abs(e[:, 0]).max() * 1e3) if e.size else float('nan'),
                   float(np.abs(e[:, 1]).max() * 1e3) if e.size else float('nan'))
            for name, e in out.items()}
