"""The OMPR robot description: load and validate the robot YAML into frozen dataclasses.

API (stable):
    load_robot(path=None) -> RobotModel          default: the package's config/ompr_robot.yaml
    robot_from_dict(data, source='<dict>') -> RobotModel
    default_robot_file() -> pathlib.Path
    RobotConfigError(ValueError)                  message "<file>: <key.path>: <reason>"
    AXIS_NAMES                                    re-exported from samples.py
    RobotModel: name, source, format_version, frames (Frames), parallel (ParallelGeometry),
        serial (SerialGeometry), limits (Limits), inertia (Inertia), servo (tuple of 5
        LegServoParams / HeadServoParams of servo_model.py, the one servo-axis model, in
        AXIS_NAMES order), servo_by_name(axis),
        to_dict() (a deep copy of the parsed YAML, for recording runs)

All arrays in the model are read-only numpy float arrays; units are SI (see the YAML).
Frames: world O-XYZ (Z down), fixed O1-X1Y1Z1 (eq. 1), platform O2-x2y2z2.
"""

import copy
import dataclasses
import math
import os
import pathlib
from dataclasses import dataclass
from typing import Optional, Tuple, Union

import numpy as np
import yaml

from .samples import AXIS_NAMES
from .package_files import package_config_file
from .servo_model import HeadServoParams, LegServoParams, ServoAxisParams

__all__ = ['AXIS_NAMES', 'LEG_AXES', 'HEAD_AXES', 'RobotConfigError', 'RobotModel', 'Frames',
           'ParallelGeometry', 'SerialGeometry', 'Limits', 'Inertia', 'RigidBodyInertia',
           'AxisymmetricBodyInertia', 'LegRodInertia', 'ServoAxisParams', 'LegServoParams',
           'HeadServoParams', 'load_robot', 'robot_from_dict', 'default_robot_file']

LEG_AXES = AXIS_NAMES[:3]
HEAD_AXES = AXIS_NAMES[3:]
FORMAT_VERSION = 1
PACKAGE_NAME = 'ompr_kinematics'
DEFAULT_FILE_NAME = 'ompr_robot.yaml'


class RobotConfigError(ValueError):
    """A robot description file is invalid. `file`, `key` and `reason` are attributes."""

    def __init__(self, file, key, reason):
        self.file = str(file)
        self.key = key
        self.reason = reason
        super().__init__('%s: %s: %s' % (self.file, key or '<top level>', reason))


def _frozen(array):
    array = np.array(array, dtype=float)
    array.setflags(write=False)
    return array


# ----------------------------------------------------------------------------------------
# The dataclass tree
# ----------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Frames:
    """Eq. (1): P_world = q1 + R_O_O1 @ P_fixed, R_O_O1 = Rx(fixed_platform_tilt) (A2)."""
    fixed_platform_origin: np.ndarray    # q1 (3,), m, world
    fixed_platform_tilt: float           # rad
    mirror_plane_z: float                # m, world Z of the path plane (eq. 57)
    R_O_O1: np.ndarray                   # (3, 3), columns X1, Y1, Z1 in world


@dataclass(frozen=True, eq=False)
class ParallelGeometry:
    fixed_hinges: np.ndarray        # r_Ui (3, 3): row i = U_i in the fixed frame, m
    platform_hinges: np.ndarray     # u_i (3, 3): row i = u_i in the platform frame, m
    d1: float                       # m, O2 -> O3 along e_L (eq. 6)


@dataclass(frozen=True, eq=False)
class SerialGeometry:
    d2: float             # m, arm O3 -> O4 (eqs. 7-8)
    tool_length: float    # m, O4 -> S along w: q2 = (0, 0, tool_length) (eq. 5, A7)
    search_step: float    # rad, sigma of the numerical search (eq. 8)

    @property
    def q2(self):
        return np.array([0.0, 0.0, self.tool_length])


@dataclass(frozen=True, eq=False)
class Limits:
    leg_length: np.ndarray          # (3, 2) [min, max] per leg, m
    up_length: np.ndarray           # (2,) m
    head_psi: np.ndarray            # (2,) rad; psi is reported in [min, min + 2 pi)
    head_phi: np.ndarray            # (2,) rad
    max_jacobian_condition: float   # cond(J) above this is "near a singularity"


@dataclass(frozen=True, eq=False)
class RigidBodyInertia:
    """The moving assembly, rigid with the platform frame."""
    mass: float
    com: np.ndarray         # (3,) m, platform frame
    inertia: np.ndarray     # (3, 3) kg m^2 about the com, platform axes


@dataclass(frozen=True, eq=False)
class AxisymmetricBodyInertia:
    """A body symmetric about its chain axis; com at `com_distance` from its base hinge."""
    mass: float
    com_distance: float
    inertia_transverse: float
    inertia_axial: float


@dataclass(frozen=True, eq=False)
class LegRodInertia:
    """The piston rod; its com at `com_distance_from_top` (l_bi of eq. 21) back from u_i."""
    mass: float
    com_distance_from_top: float
    inertia_transverse: float
    inertia_axial: float


@dataclass(frozen=True, eq=False)
class Inertia:
    gravity: np.ndarray                       # (3,) m/s^2, world
    moving_body: RigidBodyInertia
    up_outer_tube: AxisymmetricBodyInertia
    leg_cylinder: AxisymmetricBodyInertia
    leg_rod: LegRodInertia


# The servo keys of the YAML: the fields of the one servo-axis model (servo_model.py).
_SERVO_COMMON = tuple(f.name for f in dataclasses.fields(ServoAxisParams) if f.name != 'axis')
_SERVO_LEG_ONLY = tuple(f.name for f in dataclasses.fields(LegServoParams)
                        if f.name not in _SERVO_COMMON + ('axis',))
_SERVO_HEAD_ONLY = tuple(f.name for f in dataclasses.fields(HeadServoParams)
                         if f.name not in _SERVO_COMMON + ('axis',))
_SERVO_MAY_BE_ZERO = ('B_1', 'coulomb_friction', 'viscous_friction')


@dataclass(frozen=True, eq=False)
class RobotModel:
    name: str
    source: str
    format_version: int
    frames: Frames
    parallel: ParallelGeometry
    serial: SerialGeometry
    limits: Limits
    inertia: Inertia
    servo: Tuple[ServoAxisParams, ...]
    _raw: dict = dataclasses.field(repr=False, default=None)

    axis_names = AXIS_NAMES

    def servo_by_name(self, axis):
        return self.servo[AXIS_NAMES.index(axis)]

    def to_dict(self):
        """A deep copy of the parsed description (what the file says), for run records."""
        return copy.deepcopy(self._raw)


# ----------------------------------------------------------------------------------------
# Validation helpers
# ----------------------------------------------------------------------------------------

class _Checker:
    def __init__(self, source):
        self.source = source

    def fail(self, key, reason):
        raise RobotConfigError(self.source, key, reason)

    def mapping(self, data, key, required, optional=()):
        if not isinstance(data, dict):
            self.fail(key, 'expected a mapping, got %s' % type(data).__name__)
        for name in data:
            if not isinstance(name, str):
                self.fail(key, 'keys must be strings, got %r' % (name,))
        unknown = sorted(set(data) - set(required) - set(optional))
        if unknown:
            self.fail(_join(key, unknown[0]), 'unknown key (known here: %s)'
                      % ', '.join(list(required) + list(optional)))
        missing = [name for name in required if name not in data]
        if missing:
            self.fail(_join(key, missing[0]), 'missing key')
        return data

    def number(self, value, key, positive=False, nonnegative=False):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(key, 'expected a number, got %r' % (value,))
        value = float(value)
        if not math.isfinite(value):
            self.fail(key, 'must be finite, got %r' % value)
        if positive and not value > 0.0:
            self.fail(key, 'must be positive, got %r' % value)
        if nonnegative and value < 0.0:
            self.fail(key, 'must not be negative, got %r' % value)
        return value

    def array(self, value, key, shape, positive=False):
        def shape_of(v):
            if isinstance(v, (list, tuple)):
                inner = {shape_of(item) for item in v}
                if len(inner) > 1:
                    return None
                return (len(v),) + (inner.pop() if inner else ())
            return ()
        got = shape_of(value)
        if got != tuple(shape):
            self.fail(key, 'expected shape %s, got %s' % (
                list(shape), 'a ragged list' if got is None else
                ('a scalar %r' % (value,) if got == () else list(got))))
        flat = np.array(value, dtype=object).reshape(-1)
        for index, item in enumerate(flat):
            self.number(item, '%s[%s]' % (key, ','.join(str(i) for i in np.unravel_index(
                index, shape))), positive=positive)
        return _frozen(np.array(value, dtype=float))


def _join(key, name):
    return '%s.%s' % (key, name) if key else str(name)


# ----------------------------------------------------------------------------------------
# Parsing
# ----------------------------------------------------------------------------------------

def default_robot_file() -> pathlib.Path:
    """share/ompr_kinematics/config/ompr_robot.yaml when installed, else the source copy."""
    return package_config_file(PACKAGE_NAME, DEFAULT_FILE_NAME,
                               pathlib.Path(__file__).resolve().parents[2])


def load_robot(path: Union[str, os.PathLike, None] = None) -> RobotModel:
    """Load and validate a robot description (YAML, as config/ompr_robot.yaml).

    Parameters
    ----------
    path : str or path-like, optional
        The YAML file (default: default_robot_file(), the package's config/ompr_robot.yaml).

    Returns
    -------
    RobotModel
        Frozen: frames, parallel and serial geometry (m), limits, inertia (kg, kg m^2),
        servo constants per axis (SI units), `source` the file read.

    Raises
    ------
    RobotConfigError
        The file cannot be read, is not YAML, or a key is missing or out of range; the
        message names the file, the key and the reason.
    """
    path = pathlib.Path(path) if path is not None else default_robot_file()
    try:
        text = path.read_text()
    except OSError as error:
        raise RobotConfigError(path, '', 'cannot read the file: %s' % error) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise RobotConfigError(path, '', 'not valid YAML: %s' % error) from None
    return robot_from_dict(data, source=str(path))


def robot_from_dict(data: dict, source: str = '<dict>') -> RobotModel:
    """Validate a parsed description (the YAML's top-level mapping) into a RobotModel;
    RobotConfigError names `source`, the key and the reason."""
    check = _Checker(source)
    check.mapping(data, '', ('format_version', 'name', 'frames', 'parallel', 'serial',
                             'limits', 'inertia', 'servo'))
    version = data['format_version']
    if isinstance(version, bool) or not isinstance(version, int) or version != FORMAT_VERSION:
        check.fail('format_version', 'unsupported version %r (this loader reads %d)'
                   % (version, FORMAT_VERSION))
    name = data['name']
    if not isinstance(name, str) or not name:
        check.fail('name', 'expected a non-empty string, got %r' % (name,))
    return RobotModel(name=name, source=str(source), format_version=version,
                      frames=_frames(check, data['frames']),
                      parallel=_parallel(check, data['parallel']),
                      serial=_serial(check, data['serial']),
                      limits=_limits(check, data['limits']),
                      inertia=_inertia(check, data['inertia']),
                      servo=_servo(check, data['servo']),
                      _raw=copy.deepcopy(data))


def _frames(check, data):
    check.mapping(data, 'frames', ('fixed_platform_origin', 'fixed_platform_tilt',
                                   'mirror_plane_z'))
    tilt = check.number(data['fixed_platform_tilt'], 'frames.fixed_platform_tilt')
    if not abs(tilt) < math.pi / 2:
        check.fail('frames.fixed_platform_tilt', 'must lie in (-pi/2, pi/2), got %r' % tilt)
    c, s = math.cos(tilt), math.sin(tilt)
    return Frames(
        fixed_platform_origin=check.array(data['fixed_platform_origin'],
                                          'frames.fixed_platform_origin', (3,)),
        fixed_platform_tilt=tilt,
        mirror_plane_z=check.number(data['mirror_plane_z'], 'frames.mirror_plane_z'),
        R_O_O1=_frozen([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]))


def _parallel(check, data):
    check.mapping(data, 'parallel', ('fixed_hinges', 'platform_hinges', 'd1'))
    fixed = check.array(data['fixed_hinges'], 'parallel.fixed_hinges', (3, 3))
    platform = check.array(data['platform_hinges'], 'parallel.platform_hinges', (3, 3))
    for key, hinges in (('parallel.fixed_hinges', fixed), ('parallel.platform_hinges', platform)):
        # three distinct, non-collinear hinge points, or the legs cannot hold the platform
        area = np.linalg.norm(np.cross(hinges[1] - hinges[0], hinges[2] - hinges[0]))
        if not area > 1e-6:
            check.fail(key, 'the three hinge points are collinear or coincide')
    return ParallelGeometry(fixed_hinges=fixed, platform_hinges=platform,
                            d1=check.number(data['d1'], 'parallel.d1', positive=True))


def _serial(check, data):
    check.mapping(data, 'serial', ('d2', 'tool_length', 'search_step'))
    step = check.number(data['search_step'], 'serial.search_step', positive=True)
    if not step < math.pi:
        check.fail('serial.search_step', 'must be smaller than pi, got %r' % step)
    return SerialGeometry(
        d2=check.number(data['d2'], 'serial.d2', positive=True),
        tool_length=check.number(data['tool_length'], 'serial.tool_length', nonnegative=True),
        search_step=step)


def _interval(check, value, key, positive=False):
    interval = check.array(value, key, (2,), positive=positive)
    if not interval[0] < interval[1]:
        check.fail(key, 'expected [min, max] with min < max, got %s' % list(interval))
    return interval


def _limits(check, data):
    check.mapping(data, 'limits', ('leg_length', 'up_length', 'head_psi', 'head_phi',
                                   'max_jacobian_condition'))
    legs = check.array(data['leg_length'], 'limits.leg_length', (3, 2), positive=True)
    for i in range(3):
        if not legs[i, 0] < legs[i, 1]:
            check.fail('limits.leg_length[%d]' % i, 'expected [min, max] with min < max, got %s'
                       % list(legs[i]))
    psi = _interval(check, data['head_psi'], 'limits.head_psi')
    if psi[1] - psi[0] > 2 * math.pi + 1e-9:
        check.fail('limits.head_psi', 'the range may span at most 2 pi, got %s' % list(psi))
    phi = _interval(check, data['head_phi'], 'limits.head_phi')
    cond = check.number(data['max_jacobian_condition'], 'limits.max_jacobian_condition',
                        positive=True)
    if not cond > 1.0:
        check.fail('limits.max_jacobian_condition', 'must exceed 1, got %r' % cond)
    return Limits(leg_length=legs,
                  up_length=_interval(check, data['up_length'], 'limits.up_length',
                                      positive=True),
                  head_psi=psi, head_phi=phi, max_jacobian_condition=cond)


def _inertia(check, data):
    check.mapping(data, 'inertia', ('gravity', 'moving_body', 'up_outer_tube', 'leg_cylinder',
                                    'leg_rod'))
    gravity = check.array(data['gravity'], 'inertia.gravity', (3,))
    key = 'inertia.moving_body'
    body = check.mapping(data['moving_body'], key, ('mass', 'com', 'inertia'))
    tensor = check.array(body['inertia'], key + '.inertia', (3, 3))
    if not np.allclose(tensor, tensor.T, rtol=0.0, atol=1e-12 * max(1.0, np.abs(tensor).max())):
        check.fail(key + '.inertia', 'must be symmetric')
    eig = np.linalg.eigvalsh(tensor)
    if not eig[0] > 0.0:
        check.fail(key + '.inertia', 'must be positive definite (eigenvalues %s)' % list(eig))
    if not eig[0] + eig[1] >= eig[2] * (1 - 1e-12):
        check.fail(key + '.inertia', 'violates the triangle inequality of principal moments '
                   '(eigenvalues %s)' % list(eig))
    moving = RigidBodyInertia(mass=check.number(body['mass'], key + '.mass', positive=True),
                              com=check.array(body['com'], key + '.com', (3,)),
                              inertia=tensor)

    def axisymmetric(name, distance_key, cls):
        key = 'inertia.' + name
        part = check.mapping(data[name], key, ('mass', distance_key, 'inertia_transverse',
                                               'inertia_axial'))
        return cls(**{
            'mass': check.number(part['mass'], key + '.mass', positive=True),
            distance_key: check.number(part[distance_key], key + '.' + distance_key,
                                       nonnegative=True),
            'inertia_transverse': check.number(part['inertia_transverse'],
                                               key + '.inertia_transverse', positive=True),
            'inertia_axial': check.number(part['inertia_axial'], key + '.inertia_axial',
                                          positive=True)})

    return Inertia(gravity=gravity, moving_body=moving,
                   up_outer_tube=axisymmetric('up_outer_tube', 'com_distance',
                                              AxisymmetricBodyInertia),
                   leg_cylinder=axisymmetric('leg_cylinder', 'com_distance',
                                             AxisymmetricBodyInertia),
                   leg_rod=axisymmetric('leg_rod', 'com_distance_from_top', LegRodInertia))


def _servo(check, data):
    check.mapping(data, 'servo', ('legs', 'heads'))
    params = []
    for group, axes, extra, cls in (('legs', LEG_AXES, _SERVO_LEG_ONLY, LegServoParams),
                                    ('heads', HEAD_AXES, _SERVO_HEAD_ONLY, HeadServoParams)):
        key = 'servo.' + group
        section = check.mapping(data[group], key, ('defaults', 'per_axis'))
        names = _SERVO_COMMON + extra
        defaults = check.mapping(section['defaults'], key + '.defaults', names)
        per_axis = section['per_axis']
        if per_axis is None:
            per_axis = {}
        check.mapping(per_axis, key + '.per_axis', (), optional=axes)
        for axis in axes:
            override = per_axis.get(axis) or {}
            check.mapping(override, '%s.per_axis.%s' % (key, axis), (), optional=names)
            values = {}
            for name in names:
                if name in override:
                    where, value = '%s.per_axis.%s.%s' % (key, axis, name), override[name]
                else:
                    where, value = '%s.defaults.%s' % (key, name), defaults[name]
                zero_ok = name in _SERVO_MAY_BE_ZERO
                values[name] = check.number(value, where, positive=not zero_ok,
                                            nonnegative=zero_ok)
                if name == 'efficiency' and values[name] > 1.0:
                    check.fail(where, 'an efficiency cannot exceed 1, got %r' % values[name])
            params.append(cls(axis=axis, **values))
    return tuple(params)


def describe(robot: Optional[RobotModel] = None) -> str:
    """A one-line summary, for logs."""
    robot = robot or load_robot()
    return '%s (%s): d1=%.3f d2=%.3f tool=%.3f m' % (robot.name, robot.source, robot.parallel.d1,
                                                     robot.serial.d2, robot.serial.tool_length)
