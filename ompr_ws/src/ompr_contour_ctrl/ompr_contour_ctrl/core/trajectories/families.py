"""The families of path types (pure core): each type's parameters and its builder,
geometry dict (plain names) -> PlanarCurve, registered in `PATH_TYPES`:
  line, arc, spiral            eq. (57) with the section-5 timings (A8, T1)
  raster, concentric,          Fig. 4 CCOS tool paths over a mirror of diameter
  archimedean                  `mirror_diameter` with `pitch` (T3-T5)
  ellipse, lissajous, rose     parametric families with named numeric parameters
  csv                          waypoints of a CSV file (waypoints.py)
"""

import math

import numpy as np

from . import curves
from .params import ParamSpec, PathType, _finite, _positive, _require
from .waypoints import _build_csv

TAU = 2.0 * math.pi

_DIAMETER = ParamSpec('mirror_diameter', 0.4, 'Diameter of the mirror the tool path covers, m',
                      1e-4, 20.0, True)
_PITCH = ParamSpec('pitch', 0.02, 'Distance between neighbouring tool path lines, m '
                   '(at most the mirror diameter)', 1e-5, 20.0, True)


def _center_params():
    return (ParamSpec('center_x', 0.0, 'X of the centre, world frame, m', -10.0, 10.0),
            ParamSpec('center_y', 0.0, 'Y of the centre, world frame, m', -10.0, 10.0))



# -------------------------------------------------------------------------------------
# Builders: geometry dict (plain names) -> PlanarCurve
# -------------------------------------------------------------------------------------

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

