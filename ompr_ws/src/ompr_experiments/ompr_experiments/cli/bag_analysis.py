"""bag_tool's analysis subcommands: report, plot, compare, export, surface.

Every metric is computed from the bag itself: the contour error from the recorded true
tool pose (/ompr/tool_pose) against the exact reference path rebuilt from the recorded
task reference, independent of the controller's own estimate (/ompr/contour_error).
"""

import json
import math
import os
import sys

from ompr_experiments.bag_reader import BagReadError, read_run
from ompr_experiments.cli.bag_export import export, export_arguments
from ompr_experiments.cli.bag_warnings import (completeness_warnings, paper_warnings,
                                               print_warnings)
from ompr_experiments.core import metrics, paper_results


def _figures():
    """ompr_experiments.core.figures (matplotlib), imported by the commands that draw: it
    takes ~1.5 s, and `bag_tool report` (run after every experiment) needs none of it."""
    from ompr_experiments.core import figures
    return figures


def _fail(command, error):
    print('bag_tool %s: error: %s' % (command, error), file=sys.stderr)
    return 1


def _read(command, bag):
    try:
        return read_run(bag)
    except BagReadError as error:
        raise SystemExit(_fail(command, error))


# ------------------------------------------------------------------------------- report
def report_arguments(parser):
    parser.add_argument('bag', help='bag directory of one run')
    parser.add_argument('--json', action='store_true', help='print the metrics as JSON')
    parser.add_argument('--brief', action='store_true', help='one line')


def brief_line(m):
    return ('max contour error %.4f mm (rms %.4f, 3-D %.4f), max velocity error X %.3f / '
            'Y %.3f mm/s, %.1f s' % (m['max_contour_error_mm'], m['rms_contour_error_mm'],
                                     m['max_contour_error_3d_mm'],
                                     m['max_velocity_error_x_mm_s'],
                                     m['max_velocity_error_y_mm_s'], m['duration_s']))


def passes_line(m, limit=12):
    """Per-pass max contour errors of a multi-pass run, one line ('' for one pass)."""
    passes = m.get('passes') or []
    if not passes:
        return ''
    shown = passes if len(passes) <= limit else passes[:limit // 2] + [None] + \
        passes[-(limit // 2):]
    items = ['...' if p is None else '%d: %.5f' % (p['pass'], p['max_contour_error_mm'])
             for p in shown]
    return 'max contour error per pass (mm): ' + ', '.join(items)


# The plant's real-time figures on /diagnostics (servo_plant._values), in report order;
# numbers as the plant formats them.
_DEADLINE_KEYS = ('step', 'final_step', 'late', 'missing', 'stale', 'held', 'overruns',
                  'deadline_misses', 'deadline_misses_allowed', 'deadline_miss_limit',
                  'worst_late_steps', 'worst_lag_ms', 'latency_ms.mean', 'latency_ms.p50',
                  'latency_ms.p99', 'latency_ms.max')


def realtime_deadlines(bag):
    """The real-time deadline figures of a run, or None for a lock-step / batch run.

    From the last /diagnostics status of the plant in the bag (it publishes one when the
    run ends, complete or stopped): counts of late, missing, stale and held commands,
    overruns, deadline misses against the allowed number, the worst lateness (steps) and
    lag behind the wall clock (ms), command latency; plus `stopped_by` and `stop_reason`,
    the code and text of the first stop fault (/ompr/fault, severity stop) if any.
    """
    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message
    from diagnostic_msgs.msg import DiagnosticArray
    from ompr_experiments.bag_reader import mcap_file
    from ompr_msgs.msg import Fault
    values, stop = None, None
    try:
        with open(mcap_file(bag), 'rb') as stream:
            for _, channel, message in make_reader(stream).iter_messages(
                    topics=['/diagnostics', '/ompr/fault']):
                if channel.topic == '/ompr/fault':
                    fault = deserialize_message(message.data, Fault)
                    if fault.severity == Fault.SEVERITY_STOP and stop is None:
                        stop = fault
                    continue
                for status in deserialize_message(message.data, DiagnosticArray).status:
                    if status.hardware_id == 'ompr_sim_plant':
                        values = {kv.key: kv.value for kv in status.values}
                        values['message'] = status.message
    except Exception as error:     # the mcap reader and rclpy raise several exception types
        raise SystemExit(_fail('report', 'cannot read /diagnostics of %s: %s' % (bag, error)))
    if not values or values.get('mode') != 'realtime':
        return None
    out = {}
    for key in _DEADLINE_KEYS:
        if values.get(key, '') != '':
            text = values[key]
            out[key.replace('.', '_')] = float(text) if '.' in text or 'e' in text \
                else int(text)
    out['status'] = values['message']
    out['stopped_by'] = stop.code if stop is not None else None
    out['stop_reason'] = stop.message if stop is not None else None
    return out


def deadline_line(d):
    """The real-time figures in one line."""
    text = ('real time: late %d, missing %d, stale %d, held %d, overruns %d; deadline '
            'misses %d (allowed %s); worst lateness %d steps, worst lag %.3f ms' % (
                d.get('late', 0), d.get('missing', 0), d.get('stale', 0), d.get('held', 0),
                d.get('overruns', 0), d.get('deadline_misses', 0),
                d.get('deadline_misses_allowed', '?'), d.get('worst_late_steps', 0),
                d.get('worst_lag_ms', 0.0)))
    if 'latency_ms_p99' in d:
        text += '; command latency p50 %.3f / p99 %.3f / max %.3f ms' % (
            d['latency_ms_p50'], d['latency_ms_p99'], d['latency_ms_max'])
    if d.get('stopped_by'):
        text += '; STOPPED (%s): %s' % (d['stopped_by'], d['stop_reason'])
    return text


def report(args):
    data = _read('report', args.bag)
    m = metrics.run_metrics(data, os.path.abspath(args.bag))
    warnings = completeness_warnings(args.bag, data)
    print_warnings('report', warnings)
    if warnings:
        m['warnings'] = warnings
    deadlines = realtime_deadlines(args.bag) if data.run.get('mode') == 'realtime' else None
    if deadlines is not None:
        m['realtime'] = deadlines
    if args.json:
        print(json.dumps(m, indent=2))
    elif args.brief:
        print('%s %s: %s' % (m['path'], m['strategy'], brief_line(m)))
        if m.get('passes'):
            print('  %s' % passes_line(m))
        if deadlines is not None:
            print('  %s' % deadline_line(deadlines))
    else:
        print('bag:       %s' % m['bag'])
        for key in ('run_id', 'path', 'strategy', 'mode', 'seed', 'control_rate'):
            if key in data.run:
                print('%-10s %s' % (key + ':', data.run[key]))
        for key, value in m.items():
            if isinstance(value, float):
                print('%-28s %.6g' % (key, value))
        if data.error_magnitude.size:
            print('%-28s %.6g' % ('controller_estimate_max_mm', data.error_magnitude.max() * 1e3))
        if m.get('passes'):
            print('passes:    %d (max / rms contour error mm, max 3-D mm, window s)'
                  % m['pass_count'])
            for p in m['passes']:
                print('  pass %3d  %.6f  %.6f  %.6f  [%.3f, %.3f]'
                      % (p['pass'], p['max_contour_error_mm'], p['rms_contour_error_mm'],
                         p['max_contour_error_3d_mm'], p['start_s'], p['end_s']))
            if 'settle_max_contour_error_mm' in m:
                print('  settle after the last pass (tool lifted, not in the figures above): '
                      'max %.6f' % m['settle_max_contour_error_mm'])
        if deadlines is not None:
            print(deadline_line(deadlines))
    return 0


# --------------------------------------------------------------------------------- plot
def plot_arguments(parser):
    parser.add_argument('bags', nargs='+', help='bag directories (any paths and strategies)')
    parser.add_argument('--out', required=True, help='directory for the PNG figures')


def plot(args):
    runs = [_read('plot', bag) for bag in args.bags]
    for path in _figures().paper_figures(runs, args.out):
        print(path)
    return 0


# ------------------------------------------------------------------------------ compare
def compare_arguments(parser):
    parser.add_argument('bags', nargs='+', help='bag directories to compare')
    parser.add_argument('--config', help="experiment matrix YAML with the paper's figures "
                        '(default: the package\'s paper_experiments.yaml)')
    parser.add_argument('--json', dest='json_out', help='write results.json here')
    parser.add_argument('--markdown', help='write the results table (markdown) here')
    parser.add_argument('--figures', help='write the figures into this directory')


def compare(args):
    from ompr_experiments.paper import default_config_file
    try:
        config = paper_results.load_paper_config(args.config or default_config_file())
    except paper_results.PaperConfigError as error:
        return _fail('compare', error)
    runs = [_read('compare', bag) for bag in args.bags]
    entries = [metrics.run_metrics(run, os.path.abspath(bag))
               for run, bag in zip(runs, args.bags)]
    document = paper_results.results(entries, config['paper'])
    warnings = ['%s: %s' % (bag, text) for bag, run in zip(args.bags, runs)
                for text in completeness_warnings(bag, run)]
    warnings += paper_warnings(list(zip(args.bags, runs)), config)
    print_warnings('compare', warnings)
    table = paper_results.markdown_table(document)
    if warnings:
        document['warnings'] = warnings
        table += '\n' + ''.join('- warning: %s\n' % text for text in warnings)
    if args.json_out:
        with open(args.json_out, 'w', encoding='utf-8') as stream:
            json.dump(document, stream, indent=2)
    if args.markdown:
        with open(args.markdown, 'w', encoding='utf-8') as stream:
            stream.write(table)
    else:
        print(table, end='')
    if args.figures:
        _figures().paper_figures(runs, args.figures)
    return 0


# ------------------------------------------------------------------------------ surface
def surface_arguments(parser):
    parser.add_argument('bag', help='bag directory of one run (a CCOS tool path)')
    parser.add_argument('--mirror-diameter', type=float, default=None,
                        help='m (default: the path\'s mirror_diameter, else 0.4)')
    parser.add_argument('--fwhm', type=float, default=0.01,
                        help='m, full width at half maximum of the Gaussian tool '
                             'influence function (default 0.01)')
    parser.add_argument('--figure', help='PNG file for the removal maps and the PSD')
    parser.add_argument('--pass', dest='pass_number', type=int, default=None,
                        help='multi-pass run: the pass whose removal is computed (default: '
                             'the last)')
    parser.add_argument('--json', action='store_true')


def surface(args):
    from ompr_experiments.core.surface import surface_report
    data = _read('surface', args.bag)
    geometry = data.task.path_parameters.get('geometry', {})
    diameter = args.mirror_diameter or geometry.get('mirror_diameter') or 0.4
    if not (diameter > 0 and math.isfinite(diameter)):
        return _fail('surface', '--mirror-diameter must be positive')
    time, position, velocity = data.tool_time, data.tool_position, data.tool_velocity
    title = '%s %s' % (data.path, data.strategy)
    windows = metrics.pass_windows(data.task.path_parameters)
    if windows is not None:                  # one pass: its window (the tool is lifted between)
        number = len(windows) if args.pass_number is None else args.pass_number
        if not 1 <= number <= len(windows):
            return _fail('surface', '--pass must be in 1..%d' % len(windows))
        a, b = windows[number - 1]
        keep = (time >= a - 1e-9) & (time <= b + 1e-9)
        time, position, velocity = time[keep], position[keep], velocity[keep]
        title += ' pass %d' % number
    elif args.pass_number not in (None, 1):
        return _fail('surface', 'the run has one pass')
    planned_position, planned_velocity = metrics.reference_at(data.task, time)
    out = surface_report(time, position, time, planned_position, diameter, args.fwhm,
                         actual_velocity=velocity, planned_velocity=planned_velocity,
                         figure=args.figure, title=title)
    if args.json:
        print(json.dumps(out, indent=2, default=float))
    else:
        print(surface_text(out))
    return 0


def surface_text(out):
    """The text report of `bag_tool surface`: every figure of the JSON one, nested ones
    under dotted names (error.rms_nm, error.pv_nm, error.msf_rms_nm, ...), the surface
    error first."""
    rows = []

    def walk(prefix, value):
        if isinstance(value, dict):
            for key, item in value.items():
                walk('%s.%s' % (prefix, key) if prefix else key, item)
        elif isinstance(value, (list, tuple)):
            if all(isinstance(v, (int, float)) or v is None for v in value):
                rows.append((prefix, ', '.join('-' if v is None else '%.6g' % v
                                               for v in value)))
        elif isinstance(value, bool) or value is None or isinstance(value, str):
            rows.append((prefix, '-' if value is None else str(value)))
        elif isinstance(value, (int, float)):
            rows.append((prefix, '%.6g' % value))
    e = out['error']
    head = ('surface error in the clear aperture: RMS %.4g nm, PV %.4g nm, MSF RMS %.4g nm '
            '(band %g-%g mm)' % (e['rms_nm'], e['pv_nm'], e['msf_rms_nm'],
                                 e['msf_band_m'][0] * 1e3, e['msf_band_m'][1] * 1e3))
    walk('', {k: v for k, v in out.items() if k != 'maps'})
    return '\n'.join([head] + ['%-32s %s' % row for row in rows])


SUBCOMMANDS = [
    ('report', 'metrics of one run computed from the bag (true tool pose vs exact path)',
     report_arguments, report),
    ('plot', "the paper's figures (contour error, X/Y velocity error, driving forces)",
     plot_arguments, plot),
    ('compare', "the results table of several runs beside the paper's figures",
     compare_arguments, compare),
    ('export', 'one CSV per topic of the bag (every topic, or --topics)', export_arguments,
     export),
    ('surface', 'material removal map and surface error (RMS, PV, mid-spatial ripple)',
     surface_arguments, surface),
]
