"""Multi-pass trajectories: `passes` passes of the same path in one reference.

Mirror polishing runs the same tool path many times. With `passes` N > 1 the planner
repeats the single-pass trajectory (the same samples, shifted in time):

- closed path (the pass ends where it starts with the same velocity and acceleration, e.g.
  the full arc): the passes follow each other directly; the last sample of a pass is the
  first of the next;
- open path (line, spiral, Fig. 4 tool paths, ...): after each pass but the last, a return
  move from the end point back to the start point (a straight chord in X-Y lifted onto the
  mirror surface, septic smoothstep in time: velocity, acceleration and jerk zero at both
  ends; the tool is lifted conceptually, the move is not part of any metric), then a dwell
  at rest at the start point, then the next pass.

The return move takes max(RETURN_MIN_DURATION, 35/16 * chord / return_speed) (its peak
speed is return_speed; 35/16 is the septic smoothstep's peak slope), the dwell
`pass_dwell`, both rounded up to whole sample periods (an open path gets at least one
sample period between passes).

`pass_windows` (s, [start, end] of each pass in the run's time) and the single-pass
parameters stay in the task reference's path_parameters, so that path_from_parameters
rebuilds the exact single-pass path and the metrics can be computed per pass.
"""

import math

import numpy as np

from ompr_kinematics.core.samples import TaskSamples

from ..frenet import frenet_frames

RETURN_MIN_DURATION = 1.0     # s, shortest return move (bounds its acceleration)
SEPTIC_PEAK_SLOPE = 35.0 / 16.0
CLOSED_POSITION_TOLERANCE = 1e-7      # m
CLOSED_RATE_TOLERANCE = 1e-6          # relative to the pass's largest |v| and |a|


def septic(tau):
    """Septic smoothstep s(tau) on [0, 1] and its first two derivatives (in tau):
    s = 35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7; s', s'', s''' vanish at both ends."""
    tau = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    t2 = tau * tau
    t3 = t2 * tau
    t4 = t2 * t2
    s = t4 * (35.0 - 84.0 * tau + 70.0 * t2 - 20.0 * t3)
    ds = 140.0 * t3 * (1.0 - tau) ** 3
    dds = 420.0 * t2 * (1.0 - tau) ** 2 * (1.0 - 2.0 * tau)
    return s, ds, dds


def is_closed(samples: TaskSamples) -> bool:
    """Whether the pass ends in the state it starts in (position, velocity, acceleration)."""
    p, v, a = samples.position, samples.velocity, samples.acceleration
    vmax = float(np.max(np.linalg.norm(v, axis=1))) if v.size else 0.0
    amax = float(np.max(np.linalg.norm(a, axis=1))) if a.size else 0.0
    return bool(np.linalg.norm(p[-1] - p[0]) <= CLOSED_POSITION_TOLERANCE
                and np.linalg.norm(v[-1] - v[0]) <= CLOSED_RATE_TOLERANCE * max(vmax, 1e-3)
                and np.linalg.norm(a[-1] - a[0]) <= CLOSED_RATE_TOLERANCE * max(amax, 1e-3))


def _whole_periods(duration, dt):
    """Number of sample periods >= duration (with a small tolerance for rounding)."""
    return int(math.ceil(duration / dt - 1e-9)) if duration > 0.0 else 0


def return_move(start, end, surface, duration, times):
    """Positions, velocities, accelerations (M, 3) and Frenet frames of the return move
    from `start` to `end` (world points on the surface) at `times` (s from its start):
    a straight chord in X-Y, z on the surface, septic smoothstep over `duration`."""
    chord = np.asarray(end, float)[:2] - np.asarray(start, float)[:2]
    s, ds, dds = septic(np.asarray(times, float) / duration)
    rate, accel = ds / duration, dds / (duration * duration)
    xy = start[:2] + s[:, None] * chord
    x, y = xy[:, 0], xy[:, 1]
    z = surface.height(x, y)
    fx, fy = surface.gradient(x, y)
    fxx, fxy, fyy = surface.hessian(x, y)
    # geometric derivatives in the chord parameter sigma (for the frames) ...
    dx, dy = np.full(x.shape, chord[0]), np.full(x.shape, chord[1])
    d1 = np.stack([dx, dy, fx * dx + fy * dy], axis=-1)
    d2 = np.stack([0.0 * x, 0.0 * x, fxx * dx * dx + 2.0 * fxy * dx * dy + fyy * dy * dy],
                  axis=-1)
    # ... and in time (chain rule)
    position = np.stack([x, y, z], axis=-1)
    velocity = d1 * rate[:, None]
    acceleration = d2 * (rate * rate)[:, None] + d1 * accel[:, None]
    w = surface.normal(x, y)
    frames = frenet_frames(d1, d2, w)
    return position, velocity, acceleration, frames, w


def repeat_passes(single: TaskSamples, path, passes, pass_dwell, return_speed):
    """(TaskSamples of `passes` passes, layout dict) from the single-pass samples.

    The layout dict goes into path_parameters: passes, pass_windows [[start, end], ...] (s),
    pass_duration, closed_path, return_duration, dwell_duration, cycle_duration (pass
    start to next pass start) and total_duration.
    """
    passes = int(passes)
    dt = single.sample_period
    count = single.sample_count
    pass_duration = float(single.time[-1] - single.time[0])
    closed = is_closed(single)
    fields = ('position', 'velocity', 'acceleration', 'tangent', 'normal', 'binormal',
              'surface_normal')
    if closed:
        gap_return = gap_dwell = 0
        gap = None
    else:
        start, end = single.position[0], single.position[-1]
        chord = float(np.linalg.norm(end[:2] - start[:2]))
        gap_return = 0 if chord <= CLOSED_POSITION_TOLERANCE else _whole_periods(
            max(RETURN_MIN_DURATION, SEPTIC_PEAK_SLOPE * chord / return_speed), dt)
        gap_dwell = _whole_periods(pass_dwell, dt)
        if gap_return + gap_dwell == 0:
            gap_dwell = 1
        # the samples strictly between a pass end and the next pass start
        inner = np.arange(1, gap_return + gap_dwell)
        gap = {name: np.empty((inner.size, 3)) for name in fields}
        gap['curvature_radius'] = np.empty(inner.size)
        moving = inner < gap_return
        if gap_return:
            tr = gap_return * dt
            p, v, a, frames, w = return_move(end, start, path.surface, tr, inner[moving] * dt)
            for name, value in (('position', p), ('velocity', v), ('acceleration', a),
                                ('tangent', frames.tangent), ('normal', frames.normal),
                                ('binormal', frames.binormal), ('surface_normal', w)):
                gap[name][moving] = value
            gap['curvature_radius'][moving] = frames.curvature_radius
        rest = ~moving                          # the dwell: at rest at the start point, the
        for name in fields:                     # pass start's frame
            gap[name][rest] = getattr(single, name)[0]
        gap['velocity'][rest] = 0.0
        gap['acceleration'][rest] = 0.0
        gap['curvature_radius'][rest] = single.curvature_radius[0]
    parts = {name: [] for name in fields + ('curvature_radius',)}
    windows = []
    index = 0                                   # sample index of the current pass start
    for j in range(passes):
        first = 0 if (j == 0 or not closed) else 1
        for name in parts:
            parts[name].append(getattr(single, name)[first:])
        windows.append([index * dt, (index + count - 1) * dt])
        index += count - 1
        if j + 1 < passes:
            if not closed:
                for name in parts:
                    parts[name].append(gap[name])
                index += gap_return + gap_dwell
    arrays = {name: np.concatenate(value, axis=0) for name, value in parts.items()}
    total = arrays['position'].shape[0]
    time = single.time[0] + dt * np.arange(total)
    cycle = pass_duration + (gap_return + gap_dwell) * dt
    layout = {
        'passes': passes,
        'pass_windows': [[float(single.time[0] + a), float(single.time[0] + b)]
                         for a, b in windows],
        'pass_duration': pass_duration,
        'closed_path': closed,
        'return_duration': gap_return * dt,
        'dwell_duration': gap_dwell * dt,
        'cycle_duration': cycle,
        'total_duration': float(time[-1] - time[0]),
    }
    samples = TaskSamples(time=time, path_name=single.path_name,
                          path_parameters=dict(single.path_parameters), **arrays)
    return samples, layout


def pass_windows(parameters):
    """[(start, end), ...] s of the passes recorded in path_parameters, or None for a
    single-pass reference."""
    if not isinstance(parameters, dict):
        return None
    windows = parameters.get('pass_windows')
    if not windows or int(parameters.get('passes', 1)) <= 1:
        return None
    return [(float(a), float(b)) for a, b in windows]


def pass_of_samples(windows, times, tolerance=1e-9):
    """Which pass each time belongs to (int array like `times`), each sample to at most
    one: j inside pass j's window [a_j, b_j] except where the next pass starts, so that a
    closed path's shared boundary sample b_j = a_{j+1} is the next pass's first (windows
    half-open where passes meet); -1 before the first pass and between passes (an open
    path's return move and dwell); len(windows) after the last pass's end (the settle).

    windows: [(start, end), ...] s in time order (pass_windows); tolerance: s, of the
    window edges (sample times are whole control periods up to rounding).
    """
    t = np.asarray(times, dtype=float)
    out = np.full(t.shape, -1, dtype=int)
    for j, (a, b) in enumerate(windows):
        inside = (t >= a - tolerance) & (t <= b + tolerance)
        if j + 1 < len(windows):
            inside &= t < windows[j + 1][0] - tolerance
        out[inside] = j
    out[t > windows[-1][1] + tolerance] = len(windows)
    return out
