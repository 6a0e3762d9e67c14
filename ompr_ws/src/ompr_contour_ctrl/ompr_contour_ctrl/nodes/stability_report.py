"""stability_report: poles, margins and the Lyapunov result of the contour control loops.

    ros2 run ompr_contour_ctrl stability_report                      # arc, every strategy
    ros2 run ompr_contour_ctrl stability_report --path spiral --strategy ccc
    ros2 run ompr_contour_ctrl stability_report --gains my_gains.yaml --json > report.json

A command-line tool (no ROS node): plans the path (a preset of config/paths.yaml, a path
type or csv:FILE), solves the inverse kinematics as the serial_inverse_solver does, and
runs ompr_contour_ctrl.core.stability on it (docs/stability.md):
  - every axis's single branch (eq. 36, Fig. 8): closed-loop poles, gain and phase
    margins of the current, speed and position loops, the check against the plant's
    exact discrete model;
  - per strategy, the cross-coupled loop of Fig. 7 linearised at --samples reference
    samples: spectral radius of the sampled closed loop, gain margin of the compensation
    (gain sweep and characteristic loci), phase margin, minimum return difference, and
    the Lyapunov equation of eq. (54) (P's smallest eigenvalue, positive definite or not);
    the worst case along the path.
Exit codes: 0 every analysed loop is stable, 1 some loop is unstable, 2 usage or input
error (bad file, unknown path or strategy, unreachable path).
"""

import argparse
import json
import math
import sys

import numpy as np

from ompr_kinematics.ros.parameter_table import (Param, ParameterTable, ParameterValueError,
                                             check_parameter_values)

_STRATEGY_ALL = 'all'
NODE_NAME = 'stability_report'
# The tool's options (--name with '-' for '_'): its --help, their check and the catalog's
# listing (ompr_experiments.cli.catalog) come from this table.
PARAMETERS = ParameterTable(NODE_NAME, [
    Param('path', 'arc', 'Path preset (line, arc, spiral, raster, ...), type or csv:FILE'),
    Param('strategy', _STRATEGY_ALL, 'pid, ccc, ff_ccc, ff_ccc_ilc or all (every strategy '
          'of the gains file)'),
    Param('gains', '', "Controller gains YAML (empty: the package's "
          'config/controller_gains.yaml)'),
    Param('robot', '', "Robot model YAML (empty: ompr_kinematics' config/ompr_robot.yaml)"),
    Param('presets', '', "Path presets YAML (empty: the package's config/paths.yaml)"),
    Param('control_rate', 1000.0, 'Control rate, as contour_controller', unit='Hz',
          range=(10.0, 20000.0)),
    Param('inner_steps', 5, "Plant inner steps per period, for the discrete cross-check, "
          'as servo_plant', range=(1, 200)),
    Param('samples', 25, 'Reference samples analysed, evenly spread, ends included',
          range=(1, 100000)),
    Param('delay_steps', 0, 'Control periods between measurement and command (0: '
          'lock-step; real-time latency study)', range=(0, 1000)),
    Param('eigenvalues', False, 'List every closed-loop eigenvalue of the worst sample'),
    Param('json', False, 'Print the whole report as JSON'),
])
PARAMETER_NAMES = PARAMETERS.names
_ARGPARSE_TYPES = {'double': float, 'integer': int, 'string': str}


def _parser():
    p = argparse.ArgumentParser(
        prog='stability_report',
        description='Closed-loop poles, gain/phase margins and the Lyapunov equation '
                    '(eq. 54) of the OMPR servo branches (eq. 36) and of the cross-coupled '
                    'contour loop (Fig. 7) linearised along a path.')
    for param in PARAMETERS:
        option = '--' + param.name.replace('_', '-')
        if param.type == 'bool':
            p.add_argument(option, action='store_true', help=param.description)
        else:
            p.add_argument(option, type=_ARGPARSE_TYPES[param.type], default=param.default,
                           help='%s (default: %s)' % (param.full_description(),
                                                      param.default or "''"))
    return p


def _fmt(value, spec='%.4g'):
    if value is None:
        return '-'
    if isinstance(value, str):
        return value
    value = float(value)
    if math.isinf(value):
        return 'inf'
    if math.isnan(value):
        return 'n/a'
    return spec % value


def _pole(z):
    z = complex(z)
    if abs(z.imag) < 1e-9 * max(abs(z), 1e-300):
        return '%.4g' % z.real
    return '%.4g%+.4gj' % (z.real, z.imag)


def _text(report, eigenvalues=False):
    out = []
    ap = out.append
    ap('Stability report: path %s (%d reference samples, %d analysed), control period %g ms, '
       'inner step %g ms, delay %d periods' % (
           report['path'] or '?', report['reference_samples'], report['analysed_samples'],
           report['control_period'] * 1e3, report['inner_step'] * 1e3, report['delay_steps']))
    ap('  robot: %s' % report['robot_file'])
    ap('  gains: %s' % report['gains_file'])
    ap('')
    ap('Single branch (eq. 36, Fig. 8), rigid load (legs: M_q(i,i) at the first pose):')
    ap('  %-9s %9s %8s %6s %-24s %-24s %-24s %s' % (
        'axis', 'inertia', 'slowest', 'zeta', 'current GM / PM @ wc', 'speed GM / PM @ wc',
        'position GM / PM @ wc', 'discrete check'))
    for b in report['objects']['branches']:
        cells = []
        for name in ('current', 'speed', 'position'):
            m = b.loops.get(name)
            cells.append('-' if m is None else '%s / %s deg @ %s' % (
                _fmt(m.gain_margin, '%.3g'), _fmt(m.phase_margin, '%.1f'),
                _fmt(m.gain_crossover, '%.4g')))
        d = b.discrete_position_margins
        ap('  %-9s %9.4g %8s %6.3f %-24s %-24s %-24s |eig-exp(ph)| %.1e, pos. PM %s deg (h)' % (
            b.axis, b.axis_inertia, _pole(b.slowest_pole), b.min_damping, cells[0], cells[1],
            cells[2], b.discrete_pole_mismatch, _fmt(d.phase_margin if d else None, '%.1f')))
        ap('  %-9s poles: %s%s' % ('', ', '.join(_pole(p) for p in sorted(
            b.poles, key=lambda z: (z.real, z.imag), reverse=True)),
            '' if b.stable else '   UNSTABLE'))
    ap('  (GM: gain factor, PM: degrees, wc: crossover in rad/s; the inertia in kg or kg m^2)')
    ap('')
    ap('Cross-coupled loop (Fig. 7, eqs. 37-44) linearised along the path, sampled at T:')
    ap('  %-8s %-6s %-17s %9s %8s %8s %-16s %7s %10s  %-22s %-22s' % (
        'strategy', 'stable', 'max|z| (t s)', 'max Re s', 'GM sweep', 'GM loci',
        'PM loci (t s)', 'wc', 'min s(I+L)', 'P_d eig min..max', 'P_c eig min..max'))
    for s in report['objects']['strategies']:
        w = s.worst
        sr = w['spectral_radius']
        if s.cross_coupling:
            gm = _fmt(w['gain_margin_upper']['value'], '%.3g')
            gl = _fmt(w['loci_gain_margin']['value'], '%.3g')
            pm = '%s deg (%s)' % (_fmt(w['loci_phase_margin']['value'], '%.1f'),
                                  _fmt(w['loci_phase_margin']['time'], '%.1f'))
            wc = _fmt(w['crossover']['value'], '%.4g')
            rd = _fmt(w['return_difference_min']['value'], '%.3f')
        else:
            gm = gl = pm = wc = rd = '-'

        def lyap(kind):
            x = w.get(kind + '_min_eigenvalue')
            if x is None:
                return '-'
            top = max(getattr(a, kind).max_eigenvalue for a in s.samples)
            return '%s..%s %s' % (_fmt(x['value'], '%.3g'), _fmt(top, '%.3g'),
                                  'PD' if x['positive_definite'] else 'NOT PD')
        ld, lc = lyap('lyapunov_discrete'), lyap('lyapunov_continuous')
        ap('  %-8s %-6s %-17s %9s %8s %8s %-16s %7s %10s  %-22s %-22s' % (
            s.strategy, 'yes' if s.stable else 'NO', '%.6f (%.1f)' % (sr['value'], sr['time']),
            _fmt(w['continuous_max_real']['value'], '%.4g'), gm, gl, pm, wc, rd, ld, lc))
        ap('  %-8s gain set %s: %s' % ('', s.gain_set, ', '.join(
            '%s=%s' % (k, v) for k, v in s.gains.items())))
        if eigenvalues:
            worst = max(s.samples, key=lambda a: a.spectral_radius)
            eig = sorted(worst.eigenvalues, key=abs, reverse=True)
            ap('  %-8s eigenvalues at t = %.3f s: %s' % ('', worst.time,
                                                         ', '.join(_pole(z) for z in eig)))
    ap('  (max|z|: spectral radius of the sampled closed loop; max Re s: its continuous '
       'counterpart; GM sweep: the factor')
    ap('   on the whole compensation that makes the loop unstable; loci: characteristic '
       'loci of L(e^jwT) at u_q;')
    ap('   min s(I+L): smallest return difference; P_d / P_c: eq. (54) with Q = I, '
       'discrete / continuous, balanced states)')
    return '\n'.join(out)


def _jsonable(value):
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items() if k != 'objects'}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else ('nan' if math.isnan(v) else
                                           ('inf' if v > 0 else '-inf'))
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def main(args=None):
    argv = sys.argv[1:] if args is None else list(args)
    try:
        from rclpy.utilities import remove_ros_args
        argv = remove_ros_args(['stability_report'] + argv)[1:]
    except ImportError:
        pass
    parser = _parser()
    opts = parser.parse_args(argv)
    try:
        check_parameter_values(PARAMETERS, vars(opts))
    except ParameterValueError as error:
        parser.error('--%s: %s' % (error.parameter.replace('_', '-'), error.reason))

    from ompr_kinematics.core.robot import OmprRobot
    from ompr_kinematics.core.robot_model import RobotConfigError, load_robot
    from ompr_kinematics.core.samples import control_period_ns
    from ompr_contour_ctrl.core.controller_config import (ControllerConfigError,
                                                          load_controller_config)
    from ompr_contour_ctrl.core.stability import stability_report
    from ompr_contour_ctrl.core.trajectories import PathParameterError, plan_trajectory

    try:
        model = load_robot(opts.robot or None)
        config = load_controller_config(opts.gains or None)
        if opts.strategy == _STRATEGY_ALL:
            strategies = list(config.strategies)
        else:
            config.strategy(opts.strategy)
            strategies = [opts.strategy]
        task = plan_trajectory(opts.path, presets_file=opts.presets or None).samples
        reference = OmprRobot(model).inverse_solution(task)
        period = control_period_ns(opts.control_rate) * 1e-9
    except (RobotConfigError, ControllerConfigError, PathParameterError, ValueError,
            OSError) as error:
        print('stability_report: error: %s' % error, file=sys.stderr)
        return 2
    report = stability_report(model, config, reference, period, strategies=strategies,
                              samples=opts.samples, inner_steps=opts.inner_steps,
                              delay=opts.delay_steps)
    report['path'] = report['path'] or opts.path
    stable = all(b.stable for b in report['objects']['branches']) and \
        all(s.stable for s in report['objects']['strategies'])
    if opts.json:
        print(json.dumps(_jsonable(report), indent=1, sort_keys=True))
    else:
        print(_text(report, opts.eigenvalues))
    return 0 if stable else 1


if __name__ == '__main__':
    sys.exit(main())
