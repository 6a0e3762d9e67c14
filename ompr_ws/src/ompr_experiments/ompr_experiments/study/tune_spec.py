"""The `tune` section of a study spec (study tune): what to tune, in which ranges, against
what, and how to validate the result.

    tune:
      trials: 40                 # Optuna trials (the defaults are trial 0)
      seed: 1                    # TPE sampler seed
      parallel: 2                # trials evaluated at once (default: the cluster's workers)
      parameters:                # address: {uniform | log_uniform: [low, high]} | {choice: [...]}
        gains.strategies.ff_ccc.cross_coupling_controller.kp: {log_uniform: [0.5, 8.0]}
      objective: max_contour_error_mm   # a run_metrics figure; a trial's value is its worst
                                        # (largest) over the spec's cells
      min_gain_margin: 2.0       # constraint: the worst gain margin over the cells
      validate:                  # optional: default and tuned gains on other cells
        mode: graph
        fixed: {...}
        axes: [...]
The spec's own fixed values and axes are the evaluation set of every trial (paths x a Monte
Carlo set of plant mismatches, say).
"""

from .spec import (RUN_FIGURES, SpecError, _axis, _check_axes_disjoint, _fixed,
                   check_address, check_distribution)

TUNE_KEYS = ('trials', 'seed', 'parallel', 'parameters', 'objective', 'min_gain_margin',
             'validate')


def _positive_int(value, source, key, default=None):
    if value is None and default is not None:
        return default
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise SpecError(source, key, 'a whole number >= 1, got %r' % (value,))
    return value


def check_tune(body, source, spec):
    """The checked tune section as a dict (parameters as (distribution, arguments))."""
    if not isinstance(body, dict):
        raise SpecError(source, 'tune', 'must be a mapping (%s)' % ', '.join(TUNE_KEYS))
    for key in body:
        if key not in TUNE_KEYS:
            raise SpecError(source, 'tune.%s' % key, 'unknown key (known: %s)'
                            % ', '.join(TUNE_KEYS))
    out = {'trials': _positive_int(body.get('trials'), source, 'tune.trials', 30),
           'parallel': body.get('parallel'),
           'objective': body.get('objective', 'max_contour_error_mm')}
    if out['parallel'] is not None:
        _positive_int(out['parallel'], source, 'tune.parallel')
    seed = body.get('seed', 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise SpecError(source, 'tune.seed', 'a seed >= 0, got %r' % (seed,))
    out['seed'] = seed
    if out['objective'] not in RUN_FIGURES or out['objective'] == 'duration_s':
        raise SpecError(source, 'tune.objective', 'a run_metrics figure (%s), got %r' % (
            ', '.join(f for f in RUN_FIGURES if f != 'duration_s'), out['objective']))
    margin = body.get('min_gain_margin', 2.0)
    if isinstance(margin, bool) or not isinstance(margin, (int, float)) or not margin >= 1.0:
        raise SpecError(source, 'tune.min_gain_margin', 'a gain factor >= 1, got %r'
                        % (margin,))
    out['min_gain_margin'] = float(margin)
    parameters = body.get('parameters')
    if not isinstance(parameters, dict) or not parameters:
        raise SpecError(source, 'tune.parameters', 'map the addresses to tune to their '
                        'ranges, e.g. {log_uniform: [0.5, 8.0]}')
    swept = {a for axis in spec.axes for a in axis.addresses()}
    out['parameters'] = {}
    for address, dist in parameters.items():
        where = 'tune.parameters.%s' % address
        check_address(address, 'tune.parameters', source, spec.mode)
        if address in swept or address in spec.fixed:
            raise SpecError(source, where, 'also set by the spec\'s fixed values or axes')
        name, args = check_distribution(dist, where, source, address)
        if name == 'normal':
            raise SpecError(source, where, 'a search range: uniform, log_uniform or choice')
        out['parameters'][address] = (name, args)
    out['validate'] = _validate(body.get('validate'), source)
    return out


def _validate(body, source):
    if body is None:
        return None
    if not isinstance(body, dict) or set(body) - {'mode', 'fixed', 'axes'}:
        raise SpecError(source, 'tune.validate', 'a mapping with mode, fixed and axes')
    mode = body.get('mode', 'batch')
    if mode not in ('batch', 'graph'):
        raise SpecError(source, 'tune.validate.mode', 'must be batch or graph, got %r'
                        % (mode,))
    axes = body.get('axes', [])
    if not isinstance(axes, list):
        raise SpecError(source, 'tune.validate.axes', 'must be a list')
    fixed = _fixed(body.get('fixed'), source, mode)
    parsed = [_axis(item, 'tune.validate.axes[%d]' % i, source, mode)
              for i, item in enumerate(axes)]

    class _Axes:                 # what _check_axes_disjoint reads
        pass
    holder = _Axes()
    holder.axes = parsed
    _check_axes_disjoint(holder, source)
    return {'mode': mode, 'fixed': fixed, 'axes': parsed}
