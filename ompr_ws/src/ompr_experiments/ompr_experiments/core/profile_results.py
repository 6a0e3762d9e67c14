"""A plant profile's figures beside the ideal profile's and the paper's (pure: no ROS).

For each run (RunData, from a bag or the batch mode): the maximum in-plane contour error
of the true tool (the project's figure, metrics.run_metrics), the contour error the
paper's own method gives (the measured joints through the forward kinematics,
run_metrics of velocity_metrics.encoder_view) and the maximum X / Y velocity errors under every
definition of velocity_metrics.DEFINITIONS. `markdown` sets a profile beside the ideal
profile and the paper, and names the velocity definition that fits the paper best (the
smallest mean |log(ours / paper)| over the nine runs and both axes: a fit, not a proof).
"""

import math

import numpy as np

from . import velocity_metrics as vm
from .metrics import run_metrics
from .paper_results import PATH_ORDER, STRATEGY_ORDER

__all__ = ['run_figures', 'best_velocity_definition', 'markdown']


def run_figures(data, robot=None):
    """{'path', 'strategy', 'max_contour_error_mm', 'encoder_max_contour_error_mm',
    'velocity_errors_mm_s': {definition: [X, Y]}} of one run (mm, mm/s): the true tool's
    figures, and the contour error of the paper's method (run_metrics of the run's
    velocity_metrics.encoder_view)."""
    view = vm.encoder_view(data, robot)
    return {'path': data.path, 'strategy': data.strategy,
            'max_contour_error_mm': run_metrics(data)['max_contour_error_mm'],
            'encoder_max_contour_error_mm': run_metrics(view)['max_contour_error_mm'],
            'velocity_errors_mm_s': {name: list(value) for name, value in
                                     vm.velocity_error_definitions(data, robot=robot,
                                                                   view=view).items()}}


def _key(entry):
    return entry['path'], entry['strategy']


def _paper(paper, metric, path, strategy):
    return paper.get(metric, {}).get(path, {}).get(strategy)


def _log_misfit(ours, theirs):
    return abs(math.log(ours / theirs)) if ours and theirs and ours > 0 else math.inf


def best_velocity_definition(runs, paper):
    """(name, mean |log(ours / paper)| over the runs and X, Y) of the definition of
    velocity_metrics.DEFINITIONS whose figures lie closest to the paper's; and the whole
    {name: misfit} mapping."""
    misfit = {}
    for name in vm.DEFINITIONS:
        values = []
        for entry in runs:
            p, s = _key(entry)
            ours = entry['velocity_errors_mm_s'].get(name)
            if ours is None:
                continue
            for axis, metric in enumerate(('max_velocity_error_x_mm_s',
                                           'max_velocity_error_y_mm_s')):
                theirs = _paper(paper, metric, p, s)
                if theirs:
                    values.append(_log_misfit(ours[axis], theirs))
        misfit[name] = float(np.mean(values)) if values else math.inf
    best = min(misfit, key=misfit.get)
    return best, misfit[best], misfit


def _ordered(runs):
    order = {(p, s): (PATH_ORDER.index(p) if p in PATH_ORDER else 9,
                      STRATEGY_ORDER.index(s) if s in STRATEGY_ORDER else 9)
             for p, s in map(_key, runs)}
    return sorted(runs, key=lambda e: order[_key(e)])


def _fmt(value, digits=4):
    return '-' if value is None or (isinstance(value, float) and math.isnan(value)) \
        else '%.*f' % (digits, value)


def markdown(profile, runs, ideal, paper):
    """Tables of a profile's runs beside the ideal profile's runs and the paper's figures
    (lists of run_figures entries; paper: the config's paper section)."""
    ideal_by = {_key(e): e for e in ideal}
    runs = _ordered(runs)
    lines = ['### Maximum contour error, mm (in-plane, true tool)', '',
             '| path | strategy | %s | ideal | paper | %s / paper | paper\'s method '
             '(%s / ideal) |' % (profile, profile, profile), '|---|---|---|---|---|---|---|']
    for e in runs:
        p, s = _key(e)
        i = ideal_by.get((p, s), {})
        theirs = _paper(paper, 'max_contour_error_mm', p, s)
        ratio = e['max_contour_error_mm'] / theirs if theirs else None
        lines.append('| %s | %s | %s | %s | %s | %s | %s / %s |' % (
            p, s, _fmt(e['max_contour_error_mm']), _fmt(i.get('max_contour_error_mm')),
            _fmt(theirs, 3), _fmt(ratio, 2), _fmt(e['encoder_max_contour_error_mm']),
            _fmt(i.get('encoder_max_contour_error_mm'))))
    lines += ['', "The paper's method: the tool point from the measured joints through the "
              'forward kinematics (section 5), against the exact path.', '',
              '### Maximum velocity error X / Y, mm/s, per definition', '',
              '| definition | profile | ' + ' | '.join('%s %s' % _key(e) for e in runs) + ' |',
              '|---|---|' + '---|' * len(runs)]
    lines.append('| paper | | ' + ' | '.join('%s / %s' % (
        _fmt(_paper(paper, 'max_velocity_error_x_mm_s', *_key(e)), 3),
        _fmt(_paper(paper, 'max_velocity_error_y_mm_s', *_key(e)), 3)) for e in runs) + ' |')
    for name in vm.DEFINITIONS:
        for label, source in ((profile, {_key(e): e for e in runs}), ('ideal', ideal_by)):
            cells = []
            for e in runs:
                value = source.get(_key(e), {}).get('velocity_errors_mm_s', {}).get(name)
                cells.append('-' if value is None else '%s / %s' % (_fmt(value[0], 3),
                                                                  _fmt(value[1], 3)))
            lines.append('| %s | %s | %s |' % (name, label, ' | '.join(cells)))
    lines += ['']
    for label, source in ((profile, runs), ('ideal', ideal)):
        best, value, misfit = best_velocity_definition(source, paper)
        lines.append('Closest to the paper (%s): `%s`, mean |log(ours / paper)| %.2f '
                     '(a factor %.1f); the others: %s.' % (
                         label, best, value, math.exp(value),
                         ', '.join('%s %.2f' % (n, v) for n, v in sorted(
                             misfit.items(), key=lambda item: item[1]) if n != best)))
    lines += ['', 'Definitions: ' + '; '.join('`%s`: %s' % item
                                              for item in vm.DEFINITIONS.items()) + '.']
    return '\n'.join(lines) + '\n'
