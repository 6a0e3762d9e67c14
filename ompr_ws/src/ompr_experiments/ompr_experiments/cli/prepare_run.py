"""Check the options of one experiment run and write its ROS parameter file.

    python -m ompr_experiments.cli.prepare_run --path arc --strategy ff_ccc --out DIR \\
        [--duration S] [--passes N] [--rate HZ] [--mode lockstep|realtime] [--seed N] \\
        [--params FILE] [--robot FILE] [--time-scaling smooth|constant] [--force] \\
        [--write RUN_PARAMS.yaml]

Used by scripts/run_experiment.sh before any node starts, and (`prepare`) by the batch
mode: one copy of every check. Everything is validated first (the options, the user's
parameter file, the robot and gains files, the whole reference trajectory as the planner
will sample it, including a CSV file's waypoints, and the output directory); every
problem is reported naming the option, file, key, value and the rule, with exit status 2,
and nothing is written then. On success it creates DIR and DIR/logs (after removing a
previous run's output with --force), writes the parameter file of the run's nodes
(default DIR/logs/run.yaml) and every node's merged parameters (DIR/logs/parameters.yaml,
stored in the bag by the recorder), and prints shell assignments (ROBOT_FILE=..., BAG_DIR=...,
TIMING=...) for the script.

Timing: the paper's paths (line, arc, spiral) run as in the paper's experiment matrix
(config/paper_experiments.yaml: time_scaling smooth, ramp_time 1 s, a bounded-jerk start
and stop, docs/assumptions.md A10); the other paths as their preset says (constant speed
unless set). `--time-scaling constant` gives the constant-speed form of eq. (57) (a
velocity step at the start), `--time-scaling smooth` the smooth start for any path. A
ramp_time not given explicitly is at most half the duration of a pass.
"""

import argparse
import math
import os
import shlex
import sys

import yaml

from ompr_contour_ctrl.core.controller_config import (STRATEGIES, ControllerConfigError,
                                                      default_gains_file)
from ompr_contour_ctrl.core.time_scaling import TIME_SCALINGS
from ompr_contour_ctrl.core.trajectories import (PathParameterError,
                                                 automatic_duration, build_path)
from ompr_contour_ctrl.nodes.trajectory_planner import parameter_names
from ompr_experiments.cli.run_output import (LOGS_DIR, OutputError, check_output,
                                             create_output)
from ompr_kinematics.core.robot_model import RobotConfigError, default_robot_file
from ompr_kinematics.core.samples import control_period_ns
from ompr_kinematics.ros.parameter_table import ParameterValueError
from ompr_experiments.core.run_cache import DIRECT
from ompr_experiments.node_parameters import check_parameter_file

GRAPH_NODES = ('trajectory_planner', 'serial_inverse_solver', 'servo_plant',
               'contour_controller', 'recorder', 'marker_publisher')
ROBOT_NODES = ('serial_inverse_solver', 'servo_plant', 'contour_controller', 'recorder',
               'marker_publisher')
MODES = ('lockstep', 'realtime')
PARAMETERS_FILE = 'parameters.yaml'     # in DIR/logs: every node's merged parameters (bag)
MAX_SEED = 2 ** 32 - 1                  # the nodes' seed range
OPTION_DEFAULTS = dict(duration=None, passes=None, rate=1000.0, mode='lockstep', seed=0,
                       params=None, robot=None, time_scaling=None, force=False, profile=None)
# The node parameters the run sets from an option (a user file may repeat them only with
# the same value: the nodes and the bag's run description must agree).
_OPTION_OF = {'path': '--path', 'duration': '--duration', 'passes': '--passes',
              'time_scaling': '--time-scaling', 'robot_file': '--robot',
              'control_rate': '--rate', 'mode': '--mode', 'seed': '--seed',
              'strategy': '--strategy', 'output': '--out'}
_FILE_KEYS = ('robot_file', 'gains_file', 'output')


class RunConfigError(ValueError):
    pass


def run_options(path, strategy, out, **values):
    """The options namespace `prepare` takes (OPTION_DEFAULTS for what is not given)."""
    unknown = set(values) - set(OPTION_DEFAULTS)
    if unknown:
        raise TypeError('unknown run options: %s' % ', '.join(sorted(unknown)))
    merged = dict(OPTION_DEFAULTS, **values)
    return argparse.Namespace(path=path, strategy=strategy, out=out, **merged)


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


def load_profile(name, path_type=None):
    """({node: {name: value}}, file) of a plant profile (ompr_sim_plant.core.profiles: a
    shipped name such as 'prototype', or a .yaml file), checked like a --params file (keys,
    types and ranges of the node tables); a profile may not use a /** section."""
    from ompr_sim_plant.core.profiles import ProfileError, profile_file
    try:
        path = str(profile_file(name))
    except ProfileError as error:
        raise RunConfigError(str(error)) from None
    values = load_parameter_file(path)
    if '**' in values:
        raise RunConfigError('%s: /**: a profile sets node sections only' % path)
    try:
        check_parameter_file(values, path, path_type)
    except ParameterValueError as error:
        raise RunConfigError(str(error)) from None
    return values, path


def load_parameter_file(path):
    """{node: {name: value}} of a user parameter file; RunConfigError naming the problem."""
    if not os.path.isfile(path):
        raise RunConfigError('%s: parameter file does not exist' % path)
    try:
        with open(path, encoding='utf-8') as stream:
            data = yaml.safe_load(stream)
    except yaml.YAMLError as error:
        raise RunConfigError('%s: not valid YAML: %s' % (path, str(error).replace('\n', ' ')))
    except (OSError, UnicodeDecodeError) as error:
        raise RunConfigError('%s: cannot read the parameter file: %s' % (path, error))
    return _node_parameters(data or {}, path)


def _merged(params, node):
    merged = dict(params.get('**', {}))
    merged.update(params.get(node, {}))
    return merged


def node_parameters(run, user):
    """{node: merged parameters}: the user's /** section, the run's values, the user's
    node section (the precedence of the graph's two --params-file arguments)."""
    out = {}
    for node, values in run.items():
        merged = dict(user.get('**', {}))
        merged.update(values)
        merged.update(user.get(node, {}))
        out[node] = merged
    return out


def _given_by(user, source, node, key):
    """'FILE: node.ros__parameters.key' when the user's file sets it, else ''."""
    for section in (node, '**'):
        if key in user.get(section, {}):
            return '%s: %s.ros__parameters.%s' % (source, '/**' if section == '**' else section,
                                                  key)
    return ''


def rate_limits():
    """(lowest, highest) control rate, Hz, both the plant and the controller accept (their
    control_rate descriptors)."""
    from ompr_contour_ctrl.nodes.contour_controller import PARAMETERS as controller
    from ompr_sim_plant.nodes.servo_plant import PARAMETERS as plant
    low, high = zip(plant['control_rate'].range, controller['control_rate'].range)
    return max(low), min(high)


def _check_options(options):
    """The options themselves (no files read yet)."""
    if options.strategy not in STRATEGIES:
        raise RunConfigError('--strategy: unknown strategy %r (known: %s)'
                             % (options.strategy, ', '.join(STRATEGIES)))
    if options.mode not in MODES:
        raise RunConfigError('--mode: must be lockstep or realtime, got %r' % options.mode)
    rate = options.rate
    if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
        raise RunConfigError('--rate: must be a positive number of Hz, got %r' % (rate,))
    low, high = rate_limits()
    if not low <= rate <= high:
        raise RunConfigError('--rate %g: outside %g..%g Hz, the control rates servo_plant and '
                             'contour_controller accept (their control_rate parameters)'
                             % (rate, low, high))
    try:
        control_period_ns(rate)
    except ValueError as error:
        raise RunConfigError('--rate %s' % error) from None
    if not 0 <= options.seed <= MAX_SEED:
        raise RunConfigError('--seed: must be in 0..%d, got %d' % (MAX_SEED, options.seed))
    duration = options.duration
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise RunConfigError('--duration: must be a positive number of seconds, got %r'
                             % duration)
    if options.passes is not None and not 1 <= options.passes <= 10000:
        raise RunConfigError('--passes: must be in 1..10000, got %r' % options.passes)
    if options.time_scaling is not None and options.time_scaling not in TIME_SCALINGS:
        raise RunConfigError('--time-scaling: must be one of %s, got %r'
                             % (', '.join(TIME_SCALINGS), options.time_scaling))


def _path_option(text):
    """The --path value with a csv file made absolute (RunConfigError when it is missing)."""
    path = text.strip()
    if not path:
        raise RunConfigError('--path: empty (a preset such as arc, a path type, or '
                             'csv:FILE)')
    if path.startswith('csv:'):
        name = path[4:].strip()
        if not name:
            raise RunConfigError('--path csv: needs the waypoint file name: --path csv:FILE '
                                 '(rows x, y[, z] in m)')
        csv_file = os.path.abspath(os.path.expanduser(name))
        if not os.path.isfile(csv_file):
            raise RunConfigError('--path csv:%s: waypoint file %s does not exist'
                                 % (name, csv_file))
        path = 'csv:' + csv_file
    return path


def matrix_planner_parameters(path, load=DIRECT):
    """The planner parameters of `path` in the paper's experiment matrix
    (paper_experiments.yaml `paths.<path>.planner`: the paper's paths' smooth start), {}
    for a path the matrix does not run. load: a core.run_cache.RunCache."""
    from ompr_experiments.paper import default_config_file
    from ompr_experiments.core.paper_results import PaperConfigError
    try:
        config = load.paper_config(default_config_file())
    except PaperConfigError as error:
        raise RunConfigError('the experiment matrix: %s' % error)
    return dict((config['paths'].get(path) or {}).get('planner') or {})


def _pass_duration(spec):
    """s of one pass of a resolved spec (the automatic length / speed when unset)."""
    if spec.duration is not None:
        return float(spec.duration)
    return automatic_duration(build_path(spec).length, spec.speed, spec.sample_period)


def _timing_defaults(path, planner, options, where, load):
    """(planner parameters the run adds, text of the timing in force): the matrix's
    parameters of the paper's paths where the user's file sets none of them, and a
    ramp_time (unless given) of at most half the duration of a pass."""
    added = {}
    from_matrix = not planner.get('presets_file') and 'time_scaling' not in planner
    if from_matrix:
        added.update({k: v for k, v in matrix_planner_parameters(path, load).items()
                      if k not in planner})
    merged = dict(planner, **added)
    overrides = {k: v for k, v in merged.items() if k not in ('path', 'presets_file',
                                                             'use_sim_time')}
    try:
        spec = load.resolve(path, overrides, planner.get('presets_file') or None)
        if spec.time_scaling != 'smooth':
            return added, 'constant speed (eq. 57: a velocity step at the start)'
        ramp = spec.ramp_time
        if 'ramp_time' not in planner:
            ramp = min(float(spec.ramp_time), 0.5 * _pass_duration(spec))
            if ramp != spec.ramp_time or 'ramp_time' in added:
                added['ramp_time'] = ramp
    except PathParameterError as error:
        raise RunConfigError(_describe(error, planner, options, where))
    if options.time_scaling is not None:
        source = '--time-scaling smooth'
    elif where['given']('time_scaling'):
        source = where['given']('time_scaling')
    elif 'time_scaling' in added:
        source = 'the paper matrix, paper_experiments.yaml'
    else:
        source = 'the path preset'
    return added, 'smooth start and stop, ramp %g s (%s)' % (ramp, source)


def _describe(error, planner, options, where):
    """Where a PathParameterError comes from: the option, the user's file, or the path."""
    name = error.parameter
    for option, key in (('duration', 'duration'), ('passes', 'passes'),
                        ('time_scaling', 'time_scaling')):
        if name == key and getattr(options, option) is not None:
            return '--%s %s: %s' % (option.replace('_', '-'), getattr(options, option),
                                    error.reason)
    if name == 'path':                 # (a csv file's problem names the file)
        return '--path%s: %s' % ('' if options.path.startswith('csv:') else ' ' + options.path,
                                 error.reason)
    if where['file'] and name in planner:
        return '%s: %r: %s' % (where['given'](name), planner[name], error.reason)
    return '--path %s: parameter %s: %s' % (options.path, name, error.reason)


def _check_trajectory(path, planner, options, where, load):
    """Resolve and sample the whole reference as the planner will (a CSV file's waypoints,
    a duration that is a whole number of sample periods, the ramp, the passes)."""
    overrides = {k: v for k, v in planner.items() if k not in ('path', 'presets_file',
                                                              'use_sim_time')}
    try:
        presets_file = planner.get('presets_file') or None
        path_type = load.resolve(path, None, presets_file).path_type
        known = set(parameter_names(path_type)) | {'use_sim_time'}
        for name in sorted(set(planner) - known):
            raise PathParameterError(name, 'not a parameter of path type %s (its parameters: '
                                     '%s)' % (path_type.name, ', '.join(sorted(known))))
        return load.plan(path, overrides, presets_file)
    except PathParameterError as error:
        raise RunConfigError(_describe(error, planner, options, where))


def _same(a, b, key):
    if key in _FILE_KEYS and isinstance(a, str) and isinstance(b, str):
        return os.path.abspath(os.path.expanduser(a)) == os.path.abspath(os.path.expanduser(b))
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and \
            not isinstance(a, bool) and not isinstance(b, bool):
        return float(a) == float(b)
    return a == b


def _check_option_conflicts(run, user, source):
    """A user file value of a parameter the run sets from an option must equal it."""
    for node, values in run.items():
        for key, value in values.items():
            option = _OPTION_OF.get(key)
            given = _given_by(user, source, node, key) if option else ''
            if given and not _same(_merged(user, node)[key], value, key):
                raise RunConfigError('%s: %r, but the run sets %s.%s to %r (%s): give it '
                                     'once, with %s' % (given, _merged(user, node)[key], node,
                                                        key, value, option, option))


def _robot_and_gains(options, user, source, load):
    """(robot file, gains file), both loaded and checked."""
    if options.robot:
        robot_file = os.path.abspath(os.path.expanduser(options.robot))
        if not os.path.isfile(robot_file):
            raise RunConfigError('--robot: robot file %s does not exist' % robot_file)
    else:
        robot_file = str(_merged(user, 'servo_plant').get('robot_file') or default_robot_file())
        for node in ROBOT_NODES:
            other = _merged(user, node).get('robot_file')
            if other and not _same(other, robot_file, 'robot_file'):
                raise RunConfigError('%s: %s differs from the plant\'s robot_file (%s): one '
                                     'robot per run (--robot FILE sets every node\'s)'
                                     % (_given_by(user, source, node, 'robot_file'), other,
                                        robot_file))
    gains_file = str(_merged(user, 'contour_controller').get('gains_file') or default_gains_file())
    try:
        load.robot(robot_file)
    except RobotConfigError as error:
        given = '--robot: ' if options.robot else \
            (_given_by(user, source, 'servo_plant', 'robot_file') + ': ').lstrip(': ')
        raise RunConfigError(given + str(error))
    try:
        load.controller_config(gains_file).strategy(options.strategy)
    except ControllerConfigError as error:
        given = _given_by(user, source, 'contour_controller', 'gains_file')
        raise RunConfigError((given + ': ' if given else '') + str(error))
    return robot_file, gains_file


def prepare(options, cache=None):
    """Validate everything; return a dict: run (the per-node parameters of the run),
    robot_file, gains_file, out (absolute), removals (what --force removes from out),
    timing (text), plan (the reference as the planner samples it), user (the --params
    file's {node: parameters}). RunConfigError naming option, file, key, value and rule.
    cache: a core.run_cache.RunCache (a study worker's), default plain loading."""
    load = cache or DIRECT
    _check_options(options)
    path = _path_option(options.path)
    try:
        out, removals = check_output(options.out, options.force)
    except OutputError as error:
        raise RunConfigError(str(error))
    user = load_parameter_file(options.params) if options.params else {}
    where = {'file': options.params,
             'given': lambda key: _given_by(user, options.params, 'trajectory_planner', key)}
    run_planner = {'path': path}
    for key in ('duration', 'passes', 'time_scaling'):
        if getattr(options, key) is not None:
            run_planner[key] = getattr(options, key)
    _check_option_conflicts({'trajectory_planner': run_planner}, user, options.params)
    planner = dict(_merged(user, 'trajectory_planner'), **run_planner)
    added, timing = _timing_defaults(path, planner, options, where, load)
    planner.update(added)
    run_planner.update(added)
    reference = _check_trajectory(path, planner, options, where, load)
    path_type = load.resolve(path, None, planner.get('presets_file') or None).path_type
    try:            # every node's section: known keys, types and ranges (the node tables)
        check_parameter_file(user, options.params, path_type)
    except ParameterValueError as error:
        raise RunConfigError(str(error))
    robot_file, gains_file = _robot_and_gains(options, user, options.params, load)

    robot = {'robot_file': robot_file}
    run = {
        'trajectory_planner': run_planner,
        'serial_inverse_solver': dict(robot, exit_on_reject=True),
        # expected_subscribers on /joint_states: the controller, the recorder and the
        # marker_publisher
        'servo_plant': dict(robot, mode=options.mode, control_rate=float(options.rate),
                            seed=int(options.seed), expected_subscribers=3),
        'contour_controller': dict(robot, gains_file=gains_file, strategy=options.strategy,
                                   control_rate=float(options.rate), wait_for_recorder=True),
        'marker_publisher': dict(robot, wait_for_recorder=True),
        # Log times in sim time (the plant's /clock), so a bag replays at the simulated
        # rate; the other nodes work on step indices and need no clock subscription.
        'recorder': dict(robot, use_sim_time=True, output=out, strategy=options.strategy,
                         path=path, mode=options.mode, seed=int(options.seed),
                         control_rate=float(options.rate), gains_file=gains_file,
                         parameters_file=os.path.join(out, LOGS_DIR, PARAMETERS_FILE)),
    }
    # fidelity: the plant profile is a layer under the run's values (and the user's file)
    if options.profile:
        profile, _ = load_profile(options.profile, path_type)
        for node, values in profile.items():
            run[node] = dict(values, **run.get(node, {}))
    _check_option_conflicts(run, user, options.params)
    return {'run': run, 'robot_file': robot_file, 'gains_file': gains_file, 'out': out,
            'removals': removals, 'timing': timing, 'plan': reference, 'user': user}


def build_parser():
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
    parser.add_argument('--robot', help='robot description YAML for every node')
    parser.add_argument('--time-scaling', dest='time_scaling', choices=TIME_SCALINGS)
    parser.add_argument('--force', action='store_true',
                        help="remove a previous run's output from --out first")
    parser.add_argument('--profile', help='plant profile: ideal (default), prototype or a '
                                          '.yaml file (ompr_sim_plant config/profiles)')
    parser.add_argument('--write', help='the run parameter file to write (default: '
                        'OUT/logs/run.yaml)')
    return parser


def main(argv=None):
    options = build_parser().parse_args(argv)
    try:
        prepared = prepare(options)
        if prepared['removals']:
            print('run_experiment: --force: removing the previous run in %s: %s'
                  % (prepared['out'], ', '.join(prepared['removals'])), file=sys.stderr)
        create_output(prepared['out'], prepared['removals'])
    except (RunConfigError, OutputError) as error:
        print('run_experiment: error: %s' % error, file=sys.stderr)
        return 2
    out = prepared['out']
    write = options.write or os.path.join(out, LOGS_DIR, 'run.yaml')
    run = prepared['run']
    for path, nodes in ((write, run),
                        (run['recorder']['parameters_file'],
                         node_parameters(run, prepared['user']))):
        with open(path, 'w', encoding='utf-8') as stream:
            yaml.safe_dump({node: {'ros__parameters': values} for node, values in nodes.items()},
                           stream, sort_keys=False)
    params = os.path.abspath(options.params) if options.params else ''
    for name, value in (('ROBOT_FILE', prepared['robot_file']),
                        ('GAINS_FILE', prepared['gains_file']), ('BAG_DIR', out),
                        ('LOG_DIR', os.path.join(out, 'logs')), ('RUN_PARAMS', write),
                        ('USER_PARAMS', params), ('TIMING', prepared['timing'])):
        print('%s=%s' % (name, shlex.quote(str(value))))
    return 0


if __name__ == '__main__':
    try:
        sys.exit(main())
    except KeyboardInterrupt:          # Ctrl-C while checking: the script reports it
        sys.exit(130)
