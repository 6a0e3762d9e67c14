"""Presets and trajectory planning of the path types (pure core: numpy, scipy, PyYAML).

Path types (`PATH_TYPES`, families.py), each with its parameters (`ParamSpec`, SI units,
params.py), re-exported here:
  line, arc, spiral            eq. (57) with the section-5 timings (A8, T1)
  raster, concentric,          Fig. 4 CCOS tool paths over a mirror of diameter
  archimedean                  `mirror_diameter` with `pitch` (T3-T5)
  ellipse, lissajous, rose     parametric families with named numeric parameters
  csv                          waypoints x, y[, z] of a CSV file, C2 cubic spline (T6,
                               waypoints.py)
Presets are named parameter sets of a type, read from config/paths.yaml
(`load_presets`); 'line', 'arc', 'spiral' there are the paper's experiments.

    spec = resolve_spec('spiral', {'time_scaling': 'smooth'})   # or plan_trajectory(...)
    result = plan(spec)            # -> Plan(samples: TaskSamples, path: Path, spec, scaling)
    result.path.nearest(points)    # the exact path, for contour errors

Parameter names: the node's names. Shared ones (`duration`, `sample_period`,
`time_scaling`, `ramp_time`, `timing`, `speed`, `passes`, `pass_dwell`, `return_speed`,
`surface.type`, `surface.z0`, `surface.radius`, and `mirror_diameter`, `pitch` of the tool
paths) are plain; the others
are prefixed by the type, e.g. `arc.radius`, `lissajous.frequency_x`. Every invalid value
raises `PathParameterError` whose `.parameter` is that name.
"""

import copy
import math
import pathlib
from dataclasses import dataclass, field, replace
from typing import Optional

import numpy as np
import yaml

from ompr_kinematics.core.samples import TaskSamples
from ompr_kinematics.core.package_files import package_config_file
from ompr_kinematics.core.surface import Surface, make_surface

from ..frenet import frenet_frames
from ..time_scaling import TIME_SCALINGS, make_time_scaling
# The parameters, the families and the csv waypoints live in their own modules; their
# public names are re-exported here (callers import them from builders).
from .families import PATH_TYPES, TAU, build_curve
from .params import (SURFACE_PARAMS, TIMING_PARAMS, TIMINGS, ParamSpec, PathParameterError,
                     PathType, _coerce, _require)
from .passes import repeat_passes
from .path import Path
from .waypoints import read_waypoints

__all__ = ['MAX_SAMPLES', 'PATH_TYPES', 'SURFACE_PARAMS', 'TAU', 'TIMINGS', 'TIMING_PARAMS',
           'ParamSpec', 'PathParameterError', 'PathType', 'Plan', 'PlanSpec',
           'automatic_duration', 'build_curve', 'build_path', 'build_trajectory',
           'default_presets_file', 'load_presets', 'parse_path_name', 'path_from_parameters',
           'path_parameters', 'plan', 'plan_from_parameters', 'plan_trajectory',
           'read_waypoints', 'resolve_spec', 'sample_count', 'spec_from_parameters']

PACKAGE_NAME = 'ompr_contour_ctrl'
PRESETS_FILE_NAME = 'paths.yaml'
MAX_SAMPLES = 5_000_000


# -------------------------------------------------------------------------------------
# Presets
# -------------------------------------------------------------------------------------

def default_presets_file() -> pathlib.Path:
    """share/ompr_contour_ctrl/config/paths.yaml when installed, else the source copy."""
    return package_config_file(PACKAGE_NAME, PRESETS_FILE_NAME,
                               pathlib.Path(__file__).resolve().parents[3])


_COMMON_KEYS = {p.name for p in TIMING_PARAMS}


def load_presets(file=None) -> dict:
    """Named presets {name: {'type': ..., parameters...}} from a YAML file (default: the
    package's config/paths.yaml). Raises PathParameterError('presets_file', ...)."""
    path = pathlib.Path(file) if file else default_presets_file()
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as error:
        raise PathParameterError('presets_file', "cannot read '%s': %s" % (path, error)) from None
    except yaml.YAMLError as error:
        raise PathParameterError('presets_file', "'%s' is not valid YAML: %s"
                                 % (path, error)) from None
    presets = (data or {}).get('presets') if isinstance(data, dict) else None
    _require(isinstance(presets, dict), 'presets_file',
             "'%s' has no mapping 'presets'" % path)
    for name, entry in presets.items():
        _require(isinstance(entry, dict) and entry.get('type') in PATH_TYPES, 'presets_file',
                 "'%s': preset %r needs a type, one of %s" % (path, name, ', '.join(PATH_TYPES)))
        kind = PATH_TYPES[entry['type']]
        for key in entry:
            _require(key in ('type', 'description', 'surface') or key in _COMMON_KEYS
                     or kind.param(key) is not None, 'presets_file',
                     "'%s': preset %r: unknown key %r for type %s" % (path, name, key, kind.name))
    return presets


# -------------------------------------------------------------------------------------
# Specs and planning
# -------------------------------------------------------------------------------------

@dataclass
class PlanSpec:
    """Everything that defines a trajectory. `duration` None: length / speed."""

    name: str
    type: str
    geometry: dict
    surface: dict = field(default_factory=lambda: {'type': 'flat', 'z0': 1.097})
    duration: Optional[float] = None
    sample_period: float = 0.02
    time_scaling: str = 'constant'
    ramp_time: float = 1.0
    timing: str = 'native'
    speed: float = 0.035
    passes: int = 1
    pass_dwell: float = 0.5
    return_speed: float = 0.1

    @property
    def path_type(self) -> PathType:
        return PATH_TYPES[self.type]

    def node_parameters(self) -> dict:
        """The values under their node parameter names (duration omitted if automatic)."""
        values = {}
        for spec in self.path_type.params:
            values[spec.qualified(self.type)] = self.geometry[spec.name]
        for spec in TIMING_PARAMS:
            value = getattr(self, spec.name)
            if value is not None:
                values[spec.name] = value
        values['surface.type'] = self.surface.get('type', 'flat')
        values['surface.z0'] = self.surface.get('z0', 1.097)
        values['surface.radius'] = self.surface.get('radius', 10.0)
        return values


@dataclass
class Plan:
    samples: TaskSamples
    path: Path
    spec: PlanSpec
    time_scaling: object


def parse_path_name(path_name):
    """(name, type, geometry extras) of 'csv:FILE', a type name or a preset name."""
    text = str(path_name).strip()
    if text.startswith('csv:'):
        return 'csv', 'csv', {'file': text[4:].strip()}
    return text, None, {}



def resolve_spec(path_name, overrides=None, presets=None, presets_file=None) -> PlanSpec:
    """Type defaults <- preset values <- overrides. `overrides` keys: node names
    ('arc.radius', 'pitch', 'duration', 'surface.type', ...) or the plain names of the
    type's parameters ('radius'); 'surface' may also be a whole dict."""
    name, kind, extras = parse_path_name(path_name)
    entry = {}
    if kind is None:
        if presets is None:
            try:
                presets = load_presets(presets_file)
            except PathParameterError:
                if presets_file:
                    raise
                presets = {}            # the built-in type defaults still work
        if name in presets:
            entry = copy.deepcopy(presets[name])
            kind = entry.pop('type')
            entry.pop('description', None)
        elif name in PATH_TYPES and name != 'csv':
            kind = name
        else:
            known = sorted(set(presets) | (set(PATH_TYPES) - {'csv'}))
            raise PathParameterError('path', 'unknown path %r (known: %s, or csv:FILE)'
                                     % (name, ', '.join(known)))
    path_type = PATH_TYPES[kind]
    geometry = {p.name: p.default for p in path_type.params}
    geometry.update(extras)
    timing = {p.name: p.default for p in TIMING_PARAMS}
    timing.update(duration=path_type.duration, sample_period=path_type.sample_period,
                  timing=path_type.timing)
    surface = {'type': 'flat', 'z0': 1.097}
    surface_radius = None

    def apply(key, value, source):
        nonlocal surface_radius
        if key == 'surface':
            _require(isinstance(value, dict), 'surface.type', '%s: surface must be a mapping'
                     % source)
            for sub, sub_value in value.items():
                apply('surface.%s' % sub, sub_value, source)
            return
        if key.startswith('surface.'):
            sub = key[len('surface.'):]
            spec = next((p for p in SURFACE_PARAMS if p.name == key), None)
            _require(spec is not None, key, 'unknown surface parameter')
            value = _coerce(spec, value, key)
            if sub == 'radius':
                surface_radius = value
            else:
                surface[sub] = value
            return
        spec = next((p for p in TIMING_PARAMS if p.name == key), None)
        if spec is not None:
            timing[key] = None if value is None else _coerce(spec, value, key)
            return
        spec = path_type.param(key)
        _require(spec is not None, key, 'not a parameter of path type %s (its parameters: %s)'
                 % (kind, ', '.join(p.qualified(kind) for p in path_type.params)))
        geometry[spec.name] = _coerce(spec, value, spec.qualified(kind))

    for key, value in entry.items():
        apply(key, value, 'preset %r' % name)
    for key, value in (overrides or {}).items():
        apply(key, value, 'override')
    _require(surface.get('type') in ('flat', 'paraboloid'), 'surface.type',
             'unknown surface type %r (known: flat, paraboloid)' % surface.get('type'))
    if surface['type'] == 'paraboloid':
        surface['radius'] = 10.0 if surface_radius is None else surface_radius
    _require(timing['time_scaling'] in TIME_SCALINGS, 'time_scaling',
             'unknown time scaling %r (known: %s)' % (timing['time_scaling'],
                                                      ', '.join(TIME_SCALINGS)))
    _require(timing['timing'] in TIMINGS, 'timing', 'unknown timing %r (known: %s)'
             % (timing['timing'], ', '.join(TIMINGS)))
    return PlanSpec(name=name, type=kind, geometry=geometry, surface=surface, **timing)


def _make_surface(spec: PlanSpec) -> Surface:
    try:
        return make_surface(dict(spec.surface))
    except ValueError as error:
        raise PathParameterError('surface.radius' if 'radius' in str(error) else 'surface.type',
                                 str(error)) from None


def build_path(spec: PlanSpec) -> Path:
    """The exact path of a spec (validates the geometry)."""
    surface = _make_surface(spec)
    curve, extras = build_curve(spec.type, spec.geometry, surface)
    path = Path(curve, surface, native_timing=spec.path_type.native_timing)
    description = dict(spec.geometry)
    description.update(extras)
    path.description = description
    path.path_type = spec.type
    return path


def automatic_duration(length, speed, sample_period):
    """length / speed rounded up to a whole number of sample periods, s."""
    steps = max(1, int(math.ceil(length / (speed * sample_period) - 1e-9)))
    return steps * sample_period


def sample_count(duration, sample_period):
    """N = duration / sample_period + 1; raises if duration is not a whole multiple."""
    steps = duration / sample_period
    rounded = int(round(steps))
    _require(rounded >= 1 and abs(steps - rounded) <= 1e-6 * max(1.0, steps), 'duration',
             'duration %g s must be a positive whole multiple of sample_period %g s'
             % (duration, sample_period))
    _require(rounded + 1 <= MAX_SAMPLES, 'sample_period', '%d samples is more than %d'
             % (rounded + 1, MAX_SAMPLES))
    return rounded + 1


def plan(spec: PlanSpec, path: Optional[Path] = None) -> Plan:
    """Sample the trajectory of `spec` (TaskSamples, uniform in time, world frame)."""
    if path is None:
        path = build_path(spec)
    dt = float(spec.sample_period)
    _require(math.isfinite(dt) and dt > 0.0, 'sample_period', 'must be > 0, got %r' % dt)
    duration = spec.duration
    if duration is None:
        duration = automatic_duration(path.length, spec.speed, dt)
    _require(math.isfinite(duration) and duration > 0.0, 'duration',
             'must be > 0, got %r' % duration)
    count = sample_count(duration, dt)
    duration = (count - 1) * dt
    _require(spec.time_scaling in TIME_SCALINGS, 'time_scaling', 'unknown time scaling %r'
             % spec.time_scaling)
    if spec.time_scaling == 'smooth':
        _require(math.isfinite(spec.ramp_time) and 0.0 <= spec.ramp_time <= 0.5 * duration,
                 'ramp_time', 'must be in [0, duration / 2] = [0, %g] s, got %r'
                 % (0.5 * duration, spec.ramp_time))
    scaling = make_time_scaling(spec.time_scaling, duration, spec.ramp_time)
    _require(spec.timing in TIMINGS, 'timing', 'unknown timing %r' % spec.timing)
    _require(spec.timing == 'arc_length' or path.native_timing, 'timing',
             'path type %s runs by arc_length only (its pieces have different native speeds)'
             % spec.type)
    time = dt * np.arange(count)
    sigma, rate, accel = scaling.evaluate(time)
    if spec.timing == 'native':
        span = path.u_end - path.u_start
        u = path.u_start + span * sigma
        u[-1] = path.u_end
        position, d1, d2 = path.evaluate(u)
        du = span * rate
        ddu = span * accel
        velocity = d1 * du[:, None]                                   # chain rule
        acceleration = d2 * (du * du)[:, None] + d1 * ddu[:, None]
    else:
        s = path.length * sigma
        u, position, c_s, c_ss = path.evaluate_by_length(s)
        _, d1, d2 = path.evaluate(u)
        ds = path.length * rate
        dds = path.length * accel
        velocity = c_s * ds[:, None]
        acceleration = c_ss * (ds * ds)[:, None] + c_s * dds[:, None]
    w = path.surface.normal(position[:, 0], position[:, 1])
    frames = frenet_frames(d1, d2, w)                                # eqs. (30)-(32)
    final_spec = replace(spec, duration=duration)
    samples = TaskSamples(
        time=time, position=position, velocity=velocity, acceleration=acceleration,
        tangent=frames.tangent, normal=frames.normal, binormal=frames.binormal,
        curvature_radius=frames.curvature_radius, surface_normal=w,
        path_name=spec.name,
        path_parameters=path_parameters(final_spec, path, scaling))
    passes = int(getattr(spec, 'passes', 1) or 1)
    if passes > 1:                                    # the same pass repeated (passes.py)
        _require(math.isfinite(spec.return_speed) and spec.return_speed > 0.0,
                 'return_speed', 'must be > 0, got %r' % spec.return_speed)
        _require(math.isfinite(spec.pass_dwell) and spec.pass_dwell >= 0.0, 'pass_dwell',
                 'must be >= 0, got %r' % spec.pass_dwell)
        samples, layout = repeat_passes(samples, path, passes, spec.pass_dwell,
                                        spec.return_speed)
        _require(samples.sample_count <= MAX_SAMPLES, 'passes', '%d passes make %d samples, '
                 'more than %d' % (passes, samples.sample_count, MAX_SAMPLES))
        samples.path_parameters.update(_plain(dict(
            layout, pass_dwell=spec.pass_dwell, return_speed=spec.return_speed)))
    return Plan(samples, path, final_spec, scaling)


def _plain(value):
    """Numpy scalars/arrays to plain Python for YAML."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_plain(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value)
    if isinstance(value, (np.integer,)) or (isinstance(value, int) and not isinstance(value, bool)):
        return int(value)
    return value


def path_parameters(spec: PlanSpec, path: Path, scaling) -> dict:
    """The dict stored in TaskSamples.path_parameters (and TaskReference YAML): enough to
    rebuild the exact path and trajectory with `plan_from_parameters`."""
    return _plain({
        'type': spec.type,
        'geometry': path.description or spec.geometry,
        'surface': dict(spec.surface),
        'timing': spec.timing,
        'time_scaling': scaling.kind,
        'ramp_time': getattr(scaling, 'ramp_time', 0.0),
        'duration': spec.duration,
        'sample_period': spec.sample_period,
        'speed': spec.speed,
        'length': path.length,
        'parameter_range': [path.u_start, path.u_end],
    })


def spec_from_parameters(path_name, parameters) -> PlanSpec:
    """Inverse of `path_parameters` (ignores the derived 'length', 'parameter_range' and
    the multi-pass layout 'pass_windows', ...; keeps 'passes', 'pass_dwell', 'return_speed'
    so that plan_from_parameters rebuilds the whole multi-pass trajectory)."""
    p = dict(parameters)
    _require(p.get('type') in PATH_TYPES, 'path_parameters',
             'unknown or missing type %r' % p.get('type'))
    path_type = PATH_TYPES[p['type']]
    geometry = {s.name: s.default for s in path_type.params}
    geometry.update(p.get('geometry') or {})
    return PlanSpec(name=path_name or p['type'], type=p['type'], geometry=geometry,
                    surface=dict(p.get('surface') or {'type': 'flat', 'z0': 1.097}),
                    duration=p.get('duration'),
                    sample_period=p.get('sample_period', path_type.sample_period),
                    time_scaling=p.get('time_scaling', 'constant'),
                    ramp_time=p.get('ramp_time', 0.0),
                    timing=p.get('timing', path_type.timing),
                    speed=p.get('speed', 0.035), passes=int(p.get('passes', 1)),
                    pass_dwell=p.get('pass_dwell', 0.5),
                    return_speed=p.get('return_speed', 0.1))


def path_from_parameters(path_name, parameters) -> Path:
    """The exact path of a recorded TaskSamples / TaskReference (path_name, parameters);
    for a multi-pass reference the path of one pass."""
    return build_path(spec_from_parameters(path_name, parameters))


def plan_from_parameters(path_name, parameters) -> Plan:
    return plan(spec_from_parameters(path_name, parameters))


def plan_trajectory(path_name, presets_file=None, **overrides) -> Plan:
    """One call: resolve_spec + plan. Keyword names as in resolve_spec (plain names)."""
    return plan(resolve_spec(path_name, overrides, presets_file=presets_file))


def build_trajectory(path_name, presets_file=None, **overrides) -> TaskSamples:
    """The TaskSamples of plan_trajectory (the architecture's TaskTrajectory)."""
    return plan_trajectory(path_name, presets_file=presets_file, **overrides).samples
