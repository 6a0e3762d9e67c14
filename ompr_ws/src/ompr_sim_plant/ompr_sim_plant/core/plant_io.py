"""What goes into and out of the servo plant (plant.py): its options, one servo command
and the plant state of one step, in AXIS_NAMES order and SI units. Pure numpy.

A state made by PlantState.copy(), ServoPlant.reset() or step() keeps its float fields as
views of one flat array (`state_image`, layout `STATE_IMAGE`), so that a run can record a
step in one row copy (ompr_experiments.core.batch).
"""

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

__all__ = ['PlantOptions', 'PlantCommand', 'PlantState', 'N_AXES', 'N_LEGS', 'MODE_RUN',
           'MODE_HOLD', 'CommandError', 'STATE_IMAGE', 'state_image', 'new_state']

N_AXES = 5
N_LEGS = 3
MODE_RUN = 0
MODE_HOLD = 1


class CommandError(ValueError):
    """A command the plant refuses (wrong size, NaN/Inf)."""


def _vec(value, name, size=N_AXES):
    a = np.array(np.broadcast_to(np.asarray(value, dtype=float), (size,)), dtype=float)
    if not np.all(np.isfinite(a)):
        raise ValueError('option %s must be finite, got %s' % (name, a))
    return a


@dataclass
class PlantOptions:
    """Plant options. Per-axis values are scalars or 5-vectors (AXIS_NAMES order)."""
    control_period: float = 1e-3             # s, T (the command/state exchange period)
    inner_steps: int = 5                     # inner steps per period, h = T / inner_steps
    seed: int = 0                            # seed of every random draw of the plant
    dynamics_update: str = 'period'          # 'period' or 'inner': when M_q, C_q, G_q are computed
    dynamics_interval: int = 1               # with 'period': evaluate them every this many periods
    # measurement
    encoder_resolution: Sequence[float] = 0.0   # m or rad per count; 0: no quantisation
    position_noise_std: Sequence[float] = 0.0   # m or rad, white Gaussian on measured q
    velocity_noise_std: Sequence[float] = 0.0   # m/s or rad/s, on measured qdot
    # load disturbances (N at the legs, N*m at the heads), held over each control period
    disturbance_force: Sequence[float] = 0.0     # constant
    disturbance_std: Sequence[float] = 0.0       # white Gaussian, one draw per period
    disturbance_amplitude: Sequence[float] = 0.0  # sinusoid (e.g. the CCOS tool's revolution)
    disturbance_frequency: Sequence[float] = 0.0  # Hz
    # plant / nominal model mismatch (the controller's model is the nominal robot)
    mass_scale: float = 1.0                  # scales M_q, C_q, G_q and the heads' load inertia
    friction_scale: Sequence[float] = 1.0    # scales Coulomb and viscous friction per axis
    mismatch_std: float = 0.0                # extra random relative spread of both (seeded)
    # friction model
    friction_velocity: Sequence[float] = 1e-3  # m/s or rad/s: Coulomb F_c tanh(v / v_s)
    # transmission and command path (docs/assumptions.md P17, P18)
    transmission_stiffness: Sequence[float] = 0.0  # N/m (legs), N*m/rad (heads); 0: rigid
    command_latency: int = 0                 # control periods between a command and its use
    # outputs
    tool_pose: bool = True                   # compute the true tool pose/velocity every step

    def validated(self):
        o = PlantOptions(**self.__dict__)
        o.control_period = float(o.control_period)
        if not (o.control_period > 0.0 and math.isfinite(o.control_period)):
            raise ValueError('control_period must be positive, got %r' % self.control_period)
        o.inner_steps = int(o.inner_steps)
        if o.inner_steps < 1:
            raise ValueError('inner_steps must be >= 1, got %r' % self.inner_steps)
        o.seed = int(o.seed)
        o.tool_pose = bool(o.tool_pose)
        o.dynamics_interval = int(o.dynamics_interval)
        if o.dynamics_interval < 1:
            raise ValueError('dynamics_interval must be >= 1, got %r' % self.dynamics_interval)
        if o.dynamics_update not in ('period', 'inner'):
            raise ValueError("dynamics_update must be 'period' or 'inner', got %r"
                             % self.dynamics_update)
        for name in ('encoder_resolution', 'position_noise_std', 'velocity_noise_std',
                     'disturbance_std', 'disturbance_amplitude', 'disturbance_frequency',
                     'friction_scale', 'friction_velocity', 'transmission_stiffness'):
            value = _vec(getattr(o, name), name)
            if np.any(value < 0.0):
                raise ValueError('option %s must not be negative, got %s' % (name, value))
            setattr(o, name, value)
        if np.any(o.friction_velocity <= 0.0):
            raise ValueError('friction_velocity must be positive')
        o.disturbance_force = _vec(o.disturbance_force, 'disturbance_force')
        o.mass_scale = float(o.mass_scale)
        if not o.mass_scale > 0.0:
            raise ValueError('mass_scale must be positive, got %r' % self.mass_scale)
        if isinstance(o.command_latency, bool) or int(o.command_latency) != o.command_latency \
                or not 0 <= int(o.command_latency) <= 1000:
            raise ValueError('command_latency must be a whole number of periods in 0..1000, '
                             'got %r' % self.command_latency)
        o.command_latency = int(o.command_latency)
        o.mismatch_std = float(o.mismatch_std)
        if not 0.0 <= o.mismatch_std < 0.5:
            raise ValueError('mismatch_std must be in [0, 0.5), got %r' % self.mismatch_std)
        return o


@dataclass
class PlantCommand:
    """One servo command (the ServoCommand message without the header), AXIS_NAMES order."""
    position_reference: np.ndarray
    compensation: np.ndarray = None
    velocity_feedforward: np.ndarray = None
    torque_feedforward: np.ndarray = None
    mode: int = MODE_RUN
    step_index: Optional[int] = None


def _zeros5():
    return np.zeros(N_AXES)


@dataclass
class PlantState:
    """The plant at time step_index * T. Vectors in AXIS_NAMES order (m / rad).

    position/velocity: what the drive measures at its motor encoder: the position at the
    instant (quantised and noisy if enabled) and the mean velocity over the period that
    ends here, (position - previous position) / T before the noise (the encoder's M-method
    speed; assumption P19); true_position/true_velocity: the simulated drive state at the
    instant (motor side, axis units); load_position: the axes after the transmission's
    elastic deflection (true_position - (effort - calibration effort) / stiffness, P17;
    equal to true_position for a rigid one); effort: driving force of each branch
    (N, the force the screw applies to the leg, + = pushing the platform out) and the head
    torques (N*m); current: armature currents (A). platform_position: r2 (O2, fixed frame).
    tool_*: the tool point S, the spindle axis w and the tool rotation [u v w] at the
    instant, from load_position, and the tool's mean linear and angular velocity over the
    period that ends here (from the pose change), all in the world frame (a laser tracker's
    view); platform_*: from the drive state.
    """
    step_index: int = 0
    time: float = 0.0
    position: np.ndarray = field(default_factory=_zeros5)
    velocity: np.ndarray = field(default_factory=_zeros5)
    true_position: np.ndarray = field(default_factory=_zeros5)
    true_velocity: np.ndarray = field(default_factory=_zeros5)
    effort: np.ndarray = field(default_factory=_zeros5)
    current: np.ndarray = field(default_factory=_zeros5)
    platform_position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    platform_velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    tool_position: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    tool_axis: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    tool_rotation: np.ndarray = field(default_factory=lambda: np.full((3, 3), np.nan))
    tool_velocity: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    tool_angular_velocity: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    load_position: np.ndarray = field(default_factory=_zeros5)
    braking: bool = False
    saturated: np.ndarray = field(default_factory=lambda: np.zeros(N_AXES, dtype=bool))

    def copy(self):
        """A copy (new arrays, the float ones views of one flat array: state_image)."""
        out = new_state()
        out.fill_from(self)
        return out

    def fill_from(self, other):
        for name, value in other.__dict__.items():
            mine = getattr(self, name)
            if isinstance(value, np.ndarray):
                mine[...] = value
            else:
                setattr(self, name, value)
        return self


# A fresh PlantState for every step without the dataclass's 15 default factories: one
# buffer (the defaults) copied, the float fields as views into it. The fields a run records
# come first (STATE_IMAGE: what ompr_experiments.core.batch copies per step in one go).
_STATE_FIELDS = (('position', 5), ('velocity', 5), ('effort', 5), ('tool_position', 3),
                 ('tool_velocity', 3), ('tool_rotation', 9), ('tool_angular_velocity', 3),
                 ('true_position', 5), ('true_velocity', 5), ('current', 5),
                 ('platform_position', 3), ('platform_velocity', 3), ('tool_axis', 3),
                 ('load_position', 5))
_STATE_SLICES = []
_offset = 0
for _name, _size in _STATE_FIELDS:
    _STATE_SLICES.append((_name, slice(_offset, _offset + _size)))
    _offset += _size
_STATE_TEMPLATE = np.zeros(_offset)
for _name, _slice in _STATE_SLICES:
    if _name.startswith('tool_'):
        _STATE_TEMPLATE[_slice] = np.nan          # the tool fields start as NaN
# (field, start, stop) in the flat array of a state made by copy() or step(): state_image
STATE_IMAGE = tuple((_name, _slice.start, _slice.stop) for _name, _slice in _STATE_SLICES)
del _offset, _name, _size, _slice


def state_image(state):
    """The flat float64 array (layout STATE_IMAGE) whose views are the float fields of
    `state` (a state from PlantState.copy(), ServoPlant.reset() or step()), else None (e.g.
    a PlantState() of the dataclass, or a field bound to another array)."""
    buf = state.position.base
    if buf is None or buf.shape != _STATE_TEMPLATE.shape or buf.dtype != np.float64:
        return None
    start = buf.__array_interface__['data'][0]
    for name, sl in _STATE_SLICES:
        a = getattr(state, name)
        if a.base is not buf or a.__array_interface__['data'][0] != start + 8 * sl.start:
            return None
    return buf


def new_state():
    """PlantState() (same field values), about 3x cheaper."""
    buf = _STATE_TEMPLATE.copy()
    s = PlantState.__new__(PlantState)
    d = s.__dict__
    d['step_index'] = 0
    d['time'] = 0.0
    for name, sl in _STATE_SLICES:
        d[name] = buf[sl]
    d['tool_rotation'] = d['tool_rotation'].reshape(3, 3)
    d['braking'] = False
    d['saturated'] = np.zeros(N_AXES, dtype=bool)
    return s
