"""The paper's figures of merit from a run's recorded signals (RunData), independent of
the controller's own estimate: the true tool points against the exact reference path.

- contour error: distance from each true tool point to the nearest point of the nearby
  piece of the exact path (T10, M10): the piece within a window of arc length around the
  reference's own planned progress s(t) along the path (not around the nearest point of
  the reference point, which is ambiguous where a path closes or meets itself), running
  on across a closed path's seam; `max/rms_contour_error_mm` in the surface tangent
  plane (A9: X-Y for the flat mirror, what section 5 measures), `..._3d_mm` in space;
- velocity error: true tool velocity minus the reference velocity at the same time,
  per world axis; `max_velocity_error_x/y_mm_s` (Figs. 13, 16, 19).

The figures cover the motion (A11, M11): the pass windows of the reference (one window,
the whole reference, for a single-pass run), each sample in exactly one pass (M12). The
return moves and dwells between the passes of an open path (tool lifted) are left out;
the settle after the last reference sample (the tool is lifted at the planned end, M8) is
reported on its own for every run, `settle_max_contour_error_mm`. A multi-pass run
(planner `passes` > 1) lists the same figures per pass in `passes`.
"""

import numpy as np

from ompr_contour_ctrl.core.reference_interpolation import QuinticReference
from ompr_contour_ctrl.core.time_scaling import make_time_scaling
from ompr_contour_ctrl.core.trajectories import pass_of_samples, pass_windows

from .run_cache import DIRECT

NEARBY_WINDOW = 0.05     # m, largest half-width of the arc-length window searched
_EDGE = 1e-9             # s, tolerance of the window edges
_MIN_WINDOW = 1e-3       # m, smallest half-width of the window
_WINDOW_FACTOR = 4.0     # window = 4 |tool - reference| (the nearest point lies within
#                          ~2 |tool - reference| of arc length of the reference point)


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


def motion_windows(task):
    """[(start, end), ...] s of the passes of the reference: its pass windows, or for a
    single-pass reference one window from its first to its last sample."""
    windows = pass_windows(task.path_parameters)
    if windows is None:
        windows = [(float(task.time[0]), float(task.time[-1]))]
    return windows


def sample_passes(data):
    """Pass index of every sample of data.tool_time (passes.pass_of_samples): 0..P-1 in a
    pass (each sample in one), -1 where the tool is lifted between passes, P in the
    settle after the last reference sample."""
    return pass_of_samples(motion_windows(data.task), data.tool_time, _EDGE)


def contact_mask(data):
    """Samples of data.tool_time that are measured: the passes and the settle after the
    last (everything but an open path's return moves and dwells between passes)."""
    return sample_passes(data) >= 0


def reference_progress(task, path, times, passes):
    """Arc length s (m, (N,)) of the reference's own point on the path at `times`: its
    planned progress, s = L sigma(t - a_j) (timing arc_length) or s(u) with
    u = u_start + (u_end - u_start) sigma(t - a_j) (timing native; T1), sigma the
    reference's time scaling over one pass (T2), a_j the start of the sample's pass;
    the path's end L in the settle; NaN where the tool is lifted (passes -1).

    `passes`: sample_passes of the times. The windowed search only needs the centre of
    its window, so s(u) comes from the path's search table (Path.table_arc_length).
    """
    p = task.path_parameters
    windows = motion_windows(task)
    duration = p.get('duration') or (windows[0][1] - windows[0][0])
    scaling = make_time_scaling(p.get('time_scaling', 'constant'), duration,
                                p.get('ramp_time', 0.0) or 0.0)
    t = np.asarray(times, dtype=float)
    start = np.array([a for a, _ in windows])
    moving = (passes >= 0) & (passes < len(windows))
    sigma = np.full(t.shape, np.nan)
    sigma[moving] = scaling.evaluate(t[moving] - start[passes[moving]])[0]
    sigma[passes == len(windows)] = 1.0
    if p.get('timing', 'native') == 'arc_length':
        return path.length * sigma
    s = np.full(t.shape, np.nan)
    known = ~np.isnan(sigma)
    s[known] = path.table_arc_length(path.u_start + (path.u_end - path.u_start) * sigma[known])
    return s


def contour_errors(data, cache=DIRECT):
    """(in-plane distance (K,), 3-D distance (K,), reference positions (K, 3)), m: the
    distance of each true tool point to the piece of path within a window of arc length
    around the reference's progress (reference_progress; half-width 4 |tool - reference|,
    1 mm to NEARBY_WINDOW). NaN where the tool is lifted between passes (contact_mask).
    `cache`: a core.run_cache.RunCache (a study worker's keeps the exact path, whose
    nearest-point table is built on first use), default plain building."""
    path = cache.path(data.task.path_name, data.task.path_parameters)
    reference, _ = reference_at(data.task, data.tool_time)
    passes = sample_passes(data)
    mask = passes >= 0
    in_plane = np.full(mask.shape, np.nan)
    spatial = np.full(mask.shape, np.nan)
    if mask.any():
        progress = reference_progress(data.task, path, data.tool_time[mask], passes[mask])
        tool = data.tool_position[mask]
        deviation = np.linalg.norm(tool - reference[mask], axis=1)
        window = np.clip(_WINDOW_FACTOR * deviation, _MIN_WINDOW, NEARBY_WINDOW)
        near = path.nearest_along(tool, progress, window)
        in_plane[mask], spatial[mask] = near.in_plane_distance, near.distance
    return in_plane, spatial, reference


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


def pass_metrics(data, in_plane=None, spatial=None, dv=None, passes=None):
    """Per pass of a multi-pass run: {'pass', 'start_s', 'end_s', the figures of
    run_metrics over the pass's samples (sample_passes)}; [] for a single-pass run."""
    windows = pass_windows(data.task.path_parameters)
    if windows is None:
        return []
    if in_plane is None:
        in_plane, spatial, _ = contour_errors(data)
    if dv is None:
        dv = velocity_errors(data)
    if passes is None:
        passes = sample_passes(data)
    out = []
    for j, (a, b) in enumerate(windows):
        m = passes == j
        if not m.any():
            continue
        entry = {'pass': j + 1, 'start_s': a, 'end_s': b}
        entry.update(_figures(in_plane[m], spatial[m], dv[m]))
        out.append(entry)
    return out


def run_metrics(data, bag=None, cache=DIRECT):
    """The results.json entry of one run: the figures over the motion (the passes), the
    settle after the last reference sample apart (`settle_max_contour_error_mm`), and for
    a multi-pass run `passes` (the figures of every pass) and `pass_count`. `cache`: as
    contour_errors'."""
    in_plane, spatial, _ = contour_errors(data, cache)
    dv = velocity_errors(data)
    passes = sample_passes(data)
    count = len(motion_windows(data.task))
    motion = (passes >= 0) & (passes < count)
    settle = passes == count
    m = {'path': data.path, 'strategy': data.strategy}
    m.update(_figures(in_plane[motion], spatial[motion], dv[motion]))
    if settle.any():
        m['settle_max_contour_error_mm'] = float(np.max(in_plane[settle]) * 1e3)
    m['duration_s'] = float(data.tool_time[-1] - data.tool_time[0])
    m['bag'] = bag
    per_pass = pass_metrics(data, in_plane, spatial, dv, passes)
    if per_pass:
        m['pass_count'] = len(per_pass)
        m['passes'] = per_pass
    return m
