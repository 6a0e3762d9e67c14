"""The cells of a study: its axes expanded, each cell's key, and the check of every cell
before anything runs.

Axes combine as a product, the first axis outermost; inside an axis:
  grid    the product of its lists (first key outermost)
  zip     the i-th value of every list together
  cases   one cell per label with its values (the label in the column `name`, default case)
  random  `count` draws, each address from its distribution (numpy default_rng(seed):
          uniform, normal, log_uniform = exp(uniform(log low, log high)), choice)
  seeds   the run option seed over a list
A cell's key is a hash of everything that decides its result: its parameters, the spec's
base parameter file, the contents of the robot and gains files it starts from, the mode,
the analyses, and the project version; a finished key is not run again (resume).
"""

import hashlib
import itertools
import math
import tempfile
from dataclasses import dataclass

import numpy as np

from .materialise import CellError, base_files, canonical, file_digest, materialise, split
from .spec import SpecError


@dataclass
class Cell:
    index: int
    key: str
    values: dict          # the swept columns of this cell (case labels included)
    parameters: dict      # every address: fixed values, then the axes' values

    def label(self):
        """'strategy=pid, path=arc' (the swept values), for messages."""
        return ', '.join('%s=%s' % (k, _short(v)) for k, v in self.values.items()) or \
            'the only cell'


def _short(value):
    if isinstance(value, float):
        return '%.6g' % value
    return str(value)


def project_version():
    """The version of the project (ompr_experiments' package version): part of every
    cell key, so that a new release runs every cell again."""
    from importlib.metadata import PackageNotFoundError, version
    for name in ('ompr-experiments', 'ompr_experiments'):
        try:
            return version(name)
        except PackageNotFoundError:
            continue
    import pathlib
    import re
    xml = pathlib.Path(__file__).resolve().parents[2] / 'package.xml'
    try:
        match = re.search(r'<version>([^<]+)</version>', xml.read_text(encoding='utf-8'))
        return match.group(1) if match else 'unknown'
    except OSError:
        return 'unknown'


def axis_points(axis):
    """[(columns, values)] of one axis: the columns it adds to the table and the
    addresses it sets, per point."""
    if axis.kind in ('grid', 'seeds'):
        names = list(axis.values)
        return [(dict(zip(names, combo)), dict(zip(names, combo)))
                for combo in itertools.product(*(axis.values[n] for n in names))]
    if axis.kind == 'zip':
        names = list(axis.values)
        return [({n: axis.values[n][i] for n in names}, {n: axis.values[n][i] for n in names})
                for i in range(len(axis.values[names[0]]))]
    if axis.kind == 'cases':
        out = []
        for label, entry in axis.values.items():
            columns = {axis.name: label}
            columns.update(entry)
            out.append((columns, dict(entry)))
        return out
    return _draws(axis)


def _draws(axis):
    """The points of a random axis (every address drawn `count` times, in spec order)."""
    rng = np.random.default_rng(axis.seed)
    columns = {}
    for address, (name, args) in axis.draws.items():
        if name == 'uniform':
            x = rng.uniform(args[0], args[1], axis.count)
        elif name == 'normal':
            x = rng.normal(args[0], args[1], axis.count)
        elif name == 'log_uniform':
            x = np.exp(rng.uniform(math.log(args[0]), math.log(args[1]), axis.count))
        else:
            picks = rng.integers(0, len(args), axis.count)
            columns[address] = [args[int(i)] for i in picks]
            continue
        columns[address] = [float(v) for v in x]
    return [({a: columns[a][i] for a in columns}, {a: columns[a][i] for a in columns})
            for i in range(axis.count)]


def cell_key(spec, parameters, digests, version):
    """sha256 (first 20 hex digits) of what decides a cell's result."""
    text = canonical({'parameters': parameters, 'base': spec.base, 'files': digests,
                      'mode': spec.mode, 'analysis': sorted(spec.analysis),
                      'compose': spec.graph.get('compose', False), 'version': version})
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def expand(spec, extra=None):
    """Every cell of the spec, in order (extra: {address: value} added to each cell, the
    tuner's trial values)."""
    points = [axis_points(axis) for axis in spec.axes]
    version = project_version()
    digests_of = {}
    cells = []
    for index, combo in enumerate(itertools.product(*points) if points else [()]):
        values, parameters = {}, dict(spec.fixed)
        for columns, addresses in combo:
            values.update(columns)
            parameters.update(addresses)
        if extra:
            parameters.update(extra)
        robot_file = parameters.get('robot_file')
        if robot_file not in digests_of:
            robot, gains = base_files(spec.base, robot_file)
            digests_of[robot_file] = {'robot': file_digest(robot), 'gains': file_digest(gains)}
        key = cell_key(spec, parameters, digests_of[robot_file], version)
        cells.append(Cell(index=index, key=key, values=values, parameters=parameters))
    return cells


def _signature(spec, cell):
    """What a cell's check depends on beyond numbers drawn at random: cells with the same
    signature pass or fail the structural checks together."""
    drawn = set()
    for axis in spec.axes:
        if axis.kind == 'random':
            drawn |= {a for a, (name, _) in axis.draws.items() if name != 'choice'}
        if axis.kind == 'seeds':
            drawn.add('seed')
    return canonical({a: (None if a in drawn else v) for a, v in cell.parameters.items()})


def check_cells(spec, cells, workdir=None):
    """Run the batch mode's checks (materialise) on one cell of each signature and on
    the plant options of every cell; SpecError(file, 'cell N (values)', reason) for the
    first cell refused. Nothing is simulated."""
    if not cells:
        raise SpecError(spec.source, 'axes', 'the spec has no cell')
    for cell in cells:
        run, _, _, _ = split(cell.parameters)
        if 'path' not in run:
            raise SpecError(spec.source, 'fixed.path', 'every cell needs a path (in fixed '
                            'or an axis)')
        for address in ('duration', 'rate'):
            if address in run and not run[address] > 0:
                raise SpecError(spec.source, _where(spec, address), '%s must be positive, '
                                'got %r (cell %d: %s)' % (address, run[address], cell.index,
                                                          cell.label()))
        if run.get('command_delay', 0) < 0:
            raise SpecError(spec.source, _where(spec, 'command_delay'), 'command_delay >= 0, '
                            'got %r' % run['command_delay'])
    _check_planner_types(spec, cells)
    from ompr_experiments.core.run_cache import RunCache
    cache = RunCache()               # the files and plans the cells share, loaded once
    seen = set()
    with tempfile.TemporaryDirectory(prefix='ompr_study_check_') as tmp:
        for cell in cells:
            signature = _signature(spec, cell)
            try:
                if signature in seen:
                    _plant_only(cell)
                    continue
                seen.add(signature)
                materialise(cell.parameters, spec.base, workdir or tmp, tmp + '/out', cache)
            except CellError as error:
                raise SpecError(spec.source, 'cell %d (%s)' % (cell.index, cell.label()),
                                str(error))
    return len(seen)


def _check_planner_types(spec, cells):
    """A planner parameter qualified with a path type no cell runs would never be used."""
    from .materialise import other_path_types, path_type_name
    types = {path_type_name(c.parameters['path'], c.parameters.get(
        'trajectory_planner.presets_file')) for c in cells}
    for cell in cells[:1]:
        for address in cell.parameters:
            head, _, name = address.partition('.')
            if head == 'trajectory_planner' and all(other_path_types(name, t) for t in types):
                raise SpecError(spec.source, _where(spec, address), 'a parameter of path '
                                'type %s, and no cell runs that type (paths: %s)' % (
                                    name.partition('.')[0],
                                    ', '.join(sorted(t for t in types if t))))


def _plant_only(cell):
    from .materialise import _check_plant_options, typed_node_values
    _, nodes, _, _ = split(cell.parameters)
    plant = typed_node_values({'servo_plant': nodes.get('servo_plant', {})},
                              cell.parameters.get('path', 'line'))['servo_plant']
    _check_plant_options(plant)


def _where(spec, address):
    """The spec key that sets an address (fixed or the axis), for messages."""
    for axis in spec.axes:
        if address in axis.addresses():
            return '%s.%s' % (axis.where, address)
    return 'fixed.%s' % address if address in spec.fixed else address


__all__ = ['Cell', 'expand', 'check_cells', 'cell_key', 'project_version', 'axis_points']
