"""The strategy registry: the built-ins, the published baselines of this package and the
strategies other packages register through the Python entry point group
`ompr_contour_ctrl.strategies` (docs/strategies.md, "Your own strategy"):

    # setup.py of your package
    entry_points={'ompr_contour_ctrl.strategies': ['my_ccc = my_pkg.strategy:MyCcc']}

`strategy_names()` lists every name (what `--strategy NAME` accepts in the controller
node, run_experiment.sh, the batch mode and the studies), `strategy_class(name)` loads one
and `validate_parameters(cls, values, source, key)` checks a strategy's parameters against
its declared table, raising ControllerConfigError naming file, key and reason.
"""

import functools
import importlib
import importlib.metadata
import math

from .base import Strategy, StrategyError

ENTRY_POINT_GROUP = 'ompr_contour_ctrl.strategies'

# name -> "module:Class" of the strategies this package ships, in the order they are
# listed: the paper's three (Fig. 7), the learning extension, then the published baselines.
_PACKAGE = 'ompr_contour_ctrl.core.strategies.'
BUILTIN_STRATEGIES = {
    'pid': _PACKAGE + 'paper:PaperStrategy',
    'ccc': _PACKAGE + 'paper:PaperStrategy',
    'ff_ccc': _PACKAGE + 'paper:PaperStrategy',
    'ff_ccc_ilc': _PACKAGE + 'paper:LearningStrategy',
    'vgcc': _PACKAGE + 'variable_gain:VariableGainCcc',
    'ecc': _PACKAGE + 'contour_vector:ContourVectorCcc',
    'mpcc': _PACKAGE + 'mpcc:ModelPredictiveContouring',
}
# the strategies whose gains live in the gains file's own sections (strategies:, ilc:)
# rather than in strategy_parameters:
FIG7_STRATEGIES = ('pid', 'ccc', 'ff_ccc', 'ff_ccc_ilc')


# name -> class registered at run time (register(): tests, notebooks, a user's script)
_REGISTERED = {}


def register(name, cls):
    """Register a Strategy subclass under `name` in this process (beside the entry
    points; for a script or a test: an installed package uses the entry point group)."""
    if name in BUILTIN_STRATEGIES:
        raise StrategyError('strategy %r: the name is a built-in' % name)
    if not (isinstance(cls, type) and issubclass(cls, Strategy)):
        raise StrategyError('strategy %r: %r is not a Strategy subclass' % (name, cls))
    _REGISTERED[name] = cls
    strategy_class.cache_clear()


def unregister(name):
    """Forget a strategy register() added."""
    _REGISTERED.pop(name, None)
    strategy_class.cache_clear()


@functools.lru_cache(maxsize=None)
def _entry_points():
    """{name: EntryPoint} of the installed packages' strategies (scanned once a process;
    refresh() scans again)."""
    found = {}
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        found.setdefault(ep.name, ep)
    return found


def refresh():
    """Forget the cached entry point scan and loaded classes (tests, after an install)."""
    _entry_points.cache_clear()
    strategy_class.cache_clear()


def strategy_names():
    """Every registered strategy name: the package's in BUILTIN_STRATEGIES order, then
    the entry points' sorted (a plugin cannot shadow a built-in name)."""
    plugins = sorted(n for n in set(_entry_points()) | set(_REGISTERED)
                     if n not in BUILTIN_STRATEGIES)
    return tuple(BUILTIN_STRATEGIES) + tuple(plugins)


def strategy_origin(name):
    """Where a strategy comes from: 'ompr_contour_ctrl' or the distribution's name."""
    if name in BUILTIN_STRATEGIES:
        return 'ompr_contour_ctrl'
    if name in _REGISTERED:
        return _REGISTERED[name].__module__
    ep = _entry_points().get(name)
    dist = getattr(ep, 'dist', None)
    return dist.metadata['Name'] if dist is not None else (ep.value if ep else '?')


@functools.lru_cache(maxsize=None)
def strategy_class(name):
    """The Strategy subclass registered as `name`; StrategyError (a ValueError) naming
    the known strategies when there is none, or what failed when it cannot be loaded."""
    if name in BUILTIN_STRATEGIES:
        module, _, attr = BUILTIN_STRATEGIES[name].partition(':')
        cls = getattr(importlib.import_module(module), attr)
    elif name in _REGISTERED:
        cls = _REGISTERED[name]
    else:
        ep = _entry_points().get(name)
        if ep is None:
            raise StrategyError('unknown strategy %r (known: %s)'
                                % (name, ', '.join(strategy_names())))
        try:
            cls = ep.load()
        except Exception as error:                  # a plugin's import error, named
            raise StrategyError('strategy %r (entry point %s = %s of %s) cannot be '
                                'loaded: %s: %s' % (name, ep.name, ep.value,
                                                    strategy_origin(name),
                                                    type(error).__name__, error)) from error
    if not (isinstance(cls, type) and issubclass(cls, Strategy)):
        raise StrategyError('strategy %r: %r is not a subclass of '
                            'ompr_contour_ctrl.core.strategies.Strategy' % (name, cls))
    return cls


def _check_value(spec, value, fail):
    """One parameter value against its Parameter; returns it in its Python type."""
    if spec.kind == 'bool':
        if not isinstance(value, bool):
            fail('must be true or false, got %r' % (value,))
        return value
    if spec.kind == 'choice':
        if value not in spec.choices:
            fail('must be one of %s, got %r' % (', '.join(spec.choices), value))
        return value
    if spec.kind == 'int':
        if isinstance(value, bool) or not isinstance(value, int):
            fail('must be an integer, got %r' % (value,))
        value = int(value)
    else:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            fail('must be a number (%s), got %r' % (spec.unit, value))
        value = float(value)
        if not math.isfinite(value):
            fail('must be finite, got %r' % value)
    if spec.minimum is not None and value < spec.minimum:
        fail('must be >= %g %s, got %g' % (spec.minimum, spec.unit, value))
    if spec.maximum is not None and value > spec.maximum:
        fail('must be <= %g %s, got %g' % (spec.maximum, spec.unit, value))
    return value


def validate_parameters(cls, values, source, key):
    """A strategy's parameters: its declared defaults updated by `values` (a mapping from
    the gains file's `key` section, or None), each checked against its Parameter.

    Raises ControllerConfigError(source, key.name, reason) for an unknown key (a typo),
    a wrong type or a value out of range. Returns {name: value}.
    """
    from ..controller_config import ControllerConfigError
    values = {} if values is None else values
    if not isinstance(values, dict):
        raise ControllerConfigError(source, key, 'must be a mapping, got %s'
                                    % type(values).__name__)
    specs = {p.name: p for p in cls.parameters}
    for name in values:
        if name not in specs:
            raise ControllerConfigError(source, '%s.%s' % (key, name),
                                        'unknown parameter (its parameters: %s)'
                                        % (', '.join(sorted(specs)) or 'none'))
    out = {}
    for name, spec in specs.items():
        def fail(reason, name=name):
            raise ControllerConfigError(source, '%s.%s' % (key, name), reason)
        out[name] = _check_value(spec, values.get(name, spec.default), fail)
    return out
