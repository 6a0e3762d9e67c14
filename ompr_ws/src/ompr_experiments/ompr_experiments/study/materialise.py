"""One cell's values as the files and per-node parameters a run takes.

A cell is a flat {address: value} (study.spec). `materialise` turns it into what
scripts/run_experiment.sh and the batch CLI take: a gains file and a robot file with the
cell's gains.* / robot.* values written over the base files, a `--params` file (the spec's
base file with the cell's node parameters in their node sections), the run options, and
the per-node parameters checked by the batch mode's own code (cli.batch.batch_parameters,
i.e. prepare_run: unknown keys, ranges, loadable robot and gains files). The same function
runs on the client (the check before a study starts) and on the workers (the run), so both
see the same numbers.
"""

import copy
import dataclasses
import functools
import hashlib
import json
import os
import re

import yaml

from .spec import FILES, NODES, RUN_DEFAULTS, RUN_OPTIONS


class CellError(ValueError):
    """A cell the batch mode's checks refuse: names the address where it can."""


def split(parameters):
    """(run options, {node: {name: value}}, {'gains': {key: v}, 'robot': {key: v}},
    robot_file or None) of a cell's flat parameters."""
    run = dict(RUN_DEFAULTS)
    nodes = {}
    files = {name: {} for name in FILES}
    robot_file = None
    for address, value in parameters.items():
        if address in RUN_OPTIONS:
            run[address] = value
        elif address == 'robot_file':
            robot_file = value
        else:
            head, _, rest = address.partition('.')
            if head in FILES:
                files[head][rest] = value
            else:
                nodes.setdefault(head, {})[rest] = value
    return run, nodes, files, robot_file


def set_dotted(data, key, value):
    """data[k1][k2]...[kn] = value for key 'k1.k2...kn' (missing mappings created)."""
    parts = key.split('.')
    node = data
    for part in parts[:-1]:
        if not isinstance(node.get(part), dict):
            node[part] = {}
        node = node[part]
    node[parts[-1]] = copy.deepcopy(value)


def file_digest(path):
    """sha256 of a file's bytes (hex), or None if it cannot be read."""
    try:
        with open(path, 'rb') as stream:
            return hashlib.sha256(stream.read()).hexdigest()
    except OSError:
        return None


def base_files(base, robot_file=None):
    """(robot file, gains file) a cell starts from: the cell's robot_file, else the base
    parameter file's, else the packages' defaults."""
    from ompr_contour_ctrl.core.controller_config import default_gains_file
    from ompr_kinematics.core.robot_model import default_robot_file

    def given(node, key):
        for section in (node, '**'):
            if base.get(section, {}).get(key):
                return str(base[section][key])
        return None
    robot = robot_file or given('servo_plant', 'robot_file') or default_robot_file()
    gains = given('contour_controller', 'gains_file') or default_gains_file()
    return os.path.abspath(robot), os.path.abspath(gains)


def _derived(base_file, overrides, workdir, kind):
    """The base YAML file with the dotted overrides, written once per content into
    workdir (content-addressed name); the base file itself when there are none."""
    if not overrides:
        return base_file
    with open(base_file, encoding='utf-8') as stream:
        data = yaml.safe_load(stream)
    for key, value in sorted(overrides.items()):
        set_dotted(data, key, value)
    text = yaml.safe_dump(data, sort_keys=True)
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    path = os.path.join(workdir, '%s_%s.yaml' % (kind, digest))
    if not os.path.exists(path):
        _write_atomic(path, text)
    return path


def _write_atomic(path, text):
    tmp = '%s.%d.tmp' % (path, os.getpid())
    with open(tmp, 'w', encoding='utf-8') as stream:
        stream.write(text)
    os.replace(tmp, path)


@functools.lru_cache(maxsize=1)
def _per_axis_plant_fields():
    """PlantOptions fields that take a scalar or a 5-vector (the servo_plant node declares
    them as double arrays) and those that are plain floats."""
    from ompr_sim_plant.core.plant import PlantOptions
    vectors, floats = set(), set()
    for f in dataclasses.fields(PlantOptions):
        text = str(f.type)
        if 'Sequence' in text:
            vectors.add(f.name)
        elif f.type is float or text == 'float':
            floats.add(f.name)
    return vectors, floats


@functools.lru_cache(maxsize=64)
def _planner_types(path, presets_file=None):
    """{planner parameter name: type of its default} for the cell's path type."""
    from ompr_contour_ctrl.core.trajectories import (SURFACE_PARAMS, TIMING_PARAMS,
                                                     resolve_spec)
    try:
        path_type = resolve_spec(path, presets_file=presets_file).path_type
    except (ValueError, KeyError):
        return {}                     # the check names the bad path
    specs = [(s.qualified(path_type.name), s) for s in path_type.params]
    specs += [(s.name, s) for s in TIMING_PARAMS + SURFACE_PARAMS]
    return {name: type(s.default) for name, s in specs}


@functools.lru_cache(maxsize=64)
def path_type_name(path, presets_file=None):
    """The path type of a path name ('arc' -> 'arc', a preset -> its type), or None."""
    from ompr_contour_ctrl.core.trajectories import resolve_spec
    try:
        return resolve_spec(path, presets_file=presets_file).path_type.name
    except (ValueError, KeyError):
        return None


def other_path_types(name, path_type):
    """Whether a planner parameter name is qualified with another path type than the
    cell's ('arc.sweep' in a line cell): a study sweeping paths gives every path type its
    own parameters, and each cell takes those of its type."""
    from ompr_contour_ctrl.core.trajectories import PATH_TYPES
    head = name.partition('.')[0]
    return '.' in name and head in PATH_TYPES and head != path_type


def typed_node_values(nodes, path):
    """The node values as the nodes declare them: a scalar for a per-axis plant option
    given for all five axes, ints written where a float is declared as floats (ROS 2
    parameter files are typed: `mass_scale: 1` would not set a double); planner
    parameters of other path types than the cell's left out (other_path_types)."""
    vectors, floats = _per_axis_plant_fields()
    out = {node: dict(values) for node, values in nodes.items()}
    if 'trajectory_planner' in out:
        planner = out['trajectory_planner']
        path_type = path_type_name(path, planner.get('presets_file'))
        out['trajectory_planner'] = {k: v for k, v in planner.items()
                                     if not other_path_types(k, path_type)}
    plant = out.get('servo_plant', {})
    for name, value in plant.items():
        if name in vectors:
            items = value if isinstance(value, list) else [value] * 5
            plant[name] = [float(v) for v in items]
        elif name in floats and isinstance(value, int) and not isinstance(value, bool):
            plant[name] = float(value)
    planner = out.get('trajectory_planner', {})
    if planner:
        types = _planner_types(path, planner.get('presets_file'))
        for name, value in planner.items():
            if types.get(name) is float and isinstance(value, int) and \
                    not isinstance(value, bool):
                planner[name] = float(value)
    return out


def materialise(parameters, base, workdir, out_dir, cache=None):
    """Write the cell's files into workdir; return (run options, per-node parameters as
    the batch mode's checks give them, params file, gains file, robot file). cache: a
    core.run_cache.RunCache for the checks' loading (a worker's, kept across cells).

    Raises CellError with the checks' reason (file names of workdir replaced by what they
    hold, node keys written as study addresses)."""
    from ompr_experiments.cli.batch import batch_parameters
    from ompr_experiments.cli.prepare_run import RunConfigError
    run, nodes, files, robot_file = split(parameters)
    if 'path' not in run:
        raise CellError('path: every cell needs a path (fixed or an axis)')
    robot_base, gains_base = base_files(base, robot_file)
    os.makedirs(workdir, exist_ok=True)
    robot = _derived(robot_base, files['robot'], workdir, 'robot')
    gains = _derived(gains_base, files['gains'], workdir, 'gains')
    user = copy.deepcopy(base)
    for node, values in typed_node_values(nodes, run['path']).items():
        user.setdefault(node, {}).update(values)
    if robot != robot_base or robot_file:
        for node in ('servo_plant', 'contour_controller', 'serial_inverse_solver'):
            user.setdefault(node, {})['robot_file'] = robot
    if gains != gains_base:
        user.setdefault('contour_controller', {})['gains_file'] = gains
    text = yaml.safe_dump({('/**' if node == '**' else node): {'ros__parameters': values}
                           for node, values in user.items()}, sort_keys=True)
    params = os.path.join(workdir, 'params_%s.yaml' % hashlib.sha256(
        text.encode()).hexdigest()[:16])
    if not os.path.exists(params):
        _write_atomic(params, text)
    try:
        checked = batch_parameters(run['path'], run['strategy'], out_dir,
                                   duration=run.get('duration'), passes=run.get('passes'),
                                   rate=run['rate'], seed=run['seed'], params=params,
                                   cache=cache)
    except RunConfigError as error:
        raise CellError(readable(str(error), {params: 'the cell\'s parameters',
                                              gains: 'the gains file (%s with the cell\'s '
                                              'gains.* values)' % gains_base,
                                              robot: 'the robot file (%s with the cell\'s '
                                              'robot.* values)' % robot_base}))
    plant = checked.get('servo_plant', {})
    _check_plant_options(plant)
    return run, checked, params, gains, robot


def _check_plant_options(plant):
    """The plant option values the batch loop would refuse (PlantOptions.validated)."""
    from ompr_experiments.core.batch import PLANT_OPTION_PARAMETERS
    from ompr_sim_plant.core.plant import PlantOptions
    options = {k: plant[k] for k in PLANT_OPTION_PARAMETERS if k in plant}
    try:
        PlantOptions(**options).validated()
    except (TypeError, ValueError) as error:
        raise CellError('servo_plant: %s' % error)


_NODE_KEY = re.compile(r'(/\*\*|%s)\.ros__parameters\.' % '|'.join(NODES))


def readable(message, names):
    """A check's message with the cell's files named by what they hold and
    `node.ros__parameters.key` written as the study address `node.key`."""
    for path, text in names.items():
        message = message.replace(path + ': ', '').replace(path, text)
    return _NODE_KEY.sub(lambda m: m.group(1) + '.', message)


def canonical(value):
    """JSON text of a value with sorted keys (the hashing form)."""
    return json.dumps(value, sort_keys=True, separators=(',', ':'), default=str)
