"""One self-contained HTML report of recorded runs (`bag_tool html`): nothing is fetched
when it is viewed.

The page embeds the plotly.js bundle of the pinned `plotly` Python package
(requirements/python.txt; plotly.offline.get_plotlyjs) and the figure data as JSON, and
holds:
- the results table (core.paper_results: our figures beside the paper's, the markdown
  table of results.md as HTML);
- per path (runs grouped by path, strategies in the paper's order), one interactive plot
  per figure: contour error against time (one trace per run), X and Y velocity errors
  (two per run), the driving forces of the three UPS legs (three per run), and the X-Y
  view of the reference path (one trace) with each run's path, its deviation from the
  nearest path point magnified (one trace per run);
- a table per pass for multi-pass runs; the run description of each run.

The signals are those of `bag_tool report` and the PNG figures (core.metrics: the true
tool point against the exact path, the true minus the reference velocity). Time series
keep each bucket's minimum and maximum (at most `MAX_POINTS` points per trace, so every
peak stays visible); the X-Y traces keep evenly spaced samples. Millimetres in the plots.
"""

import html
import json
import math

import numpy as np
import yaml

from ompr_contour_ctrl.core.trajectories import path_from_parameters

from . import paper_results
from .metrics import contour_errors, velocity_errors

MAX_POINTS = 2000
XY_POINTS = 3000
COLORS = {'pid': '#d62728', 'ccc': '#1f77b4', 'ff_ccc': '#2ca02c', 'ff_ccc_ilc': '#9467bd'}
LABELS = {'pid': 'PID', 'ccc': 'CCC', 'ff_ccc': 'FF + CCC', 'ff_ccc_ilc': 'FF + CCC + ILC'}
LEG_DASH = ('solid', 'dash', 'dot')
FIGURE_KINDS = ('contour', 'velocity', 'forces', 'xy')


def plotly_js():
    """(the plotly.js bundle's text, its version) of the installed plotly package."""
    from plotly.offline import get_plotlyjs, get_plotlyjs_version
    return get_plotlyjs(), get_plotlyjs_version()


def envelope(t, y, buckets=MAX_POINTS // 2):
    """(t, y) reduced to the minimum and the maximum of each of `buckets` equal runs of
    samples, in time order (NaN samples ignored; an all-NaN run keeps one NaN: a gap)."""
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    n = y.shape[0]
    if n <= 2 * buckets:
        return t, y
    size = -(-n // buckets)
    pad = buckets * size - n
    rows = np.concatenate([y, np.full(pad, np.nan)]).reshape(buckets, size)
    finite = np.isfinite(rows)
    base = np.arange(buckets) * size
    hi = np.argmax(np.where(finite, rows, -np.inf), axis=1) + base
    lo = np.argmin(np.where(finite, rows, np.inf), axis=1) + base
    keep = np.unique(np.concatenate([hi, lo]))
    keep = keep[keep < n]
    return t[keep], y[keep]


def _even(count, limit):
    return np.unique(np.linspace(0, count - 1, min(count, limit)).round().astype(int))


def _values(a, digits=6):
    """JSON-ready list: `digits` significant digits, NaN and inf as null (a gap)."""
    out = []
    for v in np.asarray(a, float).tolist():
        out.append(float('%.*g' % (digits, v)) if math.isfinite(v) else None)
    return out


def _label(run):
    return LABELS.get(run.strategy, run.strategy)


def _line(x, y, name, color, dash='solid', group=None, width=1.2):
    trace = {'type': 'scatter', 'mode': 'lines', 'x': _values(x, 7), 'y': _values(y),
             'name': name, 'line': {'color': color, 'dash': dash, 'width': width}}
    if group:
        trace['legendgroup'] = group
    return trace


def _layout(title, xtitle, ytitle, **extra):
    layout = {'title': {'text': title}, 'xaxis': {'title': {'text': xtitle}},
              'yaxis': {'title': {'text': ytitle}}, 'height': 380,
              'margin': {'l': 70, 'r': 20, 't': 50, 'b': 50},
              'legend': {'orientation': 'h', 'y': -0.2}, 'template': None}
    layout.update(extra)
    return layout


def nice_gain(extent, error):
    """A magnification 1, 2 or 5 x 10^n that draws `error` (m) at about 5 % of `extent`."""
    if not (error > 0 and extent > 0):
        return 1.0
    raw = 0.05 * extent / error
    exponent = math.floor(math.log10(raw))
    for step in (5.0, 2.0, 1.0):
        if step * 10 ** exponent <= raw:
            return step * 10 ** exponent
    return 10.0 ** exponent


def _xy_figure(runs, signals, path_name, magnify):
    """Reference path + each run's path with its deviation from the nearest path point
    magnified (in X-Y, where the tool is on the mirror)."""
    task = runs[0].task
    path = path_from_parameters(task.path_name, task.path_parameters)
    extent = float(np.ptp(task.position[:, :2], axis=0).max())
    largest = max((float(np.nanmax(s['in_plane'])) for s in signals
                   if np.isfinite(s['in_plane']).any()), default=0.0)
    gain = magnify or nice_gain(extent, largest)
    rows = _even(task.position.shape[0], XY_POINTS)
    traces = [_line(task.position[rows, 0] * 1e3, task.position[rows, 1] * 1e3,
                    'reference path', '#444444', width=1.0)]
    for run, s in zip(runs, signals):
        keep = _even(run.tool_position.shape[0], XY_POINTS)
        keep = keep[np.isfinite(s['in_plane'][keep])]
        tool = run.tool_position[keep]
        nearest = path.nearest(tool).point
        shown = nearest + gain * (tool - nearest)
        traces.append(_line(shown[:, 0] * 1e3, shown[:, 1] * 1e3,
                            '%s (error x%g)' % (_label(run), gain),
                            COLORS.get(run.strategy, None), width=1.0))
    layout = _layout('%s: X-Y path, deviation from the path x%g' % (path_name, gain),
                     'X (mm)', 'Y (mm)', height=520)
    layout['yaxis']['scaleanchor'] = 'x'
    return {'traces': traces, 'layout': layout, 'gain': gain}


def path_figures(path_name, runs, magnify=None):
    """The four figures of one path: [{'id', 'kind', 'data', 'layout'}]."""
    signals = []
    for run in runs:
        in_plane, _, _ = contour_errors(run)
        signals.append({'in_plane': in_plane, 'dv': velocity_errors(run)})
    contour, velocity, forces = [], [], []
    for run, s in zip(runs, signals):
        color, name = COLORS.get(run.strategy), _label(run)
        t, y = envelope(run.tool_time, s['in_plane'] * 1e3)
        peak = np.nanmax(s['in_plane']) * 1e3 if np.isfinite(s['in_plane']).any() else math.nan
        contour.append(_line(t, y, '%s (max %.4f mm)' % (name, peak), color))
        for axis, dash in ((0, 'solid'), (1, 'dash')):
            t, y = envelope(run.tool_time, s['dv'][:, axis] * 1e3)
            velocity.append(_line(t, y, '%s %s' % (name, 'XY'[axis]), color, dash, run.strategy))
        for leg in range(3):
            t, y = envelope(run.time, run.effort[:, leg])
            forces.append(_line(t, y, '%s leg %d' % (name, leg + 1), color, LEG_DASH[leg],
                                run.strategy))
    xy = _xy_figure(runs, signals, path_name, magnify)
    figures = [
        ('contour', contour, _layout('%s: contour error' % path_name, 'time (s)',
                                     'contour error (mm)')),
        ('velocity', velocity, _layout('%s: velocity error X (solid), Y (dashed)' % path_name,
                                       'time (s)', 'velocity error (mm/s)')),
        ('forces', forces, _layout('%s: UPS leg driving forces (legs 1, 2, 3: solid, dashed, '
                                   'dotted)' % path_name, 'time (s)', 'force (N)')),
        ('xy', xy['traces'], xy['layout']),
    ]
    return [{'id': 'fig-%s-%s' % (kind, path_name), 'kind': kind, 'data': data,
             'layout': layout} for kind, data, layout in figures]


def _markdown_to_html(text):
    """The pipe tables of a markdown text as HTML tables (header row, separator, rows)."""
    out, rows = [], []

    def flush():
        if rows:
            head, body = rows[0], rows[2:]
            out.append('<table><thead><tr>%s</tr></thead><tbody>%s</tbody></table>' % (
                ''.join('<th>%s</th>' % html.escape(c) for c in head),
                ''.join('<tr>%s</tr>' % ''.join('<td>%s</td>' % html.escape(c) for c in r)
                        for r in body)))
            rows.clear()
    for line in text.splitlines():
        if line.startswith('|'):
            rows.append([c.strip() for c in line.strip().strip('|').split('|')])
        else:
            flush()
    flush()
    return '\n'.join(out)


def _pass_table(entry):
    head = ('pass', 'window s', 'max contour error mm', 'rms mm', 'max 3-D mm',
            'velocity error X mm/s', 'Y mm/s')
    rows = ''.join('<tr><td>%d</td><td>%.3f - %.3f</td><td>%.5f</td><td>%.5f</td><td>%.5f</td>'
                   '<td>%.4f</td><td>%.4f</td></tr>' % (
                       p['pass'], p['start_s'], p['end_s'], p['max_contour_error_mm'],
                       p['rms_contour_error_mm'], p['max_contour_error_3d_mm'],
                       p['max_velocity_error_x_mm_s'], p['max_velocity_error_y_mm_s'])
                   for p in entry['passes'])
    return '<table class="passes"><thead><tr>%s</tr></thead><tbody>%s</tbody></table>' % (
        ''.join('<th>%s</th>' % h for h in head), rows)


def _description(run, entry):
    fields = ['run_id', 'path', 'strategy', 'mode', 'seed', 'control_rate', 'robot_file']
    items = ''.join('<tr><th>%s</th><td>%s</td></tr>' % (k, html.escape(str(run.run[k])))
                    for k in fields if k in run.run)
    items += '<tr><th>bag</th><td>%s</td></tr>' % html.escape(str(entry.get('bag') or ''))
    parameters = run.run.get('parameters') or {}
    text = yaml.safe_dump(parameters, sort_keys=True, default_flow_style=False) \
        if parameters else '(none recorded)'
    return ('<details><summary>%s / %s</summary><table class="description">%s</table>'
            '<p>parameters of every node:</p><pre>%s</pre></details>' % (
                html.escape(run.path), html.escape(run.strategy), items, html.escape(text)))


_STYLE = """
body { font-family: sans-serif; margin: 1.5em auto; max-width: 1200px; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1.2em 0; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 3px 8px; text-align: right; }
th { background: #eee; } table.description th, table.description td { text-align: left; }
.plot { width: 100%; min-height: 380px; } pre { background: #f6f6f6; padding: 0.6em;
overflow-x: auto; font-size: 0.8em; } h2 { border-bottom: 1px solid #ccc; }
"""

_SCRIPT = """
(function () {
  var figures = JSON.parse(document.getElementById('ompr-figures').textContent);
  var config = {responsive: true, displaylogo: false};
  Promise.all(figures.map(function (f) {
    return Plotly.newPlot(f.id, f.data, f.layout, config);
  })).then(function () {
    window.OMPR_REPORT_READY = true;
  }, function (error) {
    console.error('plotting failed: ' + error);
  });
})();
"""


def build_report(runs, entries, paper=None, title='OMPR contour control report', magnify=None,
                 plotly=None):
    """The report's HTML text.

    `runs`: RunData of each run; `entries`: their metrics.run_metrics; `paper`: the paper
    section of the experiment matrix (paper_experiments.yaml) or None; `magnify`: the X-Y
    view's magnification (default: nice_gain per path); `plotly`: (js, version), default
    plotly_js(). Returns (html text, figures: [{'id', 'kind', 'path', 'traces'}]).
    """
    js, version = plotly or plotly_js()
    document = paper_results.results(entries, paper or {})
    path_key = paper_results._order(paper_results.PATH_ORDER)
    strategy_key = paper_results._order(paper_results.STRATEGY_ORDER)
    groups = {}
    for run, entry in zip(runs, entries):
        groups.setdefault(run.path, []).append((run, entry))
    body, figures, listing = [], [], []
    for path_name in sorted(groups, key=path_key):
        group = sorted(groups[path_name], key=lambda item: strategy_key(item[0].strategy))
        body.append('<h2>%s</h2>' % html.escape(path_name))
        for figure in path_figures(path_name, [run for run, _ in group], magnify):
            figures.append(figure)
            listing.append({'id': figure['id'], 'kind': figure['kind'], 'path': path_name,
                            'traces': len(figure['data'])})
            body.append('<div class="plot" id="%s"></div>' % figure['id'])
        for run, entry in group:
            if entry.get('passes'):
                body.append('<h3>%s / %s: per pass</h3>' % (html.escape(path_name),
                                                           html.escape(run.strategy)))
                body.append(_pass_table(entry))
    descriptions = ''.join(_description(run, entry) for run, entry in zip(runs, entries))
    data = json.dumps([{'id': f['id'], 'data': f['data'], 'layout': f['layout']}
                       for f in figures], allow_nan=False, separators=(',', ':'))
    page = ('<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            '<meta name="generator" content="ompr_experiments bag_tool html (plotly.js %s)">'
            '<title>%s</title><style>%s</style>\n<script>%s</script>\n</head><body>'
            '<h1>%s</h1><p>%d runs. Contour error: the true tool point against the exact '
            'reference path; velocity error: true minus reference tool velocity (world X, '
            'Y). Zoom with the mouse, double-click to reset.</p>'
            '<h2>Results</h2>%s%s<h2>Runs</h2>%s'
            '<script type="application/json" id="ompr-figures">%s</script>'
            '<script>%s</script></body></html>\n') % (
                html.escape(version), html.escape(title), _STYLE, js, html.escape(title),
                len(runs), _markdown_to_html(paper_results.markdown_table(document)),
                '\n'.join(body), descriptions, data.replace('</', '<\\/'), _SCRIPT)
    return page, listing
