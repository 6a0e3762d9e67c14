"""Controller gains from YAML (config/controller_gains.yaml), validated.

A bad file raises ControllerConfigError naming the file, the key path and the reason.
"""

import math
import pathlib
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Optional

import yaml

from ompr_kinematics.core.package_files import package_config_file

PAPER_STRATEGIES = ('pid', 'ccc', 'ff_ccc')
LEARNING_STRATEGIES = ('ff_ccc_ilc',)      # beyond the paper: iterative learning (ilc.py)


class _RegisteredStrategies(Sequence):
    """The names of every registered strategy (strategies.registry.strategy_names: the
    built-ins, the baselines and other packages' entry points), looked up when used, so
    `name in STRATEGIES` and `', '.join(STRATEGIES)` see strategies installed later."""

    def _names(self):
        from .strategies.registry import strategy_names
        return strategy_names()

    def __getitem__(self, index):
        return self._names()[index]

    def __len__(self):
        return len(self._names())

    def __contains__(self, name):
        return name in self._names()

    def __add__(self, other):
        return self._names() + tuple(other)

    def __radd__(self, other):
        return tuple(other) + self._names()

    def __repr__(self):
        return repr(self._names())


STRATEGIES = _RegisteredStrategies()
ESTIMATORS = ('osculating_circle', 'tangential')
ERROR_POINTS = ('tool', 'platform')


class ControllerConfigError(ValueError):
    """A controller gains file is missing, malformed or has a bad value."""

    def __init__(self, file, key, reason):
        self.file, self.key, self.reason = str(file), key, reason
        super().__init__('%s: %s: %s' % (file, key, reason) if key else '%s: %s' % (file, reason))


@dataclass(frozen=True)
class CrossCouplingGains:
    """G_c: PID gains (1, 1/s, s), derivative filter time (s), output limit (m)."""

    kp: float
    ki: float
    kd: float
    derivative_filter_time: float
    output_limit: float


@dataclass(frozen=True)
class LearningConfig:
    """Iterative learning control across passes (ilc.py): u_{j+1} = Q(u_j + L e_j).

    learning_gain: gamma of L (1); lead_steps: the phase lead of L in control periods;
    q_cutoff (Hz) and q_order: the zero-phase Butterworth low-pass Q (run forward and
    backward, so its magnitude is squared); velocity_feedforward: feed du/dt through the
    strategy's speed feedforward gains; blend_time (s): the learned correction is blended
    over this time where two passes of a closed path meet; convergence_bound: the start-up
    check refuses gains with max_w sigma_max(Q (I - L G)) >= this (< 1);
    convergence_samples: reference samples the check linearises the legs' loop at;
    min_coverage: a pass of which fewer than this fraction of the control periods was
    seen (real-time mode) is not learned from; friction_velocity (m/s): the width of the
    legs' Coulomb friction's steep zone near rest (the check's stuck regime, F_c / v).
    """

    learning_gain: float
    lead_steps: int
    q_cutoff: float
    q_order: int
    velocity_feedforward: bool = True
    blend_time: float = 0.05
    convergence_bound: float = 0.98
    convergence_samples: int = 5
    min_coverage: float = 0.9
    friction_velocity: float = 1e-3


@dataclass(frozen=True)
class StrategyConfig:
    name: str
    cross_coupling: bool
    speed_feedforward_gain: float
    torque_feedforward: bool
    cross_coupling_controller: Optional[CrossCouplingGains] = None
    learning: Optional[LearningConfig] = None          # set for ff_ccc_ilc
    base: Optional[str] = None                         # the strategy it builds on
    # a strategy of the registry beyond Fig. 7 (strategies/): its validated parameters
    # (the gains file's strategy_parameters.<name> over its declared defaults); the Fig. 7
    # fields above are then unused (no cross-coupling, no feedforward of Fig. 7's own)
    parameters: Optional[dict] = None


@dataclass(frozen=True)
class ControllerConfig:
    source: str
    estimator: str
    error_point: str
    include_head_errors: bool
    strategies: dict = field(default_factory=dict)
    head_speed_feedforward_gain: float = 1.0
    friction_velocity: float = 5e-4
    # {strategy: {parameter: value}} of the file's strategy_parameters: section, validated
    strategy_parameters: dict = field(default_factory=dict)

    def strategy(self, name):
        """The StrategyConfig of a strategy: a Fig. 7 strategy's gains, or for another
        registered strategy its validated parameters (`parameters`). ControllerConfigError
        naming the known strategies when `name` is none of them."""
        if name in self.strategies:
            return self.strategies[name]
        from .strategies.base import StrategyError
        from .strategies.registry import FIG7_STRATEGIES, strategy_class, validate_parameters
        if name not in FIG7_STRATEGIES:
            try:
                cls = strategy_class(name)
            except StrategyError as error:
                raise ControllerConfigError(self.source, 'strategies', str(error))
            parameters = self.strategy_parameters.get(name)
            if parameters is None:      # defaults (checked too: a plugin's own table)
                parameters = validate_parameters(cls, None, self.source,
                                                 'strategy_parameters.' + name)
            return StrategyConfig(name=name, cross_coupling=False,
                                  speed_feedforward_gain=0.0, torque_feedforward=False,
                                  parameters=parameters)
        raise ControllerConfigError(self.source, 'strategies',
                                    'unknown strategy %r (known: %s)'
                                    % (name, ', '.join(sorted(self.strategies))))


def default_gains_file():
    """config/controller_gains.yaml of the installed package, else of the source tree."""
    return str(package_config_file('ompr_contour_ctrl', 'controller_gains.yaml',
                                   pathlib.Path(__file__).resolve().parents[2]))


class _Reader:
    def __init__(self, source):
        self.source = source

    def fail(self, key, reason):
        raise ControllerConfigError(self.source, key, reason)

    def mapping(self, value, key, required, optional=()):
        if not isinstance(value, dict):
            self.fail(key, 'must be a mapping, got %s' % type(value).__name__)
        unknown = sorted(set(value) - set(required) - set(optional))
        if unknown:
            self.fail(key + '.' + unknown[0] if key else unknown[0], 'unknown key')
        for name in required:
            if name not in value:
                self.fail(key + '.' + name if key else name, 'missing')
        return value

    def number(self, value, key, minimum=None, maximum=None):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(key, 'must be a number, got %r' % (value,))
        value = float(value)
        if not math.isfinite(value):
            self.fail(key, 'must be finite, got %r' % value)
        if minimum is not None and value < minimum:
            self.fail(key, 'must be >= %g, got %g' % (minimum, value))
        if maximum is not None and value > maximum:
            self.fail(key, 'must be <= %g, got %g' % (maximum, value))
        return value

    def integer(self, value, key, minimum, maximum):
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(key, 'must be an integer, got %r' % (value,))
        if not minimum <= value <= maximum:
            self.fail(key, 'must be in [%d, %d], got %d' % (minimum, maximum, value))
        return int(value)

    def flag(self, value, key):
        if not isinstance(value, bool):
            self.fail(key, 'must be true or false, got %r' % (value,))
        return value

    def choice(self, value, key, choices):
        if value not in choices:
            self.fail(key, 'must be one of %s, got %r' % (', '.join(choices), value))
        return value


_STRATEGY_KEYS = ('cross_coupling', 'speed_feedforward_gain', 'torque_feedforward',
                  'cross_coupling_controller')


def _base_spec(spec):
    return {k: v for k, v in spec.items() if k in _STRATEGY_KEYS}


def _strategy(r, name, spec, key):
    r.mapping(spec, key, _STRATEGY_KEYS[:3], _STRATEGY_KEYS[3:])
    cc = r.flag(spec['cross_coupling'], key + '.cross_coupling')
    gains = None
    if cc:
        gkey = key + '.cross_coupling_controller'
        if 'cross_coupling_controller' not in spec:
            r.fail(gkey, 'missing (cross_coupling is true)')
        g = r.mapping(spec['cross_coupling_controller'], gkey,
                      ('kp', 'ki', 'kd', 'derivative_filter_time', 'output_limit'))
        gains = CrossCouplingGains(
            kp=r.number(g['kp'], gkey + '.kp', 0.0, 1e3),
            ki=r.number(g['ki'], gkey + '.ki', 0.0, 1e5),
            kd=r.number(g['kd'], gkey + '.kd', 0.0, 10.0),
            derivative_filter_time=r.number(g['derivative_filter_time'],
                                            gkey + '.derivative_filter_time', 0.0, 1.0),
            output_limit=r.number(g['output_limit'], gkey + '.output_limit', 1e-9, 0.05))
    return StrategyConfig(
        name=name, cross_coupling=cc,
        speed_feedforward_gain=r.number(spec['speed_feedforward_gain'],
                                        key + '.speed_feedforward_gain', 0.0, 1.5),
        torque_feedforward=r.flag(spec['torque_feedforward'], key + '.torque_feedforward'),
        cross_coupling_controller=gains)


def _learning(r, spec, key):
    """LearningConfig of the `ilc:` section (static ranges; the model-based convergence
    check runs when a controller is built for a reference, ilc.check_convergence)."""
    r.mapping(spec, key, ('learning_gain', 'lead_steps', 'q_filter'),
              ('velocity_feedforward', 'blend_time', 'convergence_bound',
               'convergence_samples', 'min_coverage', 'friction_velocity'))
    q = r.mapping(spec['q_filter'], key + '.q_filter', ('cutoff', 'order'))
    defaults = LearningConfig(0.0, 0, 0.0, 0)
    return LearningConfig(
        learning_gain=r.number(spec['learning_gain'], key + '.learning_gain', 1e-6, 2.0),
        lead_steps=r.integer(spec['lead_steps'], key + '.lead_steps', 0, 1000),
        q_cutoff=r.number(q['cutoff'], key + '.q_filter.cutoff', 1e-3, 1e5),
        q_order=r.integer(q['order'], key + '.q_filter.order', 1, 8),
        velocity_feedforward=r.flag(spec.get('velocity_feedforward',
                                             defaults.velocity_feedforward),
                                    key + '.velocity_feedforward'),
        blend_time=r.number(spec.get('blend_time', defaults.blend_time),
                            key + '.blend_time', 0.0, 10.0),
        convergence_bound=r.number(spec.get('convergence_bound', defaults.convergence_bound),
                                   key + '.convergence_bound', 1e-3, 1.0),
        convergence_samples=r.integer(spec.get('convergence_samples',
                                               defaults.convergence_samples),
                                      key + '.convergence_samples', 1, 1000),
        min_coverage=r.number(spec.get('min_coverage', defaults.min_coverage),
                              key + '.min_coverage', 0.0, 1.0),
        friction_velocity=r.number(spec.get('friction_velocity', defaults.friction_velocity),
                                   key + '.friction_velocity', 1e-7, 1.0))


def _strategy_parameters(r, section):
    """The `strategy_parameters:` section: {strategy: its parameters}, each checked
    against the strategy's declared table (strategies.registry.validate_parameters)."""
    from .strategies.base import StrategyError
    from .strategies.registry import FIG7_STRATEGIES, strategy_class, validate_parameters
    if not isinstance(section, dict):
        r.fail('strategy_parameters', 'must be a mapping of strategy names, got %s'
               % type(section).__name__)
    out = {}
    for name, values in section.items():
        key = 'strategy_parameters.%s' % name
        if name in FIG7_STRATEGIES:
            r.fail(key, 'the gains of %s are set in strategies: (and ilc:), not here' % name)
        try:
            cls = strategy_class(name)
        except StrategyError as error:
            r.fail(key, str(error))
        out[name] = validate_parameters(cls, values, r.source, key)
    return out


def load_controller_config(path=None) -> ControllerConfig:
    """Read and validate a gains file (default: the package's controller_gains.yaml)."""
    path = path or default_gains_file()
    r = _Reader(path)
    try:
        with open(path, encoding='utf-8') as stream:
            data = yaml.safe_load(stream)
    except FileNotFoundError:
        r.fail('', 'file does not exist')
    except yaml.YAMLError as error:
        r.fail('', 'not valid YAML: %s' % str(error).replace('\n', ' '))
    r.mapping(data, '', ('format_version', 'estimator', 'error_point', 'strategies'),
              ('include_head_errors', 'heads', 'friction_velocity', 'ilc',
               'strategy_parameters') + LEARNING_STRATEGIES)
    if data['format_version'] != 1:
        r.fail('format_version', 'must be 1, got %r' % (data['format_version'],))
    strategies = {}
    r.mapping(data['strategies'], 'strategies', (), PAPER_STRATEGIES)
    for name, spec in data['strategies'].items():
        strategies[name] = _strategy(r, name, spec, 'strategies.' + name)
    # Learning strategies: top-level blocks after the paper's (the file's end): a base
    # strategy of the block above plus the iterative learning law of `ilc:`.
    for name in LEARNING_STRATEGIES:
        if name not in data:
            continue
        spec = r.mapping(data[name], name, ('base',), _STRATEGY_KEYS)
        base = r.choice(spec['base'], name + '.base', tuple(sorted(strategies)))
        if 'ilc' not in data:
            r.fail('ilc', 'missing (strategy %s learns with the ilc: section)' % name)
        merged = _base_spec(data['strategies'][base])
        merged.update({k: v for k, v in spec.items() if k != 'base'})
        strategies[name] = replace(_strategy(r, name, merged, name), base=base,
                                   learning=_learning(r, data['ilc'], 'ilc'))
    heads = r.mapping(data.get('heads', {'speed_feedforward_gain': 1.0}), 'heads',
                      ('speed_feedforward_gain',))
    return ControllerConfig(
        strategy_parameters=_strategy_parameters(r, data.get('strategy_parameters', {})),
        source=str(path),
        estimator=r.choice(data['estimator'], 'estimator', ESTIMATORS),
        error_point=r.choice(data['error_point'], 'error_point', ERROR_POINTS),
        include_head_errors=r.flag(data.get('include_head_errors', True), 'include_head_errors'),
        strategies=strategies,
        head_speed_feedforward_gain=r.number(heads['speed_feedforward_gain'],
                                             'heads.speed_feedforward_gain', 0.0, 1.5),
        friction_velocity=r.number(data.get('friction_velocity', 5e-4), 'friction_velocity',
                                   1e-7, 1.0))
