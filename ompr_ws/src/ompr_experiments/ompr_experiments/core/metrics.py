"""The paper's figures of merit from a run's recorded signals (RunData), independent of
the controller's own estimate: the true tool points against the exact reference path.

- contour error: distance from each true tool point to the nearest point of the nearby
  piece of the exact path; `max/rms_contour_error_mm` in the surface tangent plane (A9:
  X-Y for the flat mirror, what section 5 measures), `..._3d_mm` in space;
- velocity error: true tool velocity minus the reference velocity at the same time,
  per world axis; `max_velocity_error_x/y_mm_s` (Figs. 13, 16, 19).

A multi-pass run (planner `passes` > 1) is measured where the tool is on the mirror: inside
the pass windows of its path_parameters (the return moves and dwells between passes, tool
lifted, are left out; so is the settle after the last pass, where the tool is lifted too,
M8: `settle_max_contour_error_mm` reports it separately). `passes` then lists the same
figures per pass, over each pass window.
"""

import numpy as np

from ompr_contour_ctrl.core.reference_interpolation import QuinticReference
from ompr_contour_ctrl.core.trajectories import pass_windows, path_from_parameters

NEARBY_WINDOW = 0.02     # m of arc length around the reference point searched for the nearest
_EDGE = 1e-9             # s, tolerance of the window edges
_MIN_WINDOW = 1e-3       # m, smallest arc-length window of the nearest-point search


def reference_at(task, times):
    """Reference tool position and velocity (N, 3) at `times`, interpolated exactly enough
    (quintic in position, velocity and acceleration) from the task samples."""
    ref = QuinticReference(task.time, task.position, task.velocity, task.acceleration)
    times = np.asarray(times, dtype=float)
    x = (times - ref.t0) / ref.h
    before, after = x < 0.0, x > ref.segments
    i = np.clip(np.floor(x).astype(int), 0, ref.segments - 1)
    s = np.clip(x - i, 0.0, 1.0)[:, None]
    c = ref._coefficients[i]                               # (N, 6, 3m)
    powers = np.concatenate([np.ones_like(s), s, s ** 2, s ** 3, s ** 4, s ** 5], axis=1)
    out = np.einsum('nj,njk->nk', powers, c)
    m = ref._m
    position, velocity = out[:, :m].copy(), out[:, m:2 * m].copy()
    position[before], velocity[before] = ref.start_position, 0.0
    position[after], velocity[after] = ref.end_position, 0.0
    return position, velocity


def contact_mask(data):
    """Samples of data.tool_time where the tool is on the mirror: all of them, or for a
    multi-pass run the pass windows and the settle after the last pass."""
    t = np.asarray(data.tool_time, dtype=float)
    windows = pass_windows(data.task.path_parameters)
    if windows is None:
        return np.ones(t.shape, dtype=bool)
    mask = t >= windows[-1][1] - _EDGE
    for a, b in windows:
        mask |= (t >= a - _EDGE) & (t <= b + _EDGE)
    return mask


def contour_errors(data):
    """(in-plane distance (K,), 3-D distance (K,), reference positions (K, 3)), m. For a
    multi-pass run the distances are NaN where the tool is lifted (contact_mask)."""
    path = path_from_parameters(data.task.path_name, data.task.path_parameters)
    reference, _ = reference_at(data.task, data.tool_time)
    mask = contact_mask(data)
    in_plane = np.full(mask.shape, np.nan)
    spatial = np.full(mask.shape, np.nan)
    if mask.any():
        near_reference = _reference_parameters(data, path, reference, mask)
        tool = data.tool_position[mask]
        # The nearest point lies within ~2 |tool - reference| of arc length from the
        # reference point wherever that is small against the curvature radius: search
        # there (at most NEARBY_WINDOW), which costs far less for small errors.
        deviation = float(np.max(np.linalg.norm(tool - reference[mask], axis=1)))
        window = min(NEARBY_WINDOW, max(_MIN_WINDOW, 4.0 * deviation))
        near = path.nearest(tool, near=near_reference, window=window)
        in_plane[mask], spatial[mask] = near.in_plane_distance, near.distance
    return in_plane, spatial, reference


def _reference_parameters(data, path, reference, mask):
    """Path parameters of the reference points of the masked samples (global nearest),
    computed once for the first pass and reused for the others when their samples fall at
    the same times within the pass (the usual case: pass starts on whole control periods)."""
    windows = pass_windows(data.task.path_parameters)
    if windows is None:
        return path.nearest(reference[mask]).parameter
    t = np.asarray(data.tool_time, dtype=float)
    out = np.empty(t.shape)
    done = np.zeros(t.shape, dtype=bool)
    first = None
    for a, b in windows:
        m = (t >= a - _EDGE) & (t <= b + _EDGE) & mask
        if not m.any():
            continue
        rel = t[m] - a
        if first is not None and rel.shape == first[0].shape and \
                np.allclose(rel, first[0], rtol=0.0, atol=1e-9):
            out[m] = first[1]
        else:
            out[m] = path.nearest(reference[m]).parameter
            if first is None:
                first = (rel, out[m].copy())
        done |= m
    rest = mask & ~done                                  # the settle after the last pass
    if rest.any():
        out[rest] = path.nearest(reference[rest]).parameter
    return out[mask]


def velocity_errors(data):
    """True minus reference tool velocity (K, 3), m/s, world: the recorded twist (a mean over
    its period, P19) against the reference's mean over the same period."""
    from .velocity_metrics import tool_velocity_errors     # fidelity: the period-mean hook
    return tool_velocity_errors(data)


def _figures(in_plane, spatial, dv):
    return {
        'max_contour_error_mm': float(np.max(in_plane) * 1e3),
        'rms_contour_error_mm': float(np.sqrt(np.mean(in_plane ** 2)) * 1e3),
        'max_contour_error_3d_mm': float(np.max(spatial) * 1e3),
        'max_velocity_error_x_mm_s': float(np.abs(dv[:, 0]).max() * 1e3),
        'max_velocity_error_y_mm_s': float(np.abs(dv[:, 1]).max() * 1e3),
    }


def pass_metrics(data, in_plane=None, spatial=None, dv=None):
    """Per pass of a multi-pass run: {'pass', 'start_s', 'end_s', the figures of
    run_metrics over the pass window}; [] for a single-pass run."""
    windows = pass_windows(data.task.path_parameters)
    if windows is None:
        return []
    if in_plane is None:
        in_plane, spatial, _ = contour_errors(data)
    if dv is None:
        dv = velocity_errors(data)
    t = np.asarray(data.tool_time, dtype=float)
    out = []
    for j, (a, b) in enumerate(windows):
        m = (t >= a - _EDGE) & (t <= b + _EDGE)
        if not m.any():
            continue
        entry = {'pass': j + 1, 'start_s': a, 'end_s': b}
        entry.update(_figures(in_plane[m], spatial[m], dv[m]))
        out.append(entry)
    return out


def run_metrics(data, bag=None):
    """The results.json entry of one run (for a multi-pass run over the pass windows, with
    `passes`: the figures of every pass, `pass_count` and `settle_max_contour_error_mm`)."""
    in_plane, spatial, _ = contour_errors(data)
    dv = velocity_errors(data)
    mask = contact_mask(data)
    windows = pass_windows(data.task.path_parameters)
    settle = None
    if windows is not None:                  # the passes only; the settle on its own
        t = np.asarray(data.tool_time, dtype=float)
        settle = mask & (t > windows[-1][1] + _EDGE)
        mask = mask & ~settle
    m = {'path': data.path, 'strategy': data.strategy}
    m.update(_figures(in_plane[mask], spatial[mask], dv[mask]))
    if settle is not None and settle.any():
        m['settle_max_contour_error_mm'] = float(np.max(in_plane[settle]) * 1e3)
    m['duration_s'] = float(data.tool_time[-1] - data.tool_time[0])
    m['bag'] = bag
    per_pass = pass_metrics(data, in_plane, spatial, dv)
    if per_pass:
        m['pass_count'] = len(per_pass)
        m['passes'] = per_pass
    return m
