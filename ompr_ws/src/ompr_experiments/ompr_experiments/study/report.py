"""`study report DIR`: what a study found, from DIR/results.csv.

For every metric the spec kept (and the stability margins when it asked for them): the
mean, the 95th percentile and the worst value (the largest error; the smallest margin)
per strategy, and per strategy and value of each swept axis that has at most MAX_LEVELS
values (random axes are plotted only); PNG plots of each metric against each numeric
swept axis (one colour per strategy) and box plots per strategy; a markdown summary
(summary.md) with the tables, the plots and the failed cells with their errors. Failed
cells are left out of the statistics and counted.
"""

import json
import math
import os

import numpy as np

from .store import read_csv

MAX_LEVELS = 12          # an axis with more distinct values is plotted, not tabulated
# figures whose worst value is the smallest (margins); every other figure: the largest
_SMALLER_IS_WORSE = ('margin.gain_margin', 'margin.phase_margin_deg')


class ReportError(ValueError):
    pass


def statistics(values, column):
    """{'n', 'mean', 'p95', 'worst'} of finite values (p95 by linear interpolation,
    numpy's default; worst = max, or min for a margin)."""
    a = np.asarray([v for v in values if isinstance(v, (int, float)) and math.isfinite(v)],
                   dtype=float)
    if a.size == 0:
        return {'n': 0, 'mean': math.nan, 'p95': math.nan, 'worst': math.nan}
    smaller = column in _SMALLER_IS_WORSE
    return {'n': int(a.size), 'mean': float(a.mean()),
            'p95': float(np.percentile(a, 5 if smaller else 95)),
            'worst': float(a.min() if smaller else a.max())}


def _manifest(folder):
    path = os.path.join(folder, 'study.json')
    if not os.path.isfile(path):
        raise ReportError('%s: no study.json: not a folder written by study run' % folder)
    with open(path, encoding='utf-8') as stream:
        return json.load(stream)


def load(folder):
    """(manifest, rows) of a study folder."""
    manifest = _manifest(folder)
    table = os.path.join(folder, 'results.csv')
    if not os.path.isfile(table):
        raise ReportError('%s: no results.csv yet (no cell finished)' % folder)
    return manifest, read_csv(table)


def metric_columns(manifest, rows):
    """The metrics to report: the spec's, then the margins and convergence values."""
    present = set().union(*(r.keys() for r in rows)) if rows else set()
    out = [m for m in manifest.get('metrics', []) if m in present and m != 'duration_s']
    out += [c for c in ('margin.gain_margin', 'margin.phase_margin_deg',
                        'margin.spectral_radius', 'ilc.convergence') if c in present]
    return out


def grouped(rows, keys):
    """{tuple of the keys' values: [rows]} in order of first appearance."""
    out = {}
    for row in rows:
        out.setdefault(tuple(row.get(k) for k in keys), []).append(row)
    return out


def summary_tables(manifest, rows):
    """{metric: {'by_strategy': {strategy: stats}, 'by_axis': {axis: {(value, strategy):
    stats}}}} over the cells that finished ok."""
    ok = [r for r in rows if r.get('status') == 'ok']
    # random draws are plotted, not tabulated; a cases axis is tabulated by its label
    drawn = {c for a in manifest.get('axes', []) if a['kind'] == 'random' for c in a['columns']}
    drawn |= {c for a in manifest.get('axes', []) if a['kind'] == 'cases'
              for c in a['columns'][1:]}
    axes = [a for a in manifest.get('swept', []) if a != 'strategy' and a not in drawn]
    out = {}
    for metric in metric_columns(manifest, rows):
        entry = {'by_strategy': {}, 'by_axis': {}}
        for (strategy,), group in grouped(ok, ['strategy']).items():
            entry['by_strategy'][strategy] = statistics([r.get(metric) for r in group], metric)
        for axis in axes:
            levels = {_level(r.get(axis)) for r in ok}
            if 1 < len(levels) <= MAX_LEVELS:
                entry['by_axis'][axis] = {
                    (value, strategy): statistics([r.get(metric) for r in group], metric)
                    for (value, strategy), group in grouped(
                        [dict(r, **{axis: _level(r.get(axis))}) for r in ok],
                        [axis, 'strategy']).items()}
        out[metric] = entry
    return out


def _level(value):
    return round(value, 9) if isinstance(value, float) else value


def _fmt(value):
    if value is None:
        return '-'
    if isinstance(value, float):
        if math.isnan(value):
            return '-'
        return '%.4g' % value
    return str(value)


def markdown(manifest, rows, tables, figures):
    """The summary.md text."""
    ok = sum(1 for r in rows if r.get('status') == 'ok')
    failed = [r for r in rows if r.get('status') != 'ok']
    lines = ['# Study %s' % manifest.get('study'), '',
             'Spec: `%s`, mode %s, project version %s. Cells: %d of %d finished, %d ok, '
             '%d failed.' % (manifest.get('spec'), manifest.get('mode'),
                             manifest.get('version'), len(rows), manifest.get('cells', 0),
                             ok, len(failed)),
             'Statistics over the ok cells: mean, 95th percentile and worst (the largest '
             'error; for a margin the 5th percentile and the smallest).', '']
    for metric, entry in tables.items():
        lines += ['## %s' % metric, '', '| strategy | n | mean | p95 | worst |',
                  '|---|---|---|---|---|']
        for strategy, s in entry['by_strategy'].items():
            lines.append('| %s | %d | %s | %s | %s |' % (strategy, s['n'], _fmt(s['mean']),
                                                        _fmt(s['p95']), _fmt(s['worst'])))
        for axis, groups in entry['by_axis'].items():
            lines += ['', '| %s | strategy | n | mean | p95 | worst |' % axis,
                      '|---|---|---|---|---|---|']
            for (value, strategy), s in groups.items():
                lines.append('| %s | %s | %d | %s | %s | %s |' % (
                    _fmt(value), strategy, s['n'], _fmt(s['mean']), _fmt(s['p95']),
                    _fmt(s['worst'])))
        lines.append('')
        for path in figures.get(metric, []):
            lines.append('![%s](%s)' % (os.path.basename(path), os.path.basename(path)))
        lines.append('')
    if failed:
        lines += ['## Failed cells', '', '| cell | values | error |', '|---|---|---|']
        axes = manifest.get('swept', [])
        for r in failed[:50]:
            values = ', '.join('%s=%s' % (a, _fmt(r.get(a))) for a in axes if a in r)
            lines.append('| %s | %s | %s |' % (r.get('cell'), values,
                                               str(r.get('error', '')).replace('|', '/')[:300]))
        if len(failed) > 50:
            lines.append('| ... | %d more | |' % (len(failed) - 50))
    return '\n'.join(lines) + '\n'


def plots(manifest, rows, metrics, out):
    """{metric: [PNG files]}: the metric against each numeric swept axis (scatter, one
    colour per strategy) and a box plot per strategy."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from ompr_experiments.core.figures import COLORS
    ok = [r for r in rows if r.get('status') == 'ok']
    strategies = list(grouped(ok, ['strategy']))
    axes = [a for a in manifest.get('swept', []) if a != 'strategy' and all(
        isinstance(r.get(a), (int, float)) and not isinstance(r.get(a), bool) for r in ok)
        and len({r.get(a) for r in ok}) > 1]
    files = {}
    for metric in metrics:
        made = files.setdefault(metric, [])
        safe = metric.replace('.', '_')
        for axis in axes:
            fig, ax = plt.subplots(figsize=(6.4, 3.8), constrained_layout=True)
            for (strategy,) in strategies:
                pts = [(r[axis], r.get(metric)) for r in ok if r.get('strategy') == strategy
                       and _finite(r.get(metric))]
                if pts:
                    x, y = zip(*sorted(pts))
                    ax.plot(x, y, 'o', ms=3.5, alpha=0.7, label=strategy,
                            color=COLORS.get(strategy))
            _log_if_wide(ax, [r.get(metric) for r in ok])
            ax.set_xlabel(axis)
            ax.set_ylabel(metric)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
            made.append(_save(fig, os.path.join(out, '%s_vs_%s.png' % (
                safe, axis.replace('.', '_')))))
        data = [[r.get(metric) for r in ok if r.get('strategy') == s and
                 _finite(r.get(metric))] for (s,) in strategies]
        if any(data):
            fig, ax = plt.subplots(figsize=(6.4, 3.8), constrained_layout=True)
            ax.boxplot([d or [math.nan] for d in data])
            ax.set_xticks(range(1, len(strategies) + 1), [s for (s,) in strategies])
            _log_if_wide(ax, [v for d in data for v in d])
            ax.set_ylabel(metric)
            ax.set_title('%s per strategy (%d ok cells)' % (metric, len(ok)))
            ax.grid(alpha=0.3)
            made.append(_save(fig, os.path.join(out, '%s_box.png' % safe)))
    return files


def _log_if_wide(ax, values):
    """A log y axis when the positive values span more than a factor 20."""
    a = [v for v in values if _finite(v) and v > 0]
    if a and max(a) > 20 * min(a):
        ax.set_yscale('log')


def _finite(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool) and \
        math.isfinite(value)


def _save(fig, path):
    import matplotlib.pyplot as plt
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write_report(folder, out=None):
    """Write summary.md, summary.json (the tables) and the PNG plots into `out` (default
    DIR/report); returns the summary.md path."""
    manifest, rows = load(folder)
    out = os.path.abspath(out or os.path.join(folder, 'report'))
    os.makedirs(out, exist_ok=True)
    tables = summary_tables(manifest, rows)
    figures = plots(manifest, rows, list(tables), out)
    path = os.path.join(out, 'summary.md')
    with open(path, 'w', encoding='utf-8') as stream:
        stream.write(markdown(manifest, rows, tables, figures))
    with open(os.path.join(out, 'summary.json'), 'w', encoding='utf-8') as stream:
        json.dump({m: {'by_strategy': e['by_strategy'],
                       'by_axis': {a: [dict(value=v, strategy=s, **st)
                                       for (v, s), st in g.items()]
                                   for a, g in e['by_axis'].items()}}
                   for m, e in tables.items()}, stream, indent=1)
    return path


def pivot_table(rows, row_keys, column_keys, values, scale=1.0, digits=3, where=None,
                join=' -> '):
    """A markdown table of one figure per cell: a line per distinct value of `row_keys`,
    a column per distinct value of `column_keys` (both in the order of the cells), each
    entry the cell's `values` times `scale` at `digits` decimals, several values joined
    by `join` (e.g. pass1.x -> pass4.x); a true / false figure as yes / no. `where`:
    {column: value} the cells must match ('a|b': either).
    Raises ReportError when two cells fall on one entry or a key is not a column."""
    rows = sorted(rows, key=lambda r: r.get('cell', 0))
    for key, value in (where or {}).items():
        rows = [r for r in rows if _same_level(r.get(key), value)]
    present = set().union(*(r.keys() for r in rows)) if rows else set()
    for key in list(row_keys) + list(column_keys) + list(values) + list(where or {}):
        if key not in present:
            raise ReportError('%s: not a column of the results (columns: %s)'
                              % (key, ', '.join(sorted(present))))
    lines, columns, entries = [], [], {}
    for r in rows:
        line = tuple(_fmt(r.get(k)) for k in row_keys)
        column = tuple(_fmt(r.get(k)) for k in column_keys)
        if line not in lines:
            lines.append(line)
        if column not in columns:
            columns.append(column)
        if (line, column) in entries:
            raise ReportError('two cells at %s / %s: add a --where or a key' % (
                ', '.join(line), ', '.join(column)))
        if r.get('status') != 'ok':
            entries[line, column] = 'failed'
            continue
        entries[line, column] = join.join(_entry(r.get(v), scale, digits) for v in values)
    head = '| %s | %s |' % (' / '.join(row_keys), ' | '.join(' '.join(c) for c in columns))
    out = [head, '|%s' % ('---|' * (len(columns) + 1))]
    for line in lines:
        out.append('| %s | %s |' % (' / '.join(line), ' | '.join(
            entries.get((line, c), '-') for c in columns)))
    return '\n'.join(out) + '\n'


def _entry(value, scale, digits):
    if isinstance(value, bool):
        return 'yes' if value else 'no'
    return '%.*f' % (digits, value * scale) if _finite(value) else '-'


def _same_level(value, wanted):
    """A results.csv value against a --where text: one of its '|'-separated
    alternatives ('15' matches 15.0)."""
    for text in str(wanted).split('|'):
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            try:
                if float(text) == float(value):
                    return True
            except ValueError:
                pass
        elif str(value) == text:
            return True
    return False


def table(folder, row_keys, column_keys, values, scale=1.0, digits=3, where=None,
          join=' -> '):
    """pivot_table of a study folder's results.csv (`study table DIR ...`)."""
    _, rows = load(folder)
    return pivot_table(rows, row_keys, column_keys, values, scale, digits, where, join)
