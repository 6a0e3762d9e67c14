"""What `bag_tool report` and `compare` warn about before anyone reads their figures.

- `completeness_warnings(bag, data)`: the bag does not hold a whole run: repaired by
  `bag_tool repair` (metadata.yaml custom_data `repaired_by_bag_tool`: the messages after
  the last complete chunk are lost), an MCAP file without summary or a bag without
  metadata.yaml (a recording that never closed), the plant's states ending before the
  run's last step (the run was interrupted or a node failed: the servo_plant's rule, the
  last state is K = ceil((reference duration + settle_time) / T)), faults on /ompr/fault.
- `paper_warnings(runs, config)`: runs set beside the paper's figures that are not the
  paper's experiment (another duration, time scaling or geometry than the experiment
  matrix's, config/paper_experiments.yaml), or runs of one path with different durations.
"""

import os

from ompr_experiments.core import bag_metadata as bm

SETTLE_TIME = 0.5               # s, the servo_plant's default settle_time
_REPAIRED = 'repaired_by_bag_tool'
_PLANNER_TIMING = ('duration', 'sample_period', 'time_scaling', 'ramp_time', 'passes')


def _bag_dir(bag):
    return bag if os.path.isdir(bag) else os.path.dirname(os.path.abspath(bag))


def _metadata_warnings(bag):
    path = os.path.join(_bag_dir(bag), bm.METADATA_FILENAME)
    if not os.path.isfile(path):
        return ['no metadata.yaml: the recording did not close (a killed recorder?); '
                '`bag_tool repair` rebuilds it']
    try:
        with open(path, encoding='utf-8') as stream:
            metadata = bm.BagMetadata.from_yaml(stream.read(), path)
    except (OSError, bm.MetadataError) as error:
        return ['metadata.yaml cannot be read (%s): `bag_tool repair` rebuilds it' % error]
    note = (metadata.custom_data or {}).get(_REPAIRED)
    if note:
        return ['repaired by `bag_tool repair` (%s): the messages after the last complete '
                'chunk of the killed recording are missing' % note]
    return []


def _summary_warnings(bag):
    from ompr_experiments.bag_reader import BagReadError, mcap_file
    from ompr_experiments.core.repair import mcap_is_complete
    try:
        path = mcap_file(bag)
        if not mcap_is_complete(path):
            return ['%s has no summary (the recorder was killed): `bag_tool repair` makes it '
                    'a valid bag' % os.path.basename(path)]
    except (BagReadError, OSError):
        pass
    return []


def _settle_time(run):
    """The plant's settle_time recorded in the run description's parameters (else the
    node's default)."""
    parameters = (run.get('parameters') or {}).get('servo_plant') or {}
    parameters = parameters.get('ros__parameters', parameters)
    value = parameters.get('settle_time', SETTLE_TIME) if isinstance(parameters, dict) \
        else SETTLE_TIME
    return float(value) if isinstance(value, (int, float)) else SETTLE_TIME


def _end_warnings(data):
    """The plant's states stop before the run's last step K T."""
    from ompr_experiments.core.batch import run_steps
    if data.time.size == 0:
        return ['no plant state recorded: the run stopped before it started']
    if data.time.size < 2:
        return []
    rate = float(data.run.get('control_rate') or 0.0)
    period = 1.0 / rate if rate > 0 else float(data.time[1] - data.time[0])
    reference = float(data.task.time[-1] - data.task.time[0])
    last = run_steps(reference, _settle_time(data.run), period) * period
    end = float(data.time[-1])
    if end < last - 0.5 * period:
        return ['incomplete run: the plant states end at t = %.3f s, before the run\'s last '
                'step at %.3f s (%.0f %% of it): the run was interrupted or a node failed; '
                'the figures cover only what was recorded' % (end, last, 100.0 * end / last)]
    return []


def _fault_warnings(bag):
    from ompr_experiments.bag_reader import BagReadError, iter_messages
    out = []
    try:
        for _, _, fault in iter_messages(bag, ['/ompr/fault']):
            out.append('fault %s from %s at step %d (severity %d): %s'
                       % (fault.code, fault.node, fault.step_index, fault.severity,
                          fault.message))
    except BagReadError:
        pass
    return out


def completeness_warnings(bag, data):
    """Texts saying why `bag` (read as `data`, a RunData) may not hold a whole run; []
    for a complete run."""
    return (_metadata_warnings(bag) + _summary_warnings(bag) + _end_warnings(data)
            + _fault_warnings(bag))


def _matrix_parameters(path, config):
    """The path_parameters the paper matrix's run of `path` records (None: not a path of
    the paper's figures)."""
    from ompr_contour_ctrl.core.trajectories import PathParameterError, plan, resolve_spec
    spec = (config.get('paths') or {}).get(path)
    if spec is None or path not in (config.get('paper') or {}).get('max_contour_error_mm', {}):
        return None
    try:
        return plan(resolve_spec(path, dict(spec.get('planner') or {}))).samples.path_parameters
    except PathParameterError:
        return None


def _differences(recorded, expected):
    """'duration 2 s (the paper's 20 s)', ... of the recorded path parameters."""
    out = []
    for key in _PLANNER_TIMING:
        a, b = recorded.get(key, 1 if key == 'passes' else None), \
            expected.get(key, 1 if key == 'passes' else None)
        if a != b and not (isinstance(a, float) and isinstance(b, float) and abs(a - b) < 1e-9):
            unit = ' s' if key in ('duration', 'sample_period', 'ramp_time') else ''
            out.append('%s %s%s (the paper\'s %s%s)' % (key, a, unit, b, unit))
    geometry, paper_geometry = recorded.get('geometry') or {}, expected.get('geometry') or {}
    changed = sorted(k for k in paper_geometry if geometry.get(k) != paper_geometry[k])
    if changed:
        out.append('geometry %s' % ', '.join('%s %s (the paper\'s %s)'
                                             % (k, geometry.get(k), paper_geometry[k])
                                             for k in changed))
    return out


def paper_warnings(runs, config):
    """Texts for runs [(bag, RunData)] set beside the paper's figures that are not the
    paper's experiments, and for one path run with different durations."""
    out = []
    durations = {}
    for bag, data in runs:
        recorded = data.task.path_parameters
        durations.setdefault(data.path, set()).add(round(float(data.task.time[-1]
                                                              - data.task.time[0]), 6))
        expected = _matrix_parameters(data.path, config)
        if expected is None:
            continue
        differences = _differences(recorded, expected)
        if differences:
            out.append('%s (%s %s) is not the paper\'s experiment: %s; its figures are not '
                       'comparable with the paper\'s' % (bag, data.path, data.strategy,
                                                         '; '.join(differences)))
    for path, values in sorted(durations.items()):
        if len(values) > 1:
            out.append('%s: runs of different durations side by side (%s s)'
                       % (path, ', '.join('%g' % v for v in sorted(values))))
    return out


def print_warnings(command, warnings, stream=None):
    import sys
    for text in warnings:
        print('bag_tool %s: warning: %s' % (command, text), file=stream or sys.stderr)
