"""Check the options of one experiment run and write its ROS parameter file.

    python -m ompr_experiments.cli.prepare_run --path arc --strategy ff_ccc --out DIR \\
        [--duration S] [--passes N] [--rate HZ] [--mode lockstep|realtime] [--seed N] \\
        [--params FILE] [--profile NAME] --write RUN_PARAMS.yaml

Used by scripts/run_experiment.sh before any node starts. Every problem is reported with
what is wrong and where (option, file, key) and exit status 2; nothing is written then.
On success it writes the parameter file of the run's nodes and prints shell assignments
(ROBOT_FILE=..., GAINS_FILE=...) for the script.
"""

import argparse
import math
import os
import shlex
import sys

import yaml

from ompr_contour_ctrl.core.controller_config import (STRATEGIES, ControllerConfigError,
                                                      default_gains_file,
                                                      load_controller_config)
from ompr_contour_ctrl.core.trajectories import PathParameterError, resolve_spec
from ompr_contour_ctrl.nodes.trajectory_planner import parameter_names
from ompr_kinematics.core.robot_model import RobotConfigError, default_robot_file, load_robot

GRAPH_NODES = ('trajectory_planner', 'serial_inverse_solver', 'servo_plant',
               'contour_controller', 'recorder')
MODES = ('lockstep', 'realtime')


class RunConfigError(ValueError):
    pass


def _node_parameters(data, source):
    """{node: {name: value}} of a ROS 2 parameter file, with its structure checked."""
    if not isinstance(data, dict):
        raise RunConfigError('%s: the top level must map node names to '
                             '{ros__parameters: {...}}' % source)
    out = {}
    for node, section in data.items():
        name = str(node).lstrip('/')
        if name != '**' and name not in GRAPH_NODES:
            raise RunConfigError('%s: %s: not a node of the graph (known: /**, %s)'
                                 % (source, node, ', '.join(GRAPH_NODES)))
        if not isinstance(section, dict) or set(section) != {'ros__parameters'} or \
                not isinstance(section['ros__parameters'], dict):
            raise RunConfigError('%s: %s: must be a mapping with exactly one key '
                                 'ros__parameters holding the parameters' % (source, node))
        for key, value in section['ros__parameters'].items():
            values = value if isinstance(value, list) else [value]
            if isinstance(value, dict) or any(isinstance(v, (dict, list)) for v in values):
                raise RunConfigError('%s: %s.ros__parameters.%s: must be a scalar or a list '
                                     'of scalars (write dotted names: surface.type)'
                                     % (source, node, key))
            if any(isinstance(v, float) and not math.isfinite(v) for v in values):
                raise RunConfigError('%s: %s.ros__parameters.%s: must be finite, got %r'
                                     % (source, node, key, value))
        out.setdefault(name, {}).update(section['ros__parameters'])
    return out


def load_parameter_file(path):
    """{node: {name: value}} of a user parameter file; RunConfigError naming the problem."""
    if not os.path.isfile(path):
        raise RunConfigError('%s: parameter file does not exist' % path)
    try:
        with open(path, encoding='utf-8') as stream:
            data = yaml.safe_load(stream)
    except yaml.YAMLError as error:
        raise RunConfigError('%s: not valid YAML: %s' % (path, str(error).replace('\n', ' ')))
    return _node_parameters(data or {}, path)


def load_profile(name):
    """({node: {name: value}}, file) of a plant profile (ompr_sim_plant.core.profiles: a
    shipped name such as 'prototype', or a .yaml file), checked like a --params file; a
    profile may not use a /** section (it would reach every node)."""
    from ompr_sim_plant.core.profiles import ProfileError, profile_file
    try:
        path = str(profile_file(name))
    except ProfileError as error:
        raise RunConfigError(str(error)) from None
    values = load_parameter_file(path)
    if '**' in values:
        raise RunConfigError('%s: /**: a profile sets node sections only' % path)
    _check_node_parameters(values, path)
    return values, path


def _merged(params, node):
    merged = dict(params.get('**', {}))
    merged.update(params.get(node, {}))
    return merged


def _node_parameter_names():
    """{node: the parameter names it declares} of the graph's nodes other than the planner
    (whose names depend on the path type and are checked above)."""
    from ompr_contour_ctrl.nodes import contour_controller
    from ompr_experiments.nodes import recorder
    from ompr_kinematics.nodes import serial_inverse_solver
    from ompr_sim_plant.nodes import servo_plant
    return {'serial_inverse_solver': serial_inverse_solver.PARAMETER_NAMES,
            'servo_plant': servo_plant.PARAMETER_NAMES,
            'contour_controller': contour_controller.PARAMETER_NAMES,
            'recorder': recorder.PARAMETER_NAMES}


def _check_node_parameters(user, source):
    """An unknown key in a node's section (or in /**) of the user's file: RunConfigError
    naming file, node, key and the node's parameters (the nodes would refuse it too, but
    only once started)."""
    from ompr_kinematics.ros_common import unknown_parameters
    for node, names in _node_parameter_names().items():
        for section in ('**', node):
            unknown = unknown_parameters(user.get(section, {}), names)
            if unknown:
                raise RunConfigError('%s: %s.ros__parameters.%s: unknown parameter of node %s '
                                     '(a typo? its parameters: %s)' % (
                                         source, '/**' if section == '**' else node,
                                         unknown[0], node, ', '.join(sorted(names))))


def prepare(options):
    """Validate everything; return (run parameter dict, robot file, gains file)."""
    if options.strategy not in STRATEGIES:
        raise RunConfigError('--strategy: unknown strategy %r (known: %s)'
                             % (options.strategy, ', '.join(STRATEGIES)))
    if options.mode not in MODES:
        raise RunConfigError('--mode: must be lockstep or realtime, got %r' % options.mode)
    if not (options.rate > 0 and math.isfinite(options.rate)):
        raise RunConfigError('--rate: must be a positive number of Hz, got %r' % options.rate)
    period_ns = round(1e9 / options.rate)
    if abs(period_ns * options.rate - 1e9) > 1e-3:
        raise RunConfigError('--rate: %g Hz is not a whole number of nanoseconds per period'
                             % options.rate)
    if options.seed < 0:
        raise RunConfigError('--seed: must be >= 0, got %d' % options.seed)
    if options.duration is not None and not options.duration > 0:
        raise RunConfigError('--duration: must be positive, got %r' % options.duration)
    if options.passes is not None and not 1 <= options.passes <= 10000:
        raise RunConfigError('--passes: must be in 1..10000, got %r' % options.passes)
    out = os.path.abspath(options.out)
    if os.path.exists(out) and (not os.path.isdir(out) or os.listdir(out)):
        raise RunConfigError('--out: %s exists and is not an empty directory' % out)
    path = options.path
    if path.startswith('csv:'):
        csv_file = os.path.abspath(path[4:])
        if not os.path.isfile(csv_file):
            raise RunConfigError('--path: waypoint file %s does not exist' % csv_file)
        path = 'csv:' + csv_file
    user = load_parameter_file(options.params) if options.params else {}

    planner = _merged(user, 'trajectory_planner')
    if options.duration is not None:
        planner['duration'] = float(options.duration)
    if options.passes is not None:
        planner['passes'] = int(options.passes)
    overrides = {k: v for k, v in planner.items() if k not in ('path', 'presets_file',
                                                               'use_sim_time')}
    where = options.params or '--path %s' % path
    try:
        presets_file = planner.get('presets_file') or None
        path_type = resolve_spec(path, presets_file=presets_file).path_type
        known = set(parameter_names(path_type)) | {'use_sim_time'}
        for name in sorted(set(planner) - known):
            raise PathParameterError(name, 'not a parameter of path type %s (its parameters: '
                                     '%s)' % (path_type.name, ', '.join(sorted(known))))
        resolve_spec(path, overrides, presets_file=presets_file)
    except PathParameterError as error:
        raise RunConfigError('%s: trajectory_planner: invalid %s' % (where, error))
    _check_node_parameters(user, options.params)
    robot_file = str(_merged(user, 'servo_plant').get('robot_file') or default_robot_file())
    gains_file = str(_merged(user, 'contour_controller').get('gains_file') or default_gains_file())
    for node in ('serial_inverse_solver', 'servo_plant', 'contour_controller'):
        other = _merged(user, node).get('robot_file')
        if other and os.path.abspath(other) != os.path.abspath(robot_file):
            raise RunConfigError('%s: robot_file of %s (%s) differs from the plant\'s (%s): one '
                                 'robot per run' % (options.params, node, other, robot_file))
    def given_by(node, key):
        """'FILE: node.ros__parameters.key: ' when the user's file set it, else ''."""
        for section in (node, '**'):
            if key in user.get(section, {}):
                return '%s: %s.ros__parameters.%s: ' % (
                    options.params, '/**' if section == '**' else section, key)
        return ''
    try:
        load_robot(robot_file)
    except RobotConfigError as error:
        raise RunConfigError(given_by('servo_plant', 'robot_file') + str(error))
    try:
        load_controller_config(gains_file).strategy(options.strategy)
    except ControllerConfigError as error:
        raise RunConfigError(given_by('contour_controller', 'gains_file') + str(error))

    run = {
        'trajectory_planner': {'path': path},
        'serial_inverse_solver': {'robot_file': robot_file, 'exit_on_reject': True},
        'servo_plant': {'robot_file': robot_file, 'mode': options.mode,
                        'control_rate': float(options.rate), 'seed': int(options.seed),
                        'expected_subscribers': 2},
        'contour_controller': {'robot_file': robot_file, 'gains_file': gains_file,
                               'strategy': options.strategy,
                               'control_rate': float(options.rate),
                               'wait_for_recorder': True},
        # Log times in sim time (the plant's /clock), so a bag replays at the simulated
        # rate; the other nodes work on step indices and need no clock subscription.
        'recorder': {'use_sim_time': True, 'output': out, 'strategy': options.strategy,
                     'path': path,
                     'mode': options.mode, 'seed': int(options.seed),
                     'control_rate': float(options.rate), 'robot_file': robot_file,
                     'gains_file': gains_file},
    }
    if options.duration is not None:
        run['trajectory_planner']['duration'] = float(options.duration)
    if options.passes is not None:
        run['trajectory_planner']['passes'] = int(options.passes)
    # fidelity: the plant profile is a layer under the run's values (and the user's file)
    if getattr(options, 'profile', None):
        profile, _ = load_profile(options.profile)
        for node, values in profile.items():
            run[node] = dict(values, **run.get(node, {}))
    return run, robot_file, gains_file


def main(argv=None):
    parser = argparse.ArgumentParser(prog='prepare_run', description=__doc__.splitlines()[0])
    parser.add_argument('--path', required=True)
    parser.add_argument('--strategy', required=True)
    parser.add_argument('--out', required=True)
    parser.add_argument('--duration', type=float)
    parser.add_argument('--passes', type=int, help='passes of the same path (default 1)')
    parser.add_argument('--rate', type=float, default=1000.0)
    parser.add_argument('--mode', default='lockstep')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--params')
    parser.add_argument('--profile', help='plant profile: ideal (default), prototype or a '
                                          '.yaml file (ompr_sim_plant config/profiles)')
    parser.add_argument('--write', required=True, help='the run parameter file to write')
    options = parser.parse_args(argv)
    try:
        run, robot_file, gains_file = prepare(options)
    except RunConfigError as error:
        print('run_experiment: error: %s' % error, file=sys.stderr)
        return 2
    with open(options.write, 'w', encoding='utf-8') as stream:
        yaml.safe_dump({node: {'ros__parameters': values} for node, values in run.items()},
                       stream, sort_keys=False)
    print('ROBOT_FILE=%s' % shlex.quote(robot_file))
    print('GAINS_FILE=%s' % shlex.quote(gains_file))
    print('BAG_DIR=%s' % shlex.quote(run['recorder']['output']))
    return 0


if __name__ == '__main__':
    sys.exit(main())
