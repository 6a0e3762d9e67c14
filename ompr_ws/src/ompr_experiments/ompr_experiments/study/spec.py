"""Study specs: one YAML file that describes a sweep, a Monte Carlo or a gain tuning.

A spec names a base parameter file (the `--params` format of scripts/run_experiment.sh),
the values every cell shares (`fixed`), the axes the cells differ by (`axes`: grid, zip,
cases, random draws, seeds), what to keep of each run (`metrics`, `per_pass`,
`analysis`) and how the cells run (`mode`: batch or graph). docs/studies.md documents the
format; `load_spec` reads and checks one and raises SpecError naming the file, the key and
the reason before anything runs.

A value is addressed by one name everywhere (fixed, axes, tune parameters):
  path, strategy, duration, passes, rate, seed     the run options of run_experiment.sh
  command_delay                                    control periods between a state and the
                                                   command computed from it (batch only)
  <node>.<parameter>                               a node parameter, e.g.
                                                   servo_plant.mass_scale,
                                                   trajectory_planner.arc.sweep
  gains.<key>... / robot.<key>...                  a key of the gains / robot YAML file, e.g.
                                                   gains.strategies.ff_ccc.cross_coupling_controller.kp
"""

import math
import os
import pathlib
from dataclasses import dataclass, field
from typing import Optional

import yaml

from ompr_kinematics.core.package_files import package_config_file

SPEC_KEYS = ('study', 'description', 'mode', 'base', 'fixed', 'axes', 'metrics', 'per_pass',
             'analysis', 'keep_bags', 'graph', 'tune', 'profile')
MODES = ('batch', 'graph')
# run option -> its type (the options of run_experiment.sh, plus the batch-only latency)
RUN_OPTIONS = {'path': str, 'strategy': str, 'duration': float, 'passes': int, 'rate': float,
               'seed': int, 'command_delay': int}
RUN_DEFAULTS = {'strategy': 'ff_ccc', 'rate': 1000.0, 'seed': 0, 'command_delay': 0}
NODES = ('trajectory_planner', 'serial_inverse_solver', 'servo_plant', 'contour_controller')
FILES = ('gains', 'robot')
# node parameters the study sets itself (from the run options) or that make no study
_RESERVED = {
    'trajectory_planner.path': 'use the run option path',
    'trajectory_planner.duration': 'use the run option duration',
    'trajectory_planner.passes': 'use the run option passes',
    'servo_plant.seed': 'use the run option seed',
    'servo_plant.control_rate': 'use the run option rate',
    'contour_controller.control_rate': 'use the run option rate',
    'contour_controller.strategy': 'use the run option strategy',
    'servo_plant.mode': 'a study runs lock-step (deterministic) cells',
    'servo_plant.robot_file': 'use robot_file (one robot per run for every node)',
    'contour_controller.robot_file': 'use robot_file',
    'serial_inverse_solver.robot_file': 'use robot_file',
}
# run_metrics figures a spec may keep (default: all of them)
RUN_FIGURES = ('max_contour_error_mm', 'rms_contour_error_mm', 'max_contour_error_3d_mm',
               'max_velocity_error_x_mm_s', 'max_velocity_error_y_mm_s',
               'settle_max_contour_error_mm', 'duration_s')
ANALYSES = ('margins', 'ilc_convergence')
DISTRIBUTIONS = {'uniform': 2, 'normal': 2, 'log_uniform': 2, 'choice': None}
AXIS_KINDS = ('grid', 'zip', 'cases', 'random', 'seeds')


class SpecError(ValueError):
    """A bad study spec: names the file, the key (dotted, with list indexes) and the reason."""

    def __init__(self, source, key, reason):
        self.source, self.key, self.reason = str(source), key, reason
        super().__init__('%s: %s: %s' % (source, key or '(top level)', reason))


@dataclass
class Axis:
    """One axis of a study. kind: grid | zip | cases | random | seeds; `values`: for grid
    and zip {address: [values]}, for cases {label: {address: value}}, for seeds
    {'seed': [seeds]}; for random `count`, `seed` and `draws` {address: (distribution,
    arguments)}; `name`: the column of a cases axis (default 'case')."""

    kind: str
    where: str
    values: dict = field(default_factory=dict)
    count: int = 0
    seed: int = 0
    draws: dict = field(default_factory=dict)
    name: str = 'case'

    def addresses(self):
        """The addresses this axis sets."""
        if self.kind == 'cases':
            out = []
            for entry in self.values.values():
                out += [a for a in entry if a not in out]
            return out
        if self.kind == 'random':
            return list(self.draws)
        return list(self.values)

    def columns(self):
        """Its columns in the results table (a cases axis: its label column too)."""
        return ([self.name] if self.kind == 'cases' else []) + self.addresses()


@dataclass
class StudySpec:
    name: str
    source: str
    text: str
    description: str = ''
    mode: str = 'batch'
    base_file: Optional[str] = None
    base: dict = field(default_factory=dict)      # {node or '**': {parameter: value}}
    fixed: dict = field(default_factory=dict)     # {address: value}
    axes: list = field(default_factory=list)
    metrics: tuple = RUN_FIGURES
    per_pass: bool = True
    analysis: tuple = ()
    keep_bags: bool = False
    graph: dict = field(default_factory=dict)     # {'compose': bool}
    tune: Optional[dict] = None

    def swept(self):
        """The columns that vary between cells (axes' addresses and case labels)."""
        out = []
        for axis in self.axes:
            out += [c for c in axis.columns() if c not in out]
        return out


def studies_dir():
    """The shipped specs: share/ompr_experiments/config/studies when installed, else the
    source tree's config/studies (the folder beside config/paper_experiments.yaml)."""
    anchor = package_config_file('ompr_experiments', 'paper_experiments.yaml',
                                 pathlib.Path(__file__).resolve().parents[2])
    return anchor.parent / 'studies'


def resolve_spec_file(name):
    """A spec file from a path, or from the name of a shipped spec ('quick_example')."""
    if os.path.isfile(name):
        return os.path.abspath(name)
    for candidate in (studies_dir() / name, studies_dir() / (name + '.yaml')):
        if candidate.is_file():
            return str(candidate)
    shipped = sorted(p.stem for p in studies_dir().glob('*.yaml')) \
        if studies_dir().is_dir() else []
    raise SpecError(name, None, 'no such spec file, nor a shipped spec of that name '
                    '(shipped: %s)' % ', '.join(shipped))


def load_spec(name) -> StudySpec:
    """Read and check a study spec (a file or a shipped spec's name).

    Raises SpecError(file, key, reason) for a structural problem, an unknown address, a
    wrong type, an empty or inconsistent axis, an unknown metric or analysis. The values
    of each cell are checked by the batch mode's own checks (cells.check_cells) before a
    study runs."""
    source = resolve_spec_file(name)
    with open(source, encoding='utf-8') as stream:
        text = stream.read()
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise SpecError(source, None, 'not valid YAML: %s' % str(error).replace('\n', ' '))
    if not isinstance(data, dict):
        raise SpecError(source, None, 'a spec is a mapping (study, mode, fixed, axes, ...)')
    for key in data:
        if key not in SPEC_KEYS:
            raise SpecError(source, key, 'unknown key (known: %s)' % ', '.join(SPEC_KEYS))
    spec = StudySpec(name=_name(data, source), source=source, text=text)
    spec.description = str(data.get('description') or '')
    spec.mode = data.get('mode', 'batch')
    if spec.mode not in MODES:
        raise SpecError(source, 'mode', 'must be batch or graph, got %r' % (spec.mode,))
    spec.base_file, spec.base = _base(data.get('base'), source)
    spec.base = _with_profile(data.get('profile'), spec.base, source)
    spec.fixed = _fixed(data.get('fixed'), source, spec.mode)
    spec.axes = [_axis(item, 'axes[%d]' % i, source, spec.mode)
                 for i, item in enumerate(_list(data.get('axes', []), source, 'axes'))]
    _check_axes_disjoint(spec, source)
    spec.metrics = _names(data.get('metrics'), RUN_FIGURES, source, 'metrics', RUN_FIGURES)
    spec.analysis = _names(data.get('analysis'), ANALYSES, source, 'analysis', ())
    spec.per_pass = _bool(data.get('per_pass', True), source, 'per_pass')
    spec.keep_bags = _bool(data.get('keep_bags', False), source, 'keep_bags')
    spec.graph = _graph(data.get('graph'), source)
    if 'tune' in data:
        from .tune_spec import check_tune
        spec.tune = check_tune(data['tune'], source, spec)
    return spec


def _name(data, source):
    name = data.get('study')
    if not isinstance(name, str) or not name.strip():
        raise SpecError(source, 'study', 'required: the study\'s name (a word)')
    if not all(c.isalnum() or c in '_-.' for c in name):
        raise SpecError(source, 'study', 'only letters, digits and _-. in a name, got %r'
                        % name)
    return name


def _base(value, source):
    if value in (None, ''):
        return None, {}
    if not isinstance(value, str):
        raise SpecError(source, 'base', 'must be the path of a --params file')
    path = value if os.path.isabs(value) else os.path.join(os.path.dirname(source), value)
    from ompr_experiments.cli.prepare_run import RunConfigError, load_parameter_file
    try:
        return os.path.abspath(path), load_parameter_file(path)
    except RunConfigError as error:
        raise SpecError(source, 'base', str(error))


def _with_profile(value, base, source):
    """The base parameters over a plant profile (`profile:` ideal, prototype or a .yaml
    file: ompr_sim_plant config/profiles, as run_experiment.sh --profile): the profile's
    node sections first, the base file's values over them."""
    if value in (None, ''):
        return base
    from ompr_experiments.cli.prepare_run import RunConfigError, load_profile
    if not isinstance(value, str):
        raise SpecError(source, 'profile', 'must be a profile name or a .yaml file')
    if value.endswith(('.yaml', '.yml')) and not os.path.isabs(value):
        value = os.path.join(os.path.dirname(source), value)
    try:
        profile, _ = load_profile(value)
    except RunConfigError as error:
        raise SpecError(source, 'profile', str(error))
    merged = {node: dict(values) for node, values in profile.items()}
    for node, values in base.items():
        merged.setdefault(node, {}).update(values)
    return merged


def _list(value, source, key):
    if not isinstance(value, list):
        raise SpecError(source, key, 'must be a list')
    return value


def _bool(value, source, key):
    if not isinstance(value, bool):
        raise SpecError(source, key, 'must be true or false, got %r' % (value,))
    return value


def _names(value, known, source, key, default):
    if value is None:
        return tuple(default)
    if value == 'all':
        return tuple(known)
    for i, name in enumerate(_list(value, source, key)):
        if name not in known:
            raise SpecError(source, '%s[%d]' % (key, i), 'unknown %r (known: %s)'
                            % (name, ', '.join(known)))
    return tuple(value)


def _graph(value, source):
    if value is None:
        return {'compose': False}
    if not isinstance(value, dict):
        raise SpecError(source, 'graph', 'must be a mapping (compose: true|false)')
    for key in value:
        if key != 'compose':
            raise SpecError(source, 'graph.%s' % key, 'unknown key (known: compose)')
    return {'compose': _bool(value.get('compose', False), source, 'graph.compose')}


def check_address(address, where, source, mode='batch'):
    """Refuse an address that names no run option, node parameter or file key."""
    if not isinstance(address, str) or not address:
        raise SpecError(source, where, 'an address is a name such as servo_plant.mass_scale')
    if address in RUN_OPTIONS or address == 'robot_file':
        if address == 'command_delay' and mode == 'graph':
            raise SpecError(source, '%s.%s' % (where, address), 'command_delay is batch mode '
                            'only: the lock-step graph applies each command at once')
        return
    head, _, rest = address.partition('.')
    if head in FILES:
        if not rest:
            raise SpecError(source, '%s.%s' % (where, address), 'name a key of the %s file, '
                            'e.g. %s' % (head, 'gains.strategies.ff_ccc.cross_coupling_'
                                         'controller.kp' if head == 'gains' else
                                         'robot.servo.legs.defaults.K_p'))
        return
    if head == 'recorder':
        raise SpecError(source, '%s.%s' % (where, address), 'the study runs the recorder '
                        'itself (keep_bags: true keeps the bags)')
    if head not in NODES or not rest:
        raise SpecError(source, '%s.%s' % (where, address), 'not an address: a run option '
                        '(%s, robot_file), <node>.<parameter> (nodes: %s) or gains.<key> / '
                        'robot.<key>' % (', '.join(RUN_OPTIONS), ', '.join(NODES)))
    if address in _RESERVED:
        raise SpecError(source, '%s.%s' % (where, address), 'set by the study: %s'
                        % _RESERVED[address])
    if head != 'trajectory_planner':      # the planner's names depend on the path type:
        names = node_parameter_names()[head]  # checked per cell (cells.check_cells)
        if rest not in names:
            raise SpecError(source, '%s.%s' % (where, address), 'unknown parameter of node '
                            '%s (its parameters: %s)' % (head, ', '.join(sorted(names))))


def node_parameter_names():
    """{node: its declared parameter names} (the nodes' PARAMETER_NAMES)."""
    from ompr_contour_ctrl.nodes import contour_controller
    from ompr_kinematics.nodes import serial_inverse_solver
    from ompr_sim_plant.nodes import servo_plant
    return {'serial_inverse_solver': serial_inverse_solver.PARAMETER_NAMES,
            'servo_plant': servo_plant.PARAMETER_NAMES,
            'contour_controller': contour_controller.PARAMETER_NAMES}


def check_value(address, value, where, source):
    """A value of the address's type: run options typed, node and file values scalars or
    lists of scalars, numbers finite. Returns the value (ints as floats where a float is
    meant)."""
    key = '%s.%s' % (where, address)
    kind = RUN_OPTIONS.get(address)
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                not math.isfinite(value):
            raise SpecError(source, key, 'must be a finite number, got %r' % (value,))
        return float(value)
    if kind is int:
        if isinstance(value, bool) or not (isinstance(value, int) or (
                isinstance(value, float) and value.is_integer())):
            raise SpecError(source, key, 'must be a whole number, got %r' % (value,))
        return int(value)
    if kind is str or address == 'robot_file':
        if not isinstance(value, str) or not value:
            raise SpecError(source, key, 'must be a name, got %r' % (value,))
        return value
    items = value if isinstance(value, list) else [value]
    for item in items:
        if not isinstance(item, (bool, int, float, str)) or (
                isinstance(item, float) and not math.isfinite(item)):
            raise SpecError(source, key, 'must be a finite scalar or a list of them, got %r'
                            % (value,))
    return value


def _fixed(value, source, mode):
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise SpecError(source, 'fixed', 'must map addresses to values')
    out = {}
    for address, v in value.items():
        check_address(address, 'fixed', source, mode)
        out[address] = check_value(address, v, 'fixed', source)
    return out


def _axis(item, where, source, mode):
    if not isinstance(item, dict) or not (set(item) & set(AXIS_KINDS)):
        raise SpecError(source, where, 'an axis is a mapping with one of %s'
                        % ', '.join(AXIS_KINDS))
    kinds = [k for k in item if k in AXIS_KINDS]
    extra = [k for k in item if k not in AXIS_KINDS + ('name',)]
    if len(kinds) != 1 or extra:
        raise SpecError(source, where, 'one kind per axis (%s), got keys %s'
                        % (', '.join(AXIS_KINDS), ', '.join(map(str, item))))
    kind = kinds[0]
    body = item[kind]
    key = '%s.%s' % (where, kind)
    axis = Axis(kind=kind, where=key)
    if 'name' in item:
        if kind != 'cases' or not isinstance(item['name'], str) or not item['name']:
            raise SpecError(source, '%s.name' % where, 'only a cases axis has a name (its '
                            'column)')
        axis.name = item['name']
    if kind in ('grid', 'zip'):
        if not isinstance(body, dict) or not body:
            raise SpecError(source, key, 'must map addresses to lists of values')
        for address, values in body.items():
            check_address(address, key, source, mode)
            if not isinstance(values, list) or not values:
                raise SpecError(source, '%s.%s' % (key, address), 'must be a non-empty list '
                                'of values')
            axis.values[address] = [check_value(address, v, key, source) for v in values]
        lengths = {len(v) for v in axis.values.values()}
        if kind == 'zip' and len(lengths) != 1:
            raise SpecError(source, key, 'the lists of a zip axis have one length each, got '
                            '%s' % ', '.join('%s: %d' % (a, len(v))
                                             for a, v in axis.values.items()))
    elif kind == 'cases':
        if not isinstance(body, dict) or not body:
            raise SpecError(source, key, 'must map case labels to {address: value}')
        for label, entry in body.items():
            if entry is None:
                entry = {}
            if not isinstance(entry, dict):
                raise SpecError(source, '%s.%s' % (key, label), 'must map addresses to values')
            for address, v in entry.items():
                check_address(address, '%s.%s' % (key, label), source, mode)
            axis.values[str(label)] = {a: check_value(a, v, '%s.%s' % (key, label), source)
                                       for a, v in entry.items()}
    elif kind == 'seeds':
        axis.values = {'seed': _seeds(body, key, source)}
    else:
        _random_axis(axis, body, key, source, mode)
    return axis


def _seeds(body, key, source):
    if isinstance(body, dict):
        unknown = set(body) - {'count', 'start'}
        count, start = body.get('count'), body.get('start', 0)
        if unknown or not isinstance(count, int) or count < 1 or not isinstance(start, int) \
                or start < 0:
            raise SpecError(source, key, 'a list of seeds or {count: N >= 1, start: S >= 0}')
        return list(range(start, start + count))
    if not isinstance(body, list) or not body or not all(
            isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in body):
        raise SpecError(source, key, 'a non-empty list of seeds >= 0 or {count: N, start: S}')
    return list(body)


def _random_axis(axis, body, key, source, mode):
    if not isinstance(body, dict) or set(body) - {'count', 'seed', 'draws'}:
        raise SpecError(source, key, 'a random axis has count, seed and draws')
    count, seed = body.get('count'), body.get('seed', 0)
    if not isinstance(count, int) or isinstance(count, bool) or count < 1:
        raise SpecError(source, '%s.count' % key, 'the number of draws, >= 1, got %r'
                        % (count,))
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise SpecError(source, '%s.seed' % key, 'a seed >= 0, got %r' % (seed,))
    draws = body.get('draws')
    if not isinstance(draws, dict) or not draws:
        raise SpecError(source, '%s.draws' % key, 'must map addresses to distributions, '
                        'e.g. {uniform: [0.8, 1.2]}')
    axis.count, axis.seed = count, seed
    for address, dist in draws.items():
        where = '%s.draws.%s' % (key, address)
        check_address(address, '%s.draws' % key, source, mode)
        axis.draws[address] = check_distribution(dist, where, source, address)


def check_distribution(dist, where, source, address=None):
    """(name, arguments) of {uniform: [low, high]}, {normal: [mean, std]},
    {log_uniform: [low, high]} (0 < low) or {choice: [values]}."""
    if not isinstance(dist, dict) or len(dist) != 1 or next(iter(dist)) not in DISTRIBUTIONS:
        raise SpecError(source, where, 'one of {uniform: [low, high]}, {normal: [mean, std]}, '
                        '{log_uniform: [low, high]}, {choice: [values]}, got %r' % (dist,))
    name, args = next(iter(dist.items()))
    if not isinstance(args, list) or not args:
        raise SpecError(source, '%s.%s' % (where, name), 'must be a list')
    if name == 'choice':
        if address is not None:
            args = [check_value(address, v, where, source) for v in args]
        return name, list(args)
    if len(args) != 2 or not all(isinstance(a, (int, float)) and not isinstance(a, bool)
                                 and math.isfinite(a) for a in args):
        raise SpecError(source, '%s.%s' % (where, name), 'two finite numbers, got %r' % (args,))
    a, b = float(args[0]), float(args[1])
    if name in ('uniform', 'log_uniform') and not a < b:
        raise SpecError(source, '%s.%s' % (where, name), 'low < high, got %r' % (args,))
    if name == 'log_uniform' and not a > 0.0:
        raise SpecError(source, '%s.%s' % (where, name), 'low > 0 for a log-uniform draw, '
                        'got %r' % (args,))
    if name == 'normal' and not b >= 0.0:
        raise SpecError(source, '%s.%s' % (where, name), 'std >= 0, got %r' % (args,))
    if address in RUN_OPTIONS and RUN_OPTIONS[address] is not float:
        raise SpecError(source, where, '%s takes %s values: use {choice: [...]}'
                        % (address, RUN_OPTIONS[address].__name__))
    return name, [a, b]


def _check_axes_disjoint(spec, source):
    """No address set by two axes (the later would silently win)."""
    seen = {}
    for axis in spec.axes:
        for address in axis.addresses():
            if address in seen:
                raise SpecError(source, axis.where, '%s is already swept by %s: one axis per '
                                'address (zip them to vary them together)'
                                % (address, seen[address]))
            seen[address] = axis.where
