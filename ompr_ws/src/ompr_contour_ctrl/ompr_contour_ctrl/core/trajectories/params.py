"""Path parameters (pure core): `ParamSpec` (name, default, unit, bounds), `PathType`, the
parameters every path type shares (`TIMING_PARAMS`, `SURFACE_PARAMS`), the value checks
and `PathParameterError` (`.parameter` names the node parameter, `.reason` says why).

The families of path types are in families.py (csv waypoints in waypoints.py), the
presets and the planning in builders.py.
"""

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

TIMINGS = ('native', 'arc_length')


class PathParameterError(ValueError):
    """An invalid path or timing parameter; `.parameter` names it, `.reason` says why."""

    def __init__(self, parameter, reason):
        self.parameter = parameter
        self.reason = reason
        super().__init__("parameter '%s': %s" % (parameter, reason))


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name (within its type), default, description (with unit), bounds.

    The value type is that of the default (float, int, str or bool). `shared` parameters
    keep their plain name at node level; the others are prefixed with the type name.
    """

    name: str
    default: object
    description: str
    minimum: Optional[float] = None
    maximum: Optional[float] = None
    shared: bool = False

    def qualified(self, type_name):
        return self.name if self.shared else '%s.%s' % (type_name, self.name)


@dataclass(frozen=True)
class PathType:
    name: str
    description: str
    params: tuple
    builder: object
    timing: str = 'arc_length'          # default timing
    native_timing: bool = True          # native parameter may run linearly in time
    duration: Optional[float] = None    # default duration, None: length / speed
    sample_period: float = 0.02

    def param(self, name):
        for spec in self.params:
            if spec.name == name or spec.qualified(self.name) == name:
                return spec
        return None



TIMING_PARAMS = (
    ParamSpec('duration', 20.0, 'Motion time of the trajectory, s (default: the preset\'s, '
              'or path length / speed rounded up to a whole sample period)', 1e-3, 1e6, True),
    ParamSpec('sample_period', 0.02, 'Spacing of the reference samples, s', 1e-4, 10.0, True),
    ParamSpec('time_scaling', 'constant', 'constant: the paper\'s constant-rate form (eq. 57); '
              'smooth: smooth start and stop with bounded jerk over ramp_time, same duration',
              shared=True),
    ParamSpec('ramp_time', 1.0, 'Start and stop ramp time of the smooth time scaling, s '
              '(at most duration / 2)', 0.0, 1e5, True),
    ParamSpec('timing', 'native', 'What runs with the time scaling: native (the path\'s own '
              'parameter, eq. 57\'s t) or arc_length (constant tool speed)', shared=True),
    ParamSpec('speed', 0.035, 'Tool speed that sets the default duration of paths without '
              'one (tool paths, csv), m/s', 1e-6, 10.0, True),
    ParamSpec('passes', 1, 'Number of passes of the same path in one run (closed paths follow '
              'each other directly; open paths return to the start between passes); '
              'duration is that of one pass', 1, 10000, True),
    ParamSpec('pass_dwell', 0.5, 'Dwell at rest at the start point before each further pass '
              'of an open path, s', 0.0, 1e4, True),
    ParamSpec('return_speed', 0.1, 'Peak tool speed of the return move between passes of an '
              'open path (tool lifted, not part of the metrics), m/s', 1e-4, 10.0, True),
)

SURFACE_PARAMS = (
    ParamSpec('surface.type', 'flat', 'Mirror surface z = f(x, y): flat or paraboloid',
              shared=True),
    ParamSpec('surface.z0', 1.097, 'Height of the mirror vertex on the world Z axis (Z down), '
              'm (eq. 57: 1097 mm)', -10.0, 10.0, True),
    ParamSpec('surface.radius', 10.0, 'Vertex radius of curvature of the paraboloid, m '
              '(> 0 concave seen from the tool, < 0 convex); unused for flat', -1e6, 1e6, True),
)


# -------------------------------------------------------------------------------------
# Value checks: raise PathParameterError naming the parameter
# -------------------------------------------------------------------------------------

def _require(condition, parameter, reason):
    if not condition:
        raise PathParameterError(parameter, reason)


def _finite(value, parameter):
    _require(isinstance(value, (int, float)) and not isinstance(value, bool)
             and math.isfinite(value), parameter, 'must be a finite number, got %r' % (value,))
    return float(value)


def _positive(value, parameter):
    value = _finite(value, parameter)
    _require(value > 0.0, parameter, 'must be > 0, got %r' % value)
    return value


def _coerce(spec: ParamSpec, value, parameter):
    default = spec.default
    if isinstance(default, bool):
        _require(isinstance(value, bool), parameter, 'must be true or false, got %r' % (value,))
        return value
    if isinstance(default, float):
        _require(isinstance(value, (int, float)) and not isinstance(value, bool), parameter,
                 'must be a number, got %r' % (value,))
        value = float(value)
        _require(math.isfinite(value), parameter, 'must be finite, got %r' % value)
        if spec.minimum is not None:
            _require(value >= spec.minimum, parameter, '%r is below the minimum %r'
                     % (value, spec.minimum))
        if spec.maximum is not None:
            _require(value <= spec.maximum, parameter, '%r is above the maximum %r'
                     % (value, spec.maximum))
        return value
    if isinstance(default, str):
        _require(isinstance(value, str), parameter, 'must be a string, got %r' % (value,))
        return value
    if isinstance(default, int):
        _require(isinstance(value, (int, np.integer)) and not isinstance(value, bool),
                 parameter, 'must be an integer, got %r' % (value,))
        value = int(value)
        if spec.minimum is not None:
            _require(value >= spec.minimum, parameter, '%r is below the minimum %r'
                     % (value, int(spec.minimum)))
        if spec.maximum is not None:
            _require(value <= spec.maximum, parameter, '%r is above the maximum %r'
                     % (value, int(spec.maximum)))
        return value
    return value

