"""Path types, presets and trajectory planning (pure core: numpy, scipy, PyYAML).

Path types (`PATH_TYPES`), each with its parameters (`ParamSpec`, SI units):
  line, arc, spiral            eq. (57) with the section-5 timings (A8, T1)
  raster, concentric,          Fig. 4 CCOS tool paths over a mirror of diameter
  archimedean                  `mirror_diameter` with `pitch` (T3-T5)
  ellipse, lissajous, rose     parametric families with named numeric parameters
  csv                          waypoints x, y[, z] of a CSV file, C2 cubic spline (T6)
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
from . import curves
from .passes import repeat_passes
from .path import Path

PACKAGE_NAME = 'ompr_contour_ctrl'
PRESETS_FILE_NAME = 'paths.yaml'
TIMINGS = ('native', 'arc_length')
MAX_SAMPLES = 5_000_000
TAU = 2.0 * math.pi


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


# -------------------------------------------------------------------------------------
# Shared parameters
# -------------------------------------------------------------------------------------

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

_DIAMETER = ParamSpec('mirror_diameter', 0.4, 'Diameter of the mirror the tool path covers, m',
                      1e-4, 20.0, True)
_PITCH = ParamSpec('pitch', 0.02, 'Distance between neighbouring tool path lines, m '
                   '(at most the mirror diameter)', 1e-5, 20.0, True)


def _center_params():
    return (ParamSpec('center_x', 0.0, 'X of the centre, world frame, m', -10.0, 10.0),
            ParamSpec('center_y', 0.0, 'Y of the centre, world frame, m', -10.0, 10.0))


# -------------------------------------------------------------------------------------
# Builders: geometry dict (plain names) -> (PlanarCurve, description dict)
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


def _build_line(g):
    p0 = (_finite(g['start_x'], 'line.start_x'), _finite(g['start_y'], 'line.start_y'))
    p1 = (_finite(g['end_x'], 'line.end_x'), _finite(g['end_y'], 'line.end_y'))
    _require(math.hypot(p1[0] - p0[0], p1[1] - p0[1]) > 1e-9, 'line.end_x',
             'the line needs two distinct end points')
    return curves.LineCurve(p0, p1)


def _build_arc(g):
    sweep = _finite(g['sweep'], 'arc.sweep')
    _require(sweep != 0.0 and abs(sweep) <= 100 * TAU, 'arc.sweep',
             'must be non-zero and at most 100 turns, got %r' % sweep)
    return curves.ArcCurve((_finite(g['center_x'], 'arc.center_x'),
                            _finite(g['center_y'], 'arc.center_y')),
                           _positive(g['radius'], 'arc.radius'),
                           _finite(g['start_angle'], 'arc.start_angle'), sweep)


def _build_spiral(g):
    turns = _positive(g['turns'], 'spiral.turns')
    _require(turns <= 1000, 'spiral.turns', 'at most 1000 turns, got %r' % turns)
    return curves.ArchimedeanCurve(_positive(g['pitch'], 'spiral.pitch'), turns,
                                   _finite(g['phase'], 'spiral.phase'),
                                   (_finite(g['center_x'], 'spiral.center_x'),
                                    _finite(g['center_y'], 'spiral.center_y')))


def _diameter_and_pitch(g):
    diameter = _positive(g['mirror_diameter'], 'mirror_diameter')
    pitch = _positive(g['pitch'], 'pitch')
    _require(pitch <= diameter, 'pitch', 'pitch %g m is larger than the mirror diameter %g m'
             % (pitch, diameter))
    _require(diameter / pitch <= 20000, 'pitch',
             'pitch %g m gives more than 20000 lines over %g m' % (pitch, diameter))
    return diameter, pitch


def _build_raster(g):
    diameter, pitch = _diameter_and_pitch(g)
    overtravel = _finite(g['overtravel'], 'raster.overtravel')
    _require(overtravel >= 0.0, 'raster.overtravel', 'must be >= 0, got %r' % overtravel)
    radius = 0.5 * diameter
    count = max(1, int(math.floor(diameter / pitch + 1e-9)))
    ys = (np.arange(count) - 0.5 * (count - 1)) * pitch        # strip centres
    half = np.sqrt(np.maximum(radius * radius - ys * ys, 0.0))
    lines = []
    x_start = -(half[0] + overtravel)
    for k in range(count):
        direction = 1.0 if k % 2 == 0 else -1.0
        reach = max(half[k], half[k + 1]) if k + 1 < count else half[k]
        x_end = direction * (reach + overtravel)
        lines.append((float(ys[k]), float(x_start), float(x_end)))
        x_start = x_end
    return curves.RasterCurve(lines, pitch)


def _build_concentric(g):
    diameter, pitch = _diameter_and_pitch(g)
    transition = _positive(g['transition_angle'], 'concentric.transition_angle')
    _require(transition <= math.pi, 'concentric.transition_angle',
             'must be in (0, pi], got %r' % transition)
    radius = 0.5 * diameter
    count = max(1, int(math.floor(radius / pitch + 1e-9)))
    radii = radius - (count - 1 - np.arange(count)) * pitch
    if bool(g['inward']):
        radii = radii[::-1]
    return curves.ConcentricCurve(radii, transition,
                                  _finite(g['start_angle'], 'concentric.start_angle'))


def _build_archimedean(g):
    diameter, pitch = _diameter_and_pitch(g)
    return curves.ArchimedeanCurve(pitch, 0.5 * diameter / pitch,
                                   _finite(g['phase'], 'archimedean.phase'))


def _check_regular(curve, parameter, what):
    u = np.linspace(curve.u_start, curve.u_end, 20001)
    speed = np.linalg.norm(curve.derivatives(u)[1], axis=-1)
    _require(float(np.min(speed)) > 1e-6 * float(np.max(speed)), parameter,
             '%s: the curve stops (zero speed, a cusp) near parameter %.6g'
             % (what, u[int(np.argmin(speed))]))


def _build_ellipse(g):
    turns = _positive(g['turns'], 'ellipse.turns')
    _require(turns <= 1000, 'ellipse.turns', 'at most 1000 turns')
    return curves.EllipseCurve(_positive(g['semi_major'], 'ellipse.semi_major'),
                               _positive(g['semi_minor'], 'ellipse.semi_minor'), turns,
                               _finite(g['start_angle'], 'ellipse.start_angle'),
                               _finite(g['rotation'], 'ellipse.rotation'),
                               (_finite(g['center_x'], 'ellipse.center_x'),
                                _finite(g['center_y'], 'ellipse.center_y')))


def _build_lissajous(g):
    cycles = _positive(g['cycles'], 'lissajous.cycles')
    _require(cycles <= 1000, 'lissajous.cycles', 'at most 1000 cycles')
    curve = curves.LissajousCurve(_positive(g['amplitude_x'], 'lissajous.amplitude_x'),
                                  _positive(g['amplitude_y'], 'lissajous.amplitude_y'),
                                  _positive(g['frequency_x'], 'lissajous.frequency_x'),
                                  _positive(g['frequency_y'], 'lissajous.frequency_y'),
                                  _finite(g['phase'], 'lissajous.phase'), cycles,
                                  (_finite(g['center_x'], 'lissajous.center_x'),
                                   _finite(g['center_y'], 'lissajous.center_y')))
    _check_regular(curve, 'lissajous.phase', 'frequencies and phase give a cusp')
    return curve


def _build_rose(g):
    revolutions = _positive(g['revolutions'], 'rose.revolutions')
    _require(revolutions <= 1000, 'rose.revolutions', 'at most 1000 revolutions')
    return curves.RoseCurve(_positive(g['amplitude'], 'rose.amplitude'),
                            _positive(g['petals'], 'rose.petals'), revolutions,
                            _finite(g['phase'], 'rose.phase'),
                            (_finite(g['center_x'], 'rose.center_x'),
                             _finite(g['center_y'], 'rose.center_y')))


def read_waypoints(file):
    """(waypoints (M, 2 or 3), row numbers) of a CSV file: x, y[, z] in m, one per row.

    Separators: comma, semicolon or white space; '#' starts a comment; one header row of
    names (no field a number) is allowed before the first waypoint. Raises
    PathParameterError('path', ...) naming the file, the row and the rule.
    """
    path = pathlib.Path(str(file)).expanduser()
    _require(str(file) != '', 'path', 'csv: needs a file name (csv:FILE)')
    _require(path.is_file(), 'path', "csv file '%s' does not exist" % path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise PathParameterError('path', "cannot read csv file '%s': %s" % (path, error)) from None
    rows, columns = [], None
    for number, line in enumerate(text.splitlines(), start=1):
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        fields = [f for f in line.replace(',', ' ').replace(';', ' ').split() if f]
        try:
            values = [float(f) for f in fields]
        except ValueError:
            _require(not rows and columns is None and not any(map(_is_number, fields)),
                     'path', "csv file '%s' row %d: not numbers: %r (a waypoint row is x, y[, "
                     "z] in m; only one header row of names may come before the first)"
                     % (path, number, line))
            columns = len(fields)       # the header row
            continue
        _require(len(values) in (2, 3), 'path', "csv file '%s' row %d: %d values, expected "
                 "x, y or x, y, z" % (path, number, len(values)))
        if rows:
            _require(len(values) == len(rows[0][1]), 'path',
                     "csv file '%s' row %d: %d values, the first row has %d"
                     % (path, number, len(values), len(rows[0][1])))
        _require(all(math.isfinite(v) for v in values), 'path',
                 "csv file '%s' row %d: NaN or infinite value %r" % (path, number, line))
        rows.append((number, values))
    _require(len(rows) >= 4, 'path', "csv file '%s' has %d waypoints, at least 4 are needed"
             % (path, len(rows)))
    return np.array([v for _, v in rows], dtype=float), [n for n, _ in rows]


def _is_number(text):
    try:
        float(text)
    except ValueError:
        return False
    return True


def _build_csv(g, surface):
    if g.get('waypoints') is not None:
        points = np.asarray(g['waypoints'], dtype=float)
        rows = list(range(1, points.shape[0] + 1))
        _require(points.ndim == 2 and points.shape[1] in (2, 3), 'path',
                 'waypoints must be rows of x, y[, z]')
        _require(points.shape[0] >= 4, 'path', '%d waypoints, at least 4 are needed'
                 % points.shape[0])
        _require(bool(np.all(np.isfinite(points))), 'path', 'waypoints contain NaN or inf')
    else:
        points, rows = read_waypoints(g['file'])
    source = "csv file '%s'" % g['file'] if g.get('waypoints') is None else 'csv waypoints'
    tolerance = _finite(g['z_tolerance'], 'csv.z_tolerance')
    if points.shape[1] == 3:
        off = np.abs(points[:, 2] - surface.height(points[:, 0], points[:, 1]))
        worst = int(np.argmax(off))
        _require(off[worst] <= tolerance, 'path', '%s row %d: z = %.6g m is %.3g m off '
                 'the surface (csv.z_tolerance %.3g m)'
                 % (source, rows[worst], points[worst, 2], off[worst], tolerance))
    xy = points[:, :2]
    chords = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    bad = np.nonzero(chords <= 1e-9)[0]
    if bad.size:
        i = int(bad[0])
        raise PathParameterError('path', '%s rows %d and %d coincide at (x, y) = (%.6g, '
                                 '%.6g) m: consecutive waypoints must be more than 1e-9 m '
                                 'apart' % (source, rows[i], rows[i + 1], xy[i, 0], xy[i, 1]))
    return curves.SplineCurve(xy), {'waypoints': points.tolist()}


PATH_TYPES = {}


def _register(path_type):
    PATH_TYPES[path_type.name] = path_type


_register(PathType(
    'line', 'Straight line, eq. (57): X = 70 t1 - R_g mm, 700 mm along X at Y = 0 in 20 s '
    '(section 5.1)',
    (ParamSpec('start_x', -0.35, 'X of the start point, m', -10.0, 10.0),
     ParamSpec('start_y', 0.0, 'Y of the start point, m', -10.0, 10.0),
     ParamSpec('end_x', 0.35, 'X of the end point, m', -10.0, 10.0),
     ParamSpec('end_y', 0.0, 'Y of the end point, m', -10.0, 10.0)),
    _build_line, timing='native', duration=20.0, sample_period=0.02))

_register(PathType(
    'arc', 'Circular arc, eq. (57): R 200 mm once round from 3 pi / 2 in 20 s (section 5.2)',
    _center_params() + (
        ParamSpec('radius', 0.2, 'Radius, m', 1e-5, 10.0),
        ParamSpec('start_angle', 1.5 * math.pi, 'Polar angle of the start point, rad', -1e3, 1e3),
        ParamSpec('sweep', TAU, 'Swept angle, rad (> 0 counter-clockwise about +Z)', -1e3, 1e3)),
    _build_arc, timing='native', duration=20.0, sample_period=0.02))

_register(PathType(
    'spiral', 'Archimedean spiral r = pitch theta / 2 pi, eq. (57): X = 20 t3 cos(pi/2 t3 + '
    'pi/2) mm, t3 = 0..10 in 40 s (section 5.3): pitch 80 mm, 2.5 turns, to R 200 mm',
    _center_params() + (
        ParamSpec('pitch', 0.08, 'Radial growth per turn, m', 1e-5, 10.0),
        ParamSpec('turns', 2.5, 'Number of turns from the centre', 1e-3, 1000.0),
        ParamSpec('phase', 0.5 * math.pi, 'Polar angle of the initial direction, rad',
                  -1e3, 1e3)),
    _build_spiral, timing='native', duration=40.0, sample_period=0.04))

_register(PathType(
    'raster', 'Fig. 4 grid tool path: lines along X with pitch over the mirror disc, joined '
    'by smooth (G2) U-turns outside the line ends',
    (_DIAMETER, _PITCH,
     ParamSpec('overtravel', 0.0, 'Extra line length beyond the mirror edge at each end, m',
               0.0, 10.0)),
    _build_raster, native_timing=False))

_register(PathType(
    'concentric', 'Fig. 4 concentric circles with pitch over the mirror, joined by smooth '
    'radial transitions',
    (_DIAMETER, _PITCH,
     ParamSpec('transition_angle', 0.5 * math.pi, 'Angle over which the tool moves to the '
               'next circle, rad (0, pi]', 1e-3, math.pi),
     ParamSpec('start_angle', 1.5 * math.pi, 'Polar angle of the start point, rad', -1e3, 1e3),
     ParamSpec('inward', False, 'Run from the outer circle inward (default: outward)')),
    _build_concentric))

_register(PathType(
    'archimedean', 'Fig. 4 Archimedean spiral tool path with pitch from the centre to the '
    'mirror edge',
    (_DIAMETER, _PITCH,
     ParamSpec('phase', 0.5 * math.pi, 'Polar angle of the initial direction, rad', -1e3, 1e3)),
    _build_archimedean))

_register(PathType(
    'ellipse', 'Ellipse (a cos tau, b sin tau), rotated and centred',
    _center_params() + (
        ParamSpec('semi_major', 0.2, 'Semi-axis along the rotated X, m', 1e-5, 10.0),
        ParamSpec('semi_minor', 0.1, 'Semi-axis along the rotated Y, m', 1e-5, 10.0),
        ParamSpec('turns', 1.0, 'Number of turns', 1e-3, 1000.0),
        ParamSpec('start_angle', 0.0, 'Start value of the parameter tau, rad', -1e3, 1e3),
        ParamSpec('rotation', 0.0, 'Rotation of the axes about +Z, rad', -1e3, 1e3)),
    _build_ellipse, duration=20.0))

_register(PathType(
    'lissajous', 'Lissajous figure (A_x sin(f_x tau + phase), A_y sin(f_y tau)), '
    'tau = 0..2 pi cycles',
    _center_params() + (
        ParamSpec('amplitude_x', 0.15, 'Amplitude along X, m', 1e-5, 10.0),
        ParamSpec('amplitude_y', 0.15, 'Amplitude along Y, m', 1e-5, 10.0),
        ParamSpec('frequency_x', 3.0, 'Frequency f_x (per 2 pi of tau)', 1e-3, 1000.0),
        ParamSpec('frequency_y', 2.0, 'Frequency f_y (per 2 pi of tau)', 1e-3, 1000.0),
        ParamSpec('phase', 0.5 * math.pi, 'Phase of the X motion, rad', -1e3, 1e3),
        ParamSpec('cycles', 1.0, 'Range of tau in units of 2 pi', 1e-3, 1000.0)),
    _build_lissajous, duration=20.0))

_register(PathType(
    'rose', 'Rose (rhodonea) r = A cos(k theta), theta = 0..2 pi revolutions',
    _center_params() + (
        ParamSpec('amplitude', 0.15, 'Petal length A, m', 1e-5, 10.0),
        ParamSpec('petals', 3.0, 'k (k petals for odd k over half a revolution)', 1e-3, 1000.0),
        ParamSpec('revolutions', 0.5, 'Range of theta in units of 2 pi', 1e-3, 1000.0),
        ParamSpec('phase', 0.0, 'Rotation about +Z, rad', -1e3, 1e3)),
    _build_rose, duration=20.0))

_register(PathType(
    'csv', 'Waypoints x, y[, z] (m) of a CSV file (path csv:FILE), C2 cubic spline through '
    'them (periodic if the first and last coincide), run by arc length',
    (ParamSpec('z_tolerance', 1e-4, 'Largest allowed distance of a given z from the surface, '
               'm', 0.0, 10.0),),
    None))


def build_curve(type_name, geometry, surface):
    """(PlanarCurve, description extras) for a type and complete geometry dict."""
    if type_name == 'csv':
        return _build_csv(geometry, surface)
    return PATH_TYPES[type_name].builder(geometry), {}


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
