"""The servo plant: three UPS branches coupled through the robot's leg-space dynamics
(eqs. 25-27) and the two serial heads, each driven by the Fig. 8 cascade. Pure numpy/scipy.

    plant = ServoPlant(robot_model, PlantOptions(control_period=1e-3, inner_steps=5, seed=1))
    state = plant.reset(q0)                       # at rest at q0, holding gravity
    state = plant.step(PlantCommand(position_reference=q_ref_k, ...))   # -> state k+1
    plant.brake()                                 # speed to zero under the current limit

Mechanics (fixed frame O1, legs l, assumption P9): with F_m = eta n K_T i the motor force at
the leg, R = diag(eta J n^2) the reflected rotor inertia and b the viscous friction,

    (M_q + R) Lddot = F_m - b Ldot - (C_q Ldot + G_q + F_coulomb + F_disturbance)   (eq. 25)

The driving force (effort) of a branch is the force the screw applies to the leg,
F_s = F_m - eta B_1 n^2 Ldot - R Lddot = M_q Lddot + C_q Ldot + G_q + friction_leg + disturbance.

Integration (assumption P10): each axis's linear cascade, including its own mass
(reflected rotor + the diagonal M_q(i,i) at the reset pose) and viscous friction, is stepped
exactly (ServoBank, h = T / inner_steps). The rest of the load is
F_ext = h + (M_q - D) (M_q + R)^-1 (F_m - b Ldot - h), h = C_q Ldot + G_q + F_coulomb +
F_dist, which makes every leg accelerate exactly as the coupled eq. (25) (a Jacobi partition
of the mass matrix: the ~107 kg reflected inertia sits in the exact part). Its affine part
is integrated as an implicit first-order hold over the inner step (stable whatever the size
of the off-diagonal coupling), the Coulomb friction by Heun's predictor-corrector; both are
folded into one matrix per period (ServoBank.prepare_coupled). Second order in h: 1.1e-8 m
(legs) and 2.1e-7 rad (heads) against solve_ivp at the default 5 inner steps of a 1 ms
period on a harsh move. M_q, C_q, G_q are evaluated once per control period at its start
(dynamics_update='period', optionally every dynamics_interval periods) or every inner step
('inner').

Two implementations of the step, same formulas: the numpy one below (the reference, ~400 us
per 1 ms period with the kinematics/dynamics calls and the tool pose; benchmarks/
bench_plant.py) and a compiled one (`fast`, the default when numba is installed: the
kernels of ompr_kinematics.core.fast, ServoBank.run_period and three below; benchmarks/
bench_hotpath.py). With the dynamics once per period and no disturbance drawn per period
(the paper's runs) the compiled period is one kernel call (_period_k, ~15 us; the separate
calls cost ~8 us more in dispatch and Python), bitwise equal to the separate kernels
(tests/unit/test_fast_paths_fused.py). The paths agree to rounding (tests/unit/
test_fast_paths_plant.py); each is deterministic. ServoPlant(..., fast=False) selects the numpy
path; a custom `kinematics` object always runs on it.
"""

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from ompr_kinematics.core import fast as _fastkin
from ompr_kinematics.core.fast import dynamics_kernel, forward_tool_kernel
from ompr_kinematics.core.jit import HAVE_JIT, kernel
from ompr_kinematics.core.parallel import ForwardKinematicsError

from . import servo_branch as _servo_branch
from .servo_branch import (N_STATES, S_I, S_Q, S_V, U_IFF, U_R, U_VFF, ServoBank, _Arena,
                           _bank_period, _I_SAT, _W_BUF, _W_P0, _W_PCC, _W_Q, _W_XA, inv3,
                           servo_constants)

__all__ = ['PlantOptions', 'PlantCommand', 'PlantState', 'ServoPlant', 'N_AXES', 'N_LEGS',
           'MODE_RUN', 'MODE_HOLD', 'CommandError', 'STATE_IMAGE', 'state_image']

N_AXES = 5
N_LEGS = 3
_EYE3 = np.eye(3)
_DIAG3 = np.diag_indices(3)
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
                     'friction_scale', 'friction_velocity'):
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

    position/velocity: what the drive measures (encoder: quantisation and noise if enabled);
    true_position/true_velocity: the simulated truth; effort: driving force of each branch
    (N, the force the screw applies to the leg, + = pushing the platform out) and the head
    torques (N*m); current: armature currents (A). platform_position: r2 (O2, fixed frame).
    tool_*: the tool point S, the spindle axis w, the tool rotation [u v w] and the tool
    velocity, all in the world frame, from the true state (a laser tracker's view).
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
    braking: bool = False
    saturated: np.ndarray = field(default_factory=lambda: np.zeros(N_AXES, dtype=bool))

    def copy(self):
        """A copy (new arrays, the float ones views of one flat array: state_image)."""
        out = _new_state()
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
                 ('platform_position', 3), ('platform_velocity', 3), ('tool_axis', 3))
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


def _new_state():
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


class _Kinematics:
    """The robot model calls the plant needs (ompr_kinematics API), in one place."""

    def __init__(self, robot):
        from ompr_kinematics.core.parallel import ParallelModule
        from ompr_kinematics.core.dynamics import ParallelDynamics
        self.robot = robot
        self.parallel = ParallelModule(robot)
        self.dynamics = ParallelDynamics(robot, self.parallel)
        self.home_r2 = np.array(self.parallel.home_r2, dtype=float)
        try:
            from ompr_kinematics.core.robot import OmprRobot
            self.machine = OmprRobot(robot)
        except ImportError:        # robot.py not there yet: no tool pose
            self.machine = None

    def forward(self, legs, r2_guess):
        return self.parallel.forward(legs, r2_guess)

    def jacobian(self, r2):
        return self.parallel.jacobian(r2)

    def leg_space_terms(self, r2, r2dot):
        return self.dynamics.leg_space_terms(r2, r2dot)

    def tool(self, q, qdot, r2, state):
        """Fill the tool pose and velocity of `state` (world frame) from the true q, qdot."""
        if self.machine is None:
            return
        pose = self.machine.forward(q, r2_guess=r2)
        state.tool_position[:] = pose.position
        state.tool_axis[:] = pose.normal
        state.tool_rotation[:] = pose.spindle_rotation
        velocity = self.machine.tool_velocity(q, qdot, r2_guess=r2)
        state.tool_velocity[:] = velocity.velocity
        state.tool_angular_velocity[:] = velocity.angular_velocity


# ------------------------------------------------------------------ the compiled step
# The plant's work arrays the kernels share (views bound as ServoPlant attributes, see
# ServoPlant._ARENA_ATTRIBUTES), then the constants of the current bank.
_PLANT_ARENA = (('r2', (3,)), ('r2dot', (3,)), ('J', (3, 3)), ('Jinv', (3, 3)),
                ('Mraw', (3, 3)), ('Craw', (3, 3)), ('Graw', (3,)), ('Mq', (3, 3)),
                ('Cq', (3, 3)), ('Gq', (3,)), ('Mtot', (3, 3)), ('Minv', (3, 3)),
                ('dM', (3, 3)), ('A', (3, 3)), ('IA', (3, 3)), ('hconst', (3,)),
                ('dist', (N_AXES,)), ('fc', (N_AXES,)), ('vdot', (N_AXES,)), ('Rd', (3,)),
                ('Dd', (3,)), ('b', (N_AXES,)), ('kf', (N_AXES,)), ('coulomb', (N_AXES,)),
                ('fv', (N_AXES,)), ('refl_damping', (N_AXES,)), ('refl_inertia', (N_AXES,)),
                ('axis_mass', (N_AXES,)), ('cmd', (4, N_AXES)), ('kpar', (_fastkin.PAR_SIZE,)),
                ('kg', (_fastkin.GEOMETRY_SIZE,)), ('kw', (_fastkin.WORK_SIZE,)),
                ('wdot', (3,)))
_PLANT_NAMES = tuple(name for name, _ in _PLANT_ARENA)
(_A_R2, _A_R2DOT, _A_J, _A_JINV, _A_MRAW, _A_CRAW, _A_GRAW, _A_MQ, _A_CQ, _A_GQ, _A_MTOT,
 _A_MINV, _A_DM, _A_A, _A_IA, _A_HCONST, _A_DIST, _A_FC, _A_VDOT, _A_RD, _A_DD, _A_B, _A_KF,
 _A_COULOMB, _A_FV, _A_REFL_DAMPING, _A_REFL_INERTIA, _A_AXIS_MASS, _A_CMD, _A_KPAR, _A_KG,
 _A_KW, _A_WDOT) = range(len(_PLANT_NAMES))


@kernel
def _a1(data, header, i):
    o = header[i, 0]
    return data[o:o + header[i, 1] * header[i, 2]]


@kernel
def _a2(data, header, i):
    o = header[i, 0]
    return data[o:o + header[i, 1] * header[i, 2]].reshape((header[i, 1], header[i, 2]))


_F64 = np.dtype(np.float64)
_SHAPE5 = (N_AXES,)


@kernel
def _command_k(position, compensation, v_ff, torque_ff, cmd, hold, kf, q, r, bank_v_ff,
               bank_i_ff, sat, sat_before):
    """The command into the drives' inputs (ServoPlant.step): r = position + compensation,
    v_ff, i_ff = torque_ff / (eta n K_T); while holding r = q and no feedforward. Returns
    False, changing nothing, when a value is not finite. Also notes the saturation counts."""
    n = q.shape[0]
    if not hold:
        for a in range(n):
            cmd[0, a] = position[a]
            cmd[1, a] = compensation[a]
            cmd[2, a] = v_ff[a]
            cmd[3, a] = torque_ff[a]
        for i in range(4):
            for a in range(n):
                if not math.isfinite(cmd[i, a]):
                    return False
        for a in range(n):
            r[a] = cmd[0, a] + cmd[1, a]
            bank_v_ff[a] = cmd[2, a]
            bank_i_ff[a] = cmd[3, a] / kf[a]
    else:
        for a in range(n):
            r[a] = q[a]
            bank_v_ff[a] = 0.0
            bank_i_ff[a] = 0.0
    for a in range(n):
        sat_before[a] = sat[a]
    return True


@kernel
def _load_map_k(pw, ph, scale, full, legs_v, Pcc, p0, Q):
    """ServoPlant._dynamics after M_q, C_q, G_q (unscaled, in Mraw, Craw, Graw): the mass
    scale, then the coupled load-force map F_ext = P x + p0 + Q f straight into the bank's
    arrays. full False (a period that reuses the dynamics): only r2dot = J^-1 Ldot, hconst
    and p0. Returns False when M_q + R is singular."""
    Mq = _a2(pw, ph, _A_MQ)
    Cq = _a2(pw, ph, _A_CQ)
    Gq = _a1(pw, ph, _A_GQ)
    hconst = _a1(pw, ph, _A_HCONST)
    dist = _a1(pw, ph, _A_DIST)
    IA = _a2(pw, ph, _A_IA)
    if full:
        Mraw = _a2(pw, ph, _A_MRAW)
        Craw = _a2(pw, ph, _A_CRAW)
        Graw = _a1(pw, ph, _A_GRAW)
        Mtot = _a2(pw, ph, _A_MTOT)
        Minv = _a2(pw, ph, _A_MINV)
        dM = _a2(pw, ph, _A_DM)
        A = _a2(pw, ph, _A_A)
        Rd = _a1(pw, ph, _A_RD)
        Dd = _a1(pw, ph, _A_DD)
        b = _a1(pw, ph, _A_B)
        kf = _a1(pw, ph, _A_KF)
        for i in range(3):
            for j in range(3):
                Mq[i, j] = Mraw[i, j] * scale
                Cq[i, j] = Craw[i, j] * scale
                Mtot[i, j] = Mq[i, j] + (Rd[i] if i == j else 0.0)
                dM[i, j] = Mq[i, j] - (Dd[i] if i == j else 0.0)
            Gq[i] = Graw[i] * scale
        if not _inv3_k(Mtot, Minv):
            return False
        for i in range(3):
            for j in range(3):
                A[i, j] = dM[i, 0] * Minv[0, j] + dM[i, 1] * Minv[1, j] + dM[i, 2] * Minv[2, j]
        for i in range(3):
            for j in range(3):
                IA[i, j] = (1.0 if i == j else 0.0) - A[i, j]
        # F_ext(legs) = (I - A) C v - A b v + A kf i + (I - A) hconst + (I - A) fc
        for i in range(3):
            for j in range(3):
                Pcc[i, j] = (IA[i, 0] * Cq[0, j] + IA[i, 1] * Cq[1, j] + IA[i, 2] * Cq[2, j]) \
                    - A[i, j] * b[j]
                Pcc[i, 3 + j] = A[i, j] * kf[j]
                Q[i, j] = IA[i, j]
    else:
        Jinv = _a2(pw, ph, _A_JINV)
        r2dot = _a1(pw, ph, _A_R2DOT)
        for i in range(3):
            r2dot[i] = Jinv[i, 0] * legs_v[0] + Jinv[i, 1] * legs_v[1] + Jinv[i, 2] * legs_v[2]
    for i in range(3):
        hconst[i] = Gq[i] + dist[i]
    for i in range(3):
        p0[i] = IA[i, 0] * hconst[0] + IA[i, 1] * hconst[1] + IA[i, 2] * hconst[2]
    for a in range(3, p0.shape[0]):
        p0[a] = dist[a]
    return True


@kernel
def _inv3_k(m, out):
    """servo_branch.inv3 on arrays (same floats); False when singular or not finite."""
    a, b, c = m[0, 0], m[0, 1], m[0, 2]
    d, e, f = m[1, 0], m[1, 1], m[1, 2]
    g, h, i = m[2, 0], m[2, 1], m[2, 2]
    A, B, C = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * A + b * B + c * C
    if det == 0.0 or not math.isfinite(det):
        return False
    r = 1.0 / det
    out[0, 0], out[0, 1], out[0, 2] = A * r, (c * h - b * i) * r, (b * f - c * e) * r
    out[1, 0], out[1, 1], out[1, 2] = B * r, (a * i - c * g) * r, (c * d - a * f) * r
    out[2, 0], out[2, 1], out[2, 2] = C * r, (b * g - a * h) * r, (a * e - b * d) * r
    return True


@kernel
def _output_k(pw, ph, xq, xv, xi, sat, sat_before, position, velocity, true_position,
              true_velocity, effort, current, saturated, platform_position,
              platform_velocity):
    """ServoPlant._output without the measurement options and the tool pose: the state
    at the end of the period from the bank's positions, velocities and currents."""
    n = N_AXES
    coulomb = _a1(pw, ph, _A_COULOMB)
    fv = _a1(pw, ph, _A_FV)
    fc = _a1(pw, ph, _A_FC)
    kf = _a1(pw, ph, _A_KF)
    b = _a1(pw, ph, _A_B)
    vdot = _a1(pw, ph, _A_VDOT)
    Cq = _a2(pw, ph, _A_CQ)
    hconst = _a1(pw, ph, _A_HCONST)
    Minv = _a2(pw, ph, _A_MINV)
    dist = _a1(pw, ph, _A_DIST)
    mass = _a1(pw, ph, _A_AXIS_MASS)
    rdamp = _a1(pw, ph, _A_REFL_DAMPING)
    rinert = _a1(pw, ph, _A_REFL_INERTIA)
    for a in range(n):
        q, v, cur = xq[a], xv[a], xi[a]
        fc[a] = math.tanh(v / fv[a]) * coulomb[a]
        vdot[a] = kf[a] * cur - b[a] * v
        true_position[a] = q
        true_velocity[a] = v
        current[a] = cur
        position[a] = q
        velocity[a] = v
        saturated[a] = sat[a] > sat_before[a]
    # effort now: axis accelerations from the coupled dynamics (terms of this period)
    v0, v1, v2 = xv[0], xv[1], xv[2]
    y0 = vdot[0] - ((Cq[0, 0] * v0 + Cq[0, 1] * v1 + Cq[0, 2] * v2) + hconst[0] + fc[0])
    y1 = vdot[1] - ((Cq[1, 0] * v0 + Cq[1, 1] * v1 + Cq[1, 2] * v2) + hconst[1] + fc[1])
    y2 = vdot[2] - ((Cq[2, 0] * v0 + Cq[2, 1] * v1 + Cq[2, 2] * v2) + hconst[2] + fc[2])
    for i in range(3):
        vdot[i] = Minv[i, 0] * y0 + Minv[i, 1] * y1 + Minv[i, 2] * y2
    for a in range(3, n):
        vdot[a] = (vdot[a] - (fc[a] + dist[a])) / mass[a]
    for a in range(n):
        effort[a] = (kf[a] * xi[a] - rdamp[a] * xv[a]) - rinert[a] * vdot[a]
    r2 = _a1(pw, ph, _A_R2)
    Jinv = _a2(pw, ph, _A_JINV)
    for i in range(3):
        platform_position[i] = r2[i]
        platform_velocity[i] = Jinv[i, 0] * v0 + Jinv[i, 1] * v1 + Jinv[i, 2] * v2


# ------------------------------------------------------------------ the fused period
# Return codes of _period_k: what stopped it, in the order of the period's work.
_P_OK = 0
_P_FORWARD = 1       # forward kinematics did not converge (after the bank period)
_P_JACOBIAN = 2      # J singular at the new r2 (after the bank period)
_P_COMMAND = 3       # a command value is not finite (nothing changed)
_P_LOAD_MAP = 4      # M_q + R singular (before the bank period)
_P_FOLD = 5          # I - P G1 singular in the bank's fold (nothing stepped)


def _source_stamp(*modules):
    """SHA-256 of the modules' source files (the kernels the fused period calls)."""
    import hashlib
    digest = hashlib.sha256()
    for module in modules:
        with open(module.__file__, 'rb') as f:
            digest.update(f.read())
    return digest.hexdigest()


def _make_period_kernel(stamp):
    """The fused period kernel. It calls kernels of other modules (servo_branch._bank_period,
    fast.dynamics_kernel, fast.forward_tool_kernel), which the rule of jit.py avoids because
    numba's cache only checks the time stamp of the caller's source file. Here the closure
    cell `stamp` (the hash of those modules' sources) is part of numba's cache key (it
    hashes a kernel's closure values), so an edit there compiles the fused kernel again."""

    @kernel
    def _period_k(pw, ph, kc, hc, kw, hw, ki, hi, position, compensation, v_ff, torque_ff,
                  sat_before, hold, full, steps, scale, dt, with_tool, any_mode,
                  s_position, s_velocity, s_true_position, s_true_velocity, s_effort,
                  s_current, s_saturated, s_platform_position, s_platform_velocity,
                  s_tool_position, s_tool_axis, s_tool_rotation, s_tool_velocity,
                  s_tool_angular_velocity):
        """ServoPlant._step_fast for dynamics_update 'period' in one call: _command_k, the
        dynamics (full) or the reuse of the last ones, _load_map_k, _bank_period,
        forward_tool_kernel and _output_k on the same arrays in the same order. Returns
        (status _P_*, any_mode, iterations, residual)."""
        if len(stamp) == 0:                  # never: uses the cell (the cache key)
            return _P_COMMAND, any_mode, 0, 0.0
        n = N_AXES
        ns = N_STATES * n
        o = hw[_W_XA, 0]
        xa = kw[o:o + hw[_W_XA, 1]]
        o = hw[_W_BUF, 0] + ns
        u = kw[o:o + hw[_W_BUF, 1] - ns]
        o = hi[_I_SAT, 0]
        sat = ki[o:o + n]
        q = xa[S_Q * n:(S_Q + 1) * n]
        v = xa[S_V * n:(S_V + 1) * n]
        cur = xa[S_I * n:(S_I + 1) * n]
        if position.shape[0] != n or compensation.shape[0] != n or v_ff.shape[0] != n or \
                torque_ff.shape[0] != n:
            return _P_COMMAND, any_mode, 0, 0.0
        if not _command_k(position, compensation, v_ff, torque_ff, _a2(pw, ph, _A_CMD), hold,
                          _a1(pw, ph, _A_KF), q, u[U_R * n:(U_R + 1) * n],
                          u[U_VFF * n:(U_VFF + 1) * n], u[U_IFF * n:(U_IFF + 1) * n], sat,
                          sat_before):
            return _P_COMMAND, any_mode, 0, 0.0
        par = _a1(pw, ph, _A_KPAR)
        r2 = _a1(pw, ph, _A_R2)
        r2dot = _a1(pw, ph, _A_R2DOT)
        Jinv = _a2(pw, ph, _A_JINV)
        if full:
            dynamics_kernel(par, r2, v, Jinv, r2dot, _a2(pw, ph, _A_MRAW),
                            _a2(pw, ph, _A_CRAW), _a1(pw, ph, _A_GRAW), _a1(pw, ph, _A_KW))
        o = hw[_W_PCC, 0]
        Pcc = kw[o:o + hw[_W_PCC, 1] * hw[_W_PCC, 2]].reshape((hw[_W_PCC, 1], hw[_W_PCC, 2]))
        o = hw[_W_P0, 0]
        p0 = kw[o:o + n]
        o = hw[_W_Q, 0]
        Q = kw[o:o + n * n].reshape((n, n))
        if not _load_map_k(pw, ph, scale, full, v, Pcc, p0, Q):
            return _P_LOAD_MAP, any_mode, 0, 0.0
        ok, any_mode = _bank_period(kc, hc, kw, hw, ki, hi, n, 1 if hold else 0,
                                    1 if full else 2, steps, any_mode)
        if not ok:
            return _P_FOLD, any_mode, 0, 0.0
        status, iterations, residual = forward_tool_kernel(
            par, q, v, r2, r2dot, dt, 1e-12, 30, 1e-7, with_tool, _a2(pw, ph, _A_J), Jinv,
            _a1(pw, ph, _A_KG), s_tool_position, s_tool_axis, s_tool_rotation,
            s_tool_velocity, _a1(pw, ph, _A_WDOT), s_tool_angular_velocity)
        if status != 0:
            return _P_FORWARD if status == 1 else _P_JACOBIAN, any_mode, iterations, residual
        _output_k(pw, ph, q, v, cur, sat, sat_before, s_position, s_velocity,
                  s_true_position, s_true_velocity, s_effort, s_current, s_saturated,
                  s_platform_position, s_platform_velocity)
        return _P_OK, any_mode, iterations, residual

    return _period_k


_period_k = _make_period_kernel(_source_stamp(_fastkin, _servo_branch))


class ServoPlant:
    """The five servo axes with the robot's dynamics as the legs' load. See the module doc.

    fast: None (default) runs the compiled step when numba is installed and the default
    kinematics is used, True forces the kernels (plain Python without numba: slow, for
    tests), False the numpy reference step."""

    def __init__(self, robot_model, options=None, kinematics=None, fast=None):
        self.robot = robot_model
        self.options = (options or PlantOptions()).validated()
        o = self.options
        self.T = o.control_period
        self.inner_steps = o.inner_steps
        self.h = self.T / self.inner_steps
        self.kin = kinematics if kinematics is not None else _Kinematics(robot_model)
        self.constants = tuple(servo_constants(p, p.axis) for p in robot_model.servo)
        if len(self.constants) != N_AXES:
            raise ValueError('the robot model must have %d servo axes' % N_AXES)
        seeds = np.random.SeedSequence(o.seed).spawn(3)
        self._rng_measure = np.random.default_rng(seeds[0])
        self._rng_disturb = np.random.default_rng(seeds[1])
        rng_mismatch = np.random.default_rng(seeds[2])
        # the true plant's parameters (nominal x mismatch)
        spread = o.mismatch_std
        self.mass_scale = o.mass_scale * (1.0 + spread * rng_mismatch.standard_normal()
                                          if spread else 1.0)
        self.friction_scale = o.friction_scale * (1.0 + spread * rng_mismatch.standard_normal(
            N_AXES) if spread else 1.0)
        c = self.constants
        self.coulomb = np.array([ci.coulomb_friction for ci in c]) * self.friction_scale
        self.viscous = np.array([ci.viscous_friction for ci in c]) * self.friction_scale
        self.force_constant = np.array([ci.force_constant for ci in c])   # drive's nominal
        self.reflected_inertia = np.array([ci.reflected_inertia for ci in c])
        self.head_inertia = np.array([ci.load_inertia for ci in c[N_LEGS:]]) * self.mass_scale
        self._check_friction_step()
        self._bank = None
        self._bank_key = None
        self.state = PlantState()
        # work arrays (those the compiled step shares live in one arena: _bind_views)
        self._arena = _Arena([(name, shape) for name, shape in _PLANT_ARENA], _PLANT_NAMES)
        self._bind_views()
        self._tmp5 = np.zeros(N_AXES)
        self._hv = np.zeros(N_LEGS)
        self._y = np.zeros(N_LEGS)
        self._Fext = np.zeros(N_AXES)
        self._noise = np.zeros(N_AXES)
        self._r2[...] = self.kin.home_r2
        self._cmd_ok = np.zeros((4, N_AXES), dtype=bool)
        self._Minv[...] = _EYE3
        self._J[...] = _EYE3
        self._Jinv[...] = _EYE3
        self._sat_before = np.zeros(N_AXES, dtype=np.int64)
        self._step_index = 0
        self._latched_brake = False
        self._random_measure = bool(np.any(o.position_noise_std > 0)
                                    or np.any(o.velocity_noise_std > 0))
        self._random_disturb = bool(np.any(o.disturbance_std > 0))
        self._sine = bool(np.any(o.disturbance_amplitude > 0))
        self._quantise = bool(np.any(o.encoder_resolution > 0))
        self._res = np.where(o.encoder_resolution > 0, o.encoder_resolution, 1.0)
        self._vres = self._res / self.T
        self._dist_varies = self._random_disturb or self._sine
        self.is_reset = False
        # the compiled step (module doc): its kernels are compiled (or loaded from numba's
        # cache) and run once here, never inside the 1 ms loop
        self.fast = (HAVE_JIT if fast is None else bool(fast)) and \
            isinstance(self.kin, _Kinematics)
        # the whole period in one kernel call (_period_k) where the options allow it: the
        # dynamics once per period and no disturbance drawn per period (the paper's runs)
        self._fused = self.fast and o.dynamics_update == 'period' and not self._dist_varies
        self._measured = self._quantise or self._random_measure
        self._interval = o.dynamics_interval
        self._tool_pose = o.tool_pose
        self._fastkin = None
        if self.fast:
            self._fastkin = _fastkin.FastKinematics(robot_model)
            self._dynamics_kernel = dynamics_kernel
            self._forward_kernel = forward_tool_kernel
            self._kpar[:] = self._fastkin.params
            self._zero_rows = (np.zeros(N_AXES),) * 4
            self._warm_up()

    _ARENA_ATTRIBUTES = (('_r2', 'r2'), ('_r2dot', 'r2dot'), ('_J', 'J'), ('_Jinv', 'Jinv'),
                         ('_Mq', 'Mq'), ('_Cq', 'Cq'), ('_Gq', 'Gq'), ('_Mtot', 'Mtot'),
                         ('_Minv', 'Minv'), ('_dM', 'dM'), ('_Acoup', 'A'), ('_IA', 'IA'),
                         ('_hconst', 'hconst'), ('_dist', 'dist'), ('_fc', 'fc'),
                         ('_Mraw', 'Mraw'), ('_Craw', 'Craw'), ('_Graw', 'Graw'),
                         ('_cmd', 'cmd'), ('_kpar', 'kpar'), ('_kg', 'kg'), ('_kw', 'kw'),
                         ('_wdot', 'wdot'))

    def _bind_views(self):
        for attribute, name in self._ARENA_ATTRIBUTES:
            setattr(self, attribute, self._arena.views[name])
        self._pw, self._ph = self._arena.data, self._arena.header
        bank = self.__dict__.get('_bank')
        self._bank_arenas = None if bank is None else (
            bank._consts.data, bank._consts.header, bank._work.data, bank._work.header,
            bank._ints.data, bank._ints.header)

    def __getstate__(self):
        """Pickle/deepcopy: the arena carries the values; the views are bound again."""
        state = self.__dict__.copy()
        for attribute, _ in self._ARENA_ATTRIBUTES:
            state.pop(attribute, None)
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._bind_views()
        if self.__dict__.get('_fused') and getattr(_period_k, '_can_compile', False):
            self._warm_up()         # a fresh process: close the fused kernel (_warm_up)

    def _warm_up(self):
        """Run every kernel of the compiled step once on a scratch copy of the plant; then
        close the fused kernel to other argument types (_step_fused converts those)."""
        import copy
        scratch = type(self).__new__(type(self))
        scratch.__dict__.update(copy.deepcopy(self.__getstate__()))
        scratch._bind_views()
        scratch.state = PlantState()
        legs = self.robot.limits.leg_length.mean(axis=1)
        q0 = np.concatenate([legs, [0.5 * (lo + hi) for lo, hi in
                                    (self.robot.limits.head_psi, self.robot.limits.head_phi)]])
        scratch.reset(q0)
        zero = np.zeros(N_AXES)
        scratch.step(PlantCommand(q0.copy(), zero, zero, zero, mode=MODE_RUN))
        if self._fused and HAVE_JIT:
            # compiled (or loaded from the cache) for the arrays of the loop: another
            # argument type now raises TypeError instead of compiling inside the loop
            _period_k.disable_compile()
        command = PlantCommand(position_reference=q0, mode=MODE_RUN)
        scratch.step(command)
        scratch.step(command, out=PlantState())
        if self._fused:             # the separate kernels too (the other options' path)
            scratch._step_fast(command, None)
            scratch._step_fast(command, PlantState())

    # ------------------------------------------------------------------ setup
    def _check_friction_step(self):
        """The Coulomb friction is explicit (Heun): its slope F_c / v_s at v = 0 over the
        lightest inertia an axis can see (legs: the reflected rotor alone, M_q being positive
        semi-definite; heads: rotor + load) must keep h * lambda inside Heun's real stability
        interval (< 2)."""
        c = self.constants
        lightest = np.array([ci.reflected_inertia for ci in c])
        lightest[N_LEGS:] += self.head_inertia
        stiffness = self.coulomb / self.options.friction_velocity / lightest * self.h
        if np.any(stiffness >= 2.0):
            a = int(np.argmax(stiffness))
            raise ValueError(
                'the Coulomb friction of %s (%g over v_s = %g) is too steep for the inner step '
                'h = %g s (h F_c / (v_s m) = %.2f >= 2): use more inner_steps or a larger '
                'friction_velocity' % (c[a].axis, self.coulomb[a],
                                       self.options.friction_velocity[a], self.h, stiffness[a]))

    def _build_bank(self, leg_masses):
        """Discretise the five axes (once per reset; reused when the masses are unchanged)."""
        load_mass = np.concatenate([leg_masses, self.head_inertia])
        key = tuple(np.round(load_mass, 9))
        if self._bank is None or key != self._bank_key:
            self._bank = ServoBank(self.constants, load_mass, self.viscous, self.h,
                                   coupled=range(N_LEGS))
            self._bank_key = key
        bank = self._bank
        self._bind_views()                           # the kernel's arguments of this bank
        bank.set_friction(self.coulomb, self.options.friction_velocity)
        self._D = bank.load_mass[:N_LEGS].copy()
        self._Ddiag = np.diag(self._D)
        self._Rdiag = np.diag(self.reflected_inertia[:N_LEGS])
        self._Mtot = np.zeros((3, 3))
        self._dM = np.zeros((3, 3))
        self._b = bank.axis_damping.copy()
        self._kf = bank.force_constant
        self._P = np.zeros((N_LEGS, 2 * N_LEGS))     # leg forces per (v_legs, i_legs)
        self._p0 = np.zeros(N_AXES)
        self._Q = np.eye(N_AXES)
        v = self._arena.views                        # the compiled step's constants
        v['Rd'][:] = self.reflected_inertia[:N_LEGS]
        v['Dd'][:] = self._D
        v['b'][:] = self._b
        v['kf'][:] = self._kf
        v['coulomb'][:] = self.coulomb
        v['fv'][:] = self.options.friction_velocity
        v['refl_damping'][:] = bank.reflected_damping
        v['refl_inertia'][:] = self.reflected_inertia
        v['axis_mass'][:] = bank.axis_mass

    def reset(self, q0, qdot0=None):
        """Start at q0 (5,) with velocity qdot0 (default: at rest), every drive in its steady
        state against the load there (gravity at rest). Resets time, step index, brake and
        the random streams (a reset plant repeats itself)."""
        q0 = np.array(np.broadcast_to(np.asarray(q0, float), (N_AXES,)))
        qdot0 = np.zeros(N_AXES) if qdot0 is None else np.array(
            np.broadcast_to(np.asarray(qdot0, float), (N_AXES,)))
        if not (np.all(np.isfinite(q0)) and np.all(np.isfinite(qdot0))):
            raise ValueError('reset: q0 and qdot0 must be finite')
        seeds = np.random.SeedSequence(self.options.seed).spawn(3)
        self._rng_measure = np.random.default_rng(seeds[0])
        self._rng_disturb = np.random.default_rng(seeds[1])
        self._r2[...] = self.kin.forward(q0[:N_LEGS], None)
        self._set_jacobian()
        np.dot(self._Jinv, qdot0[:N_LEGS], out=self._r2dot)
        Mq, _, _ = self.kin.leg_space_terms(self._r2, self._r2dot)
        self._build_bank(np.diag(Mq) * self.mass_scale)
        self._step_index = 0
        self._latched_brake = False
        self._bank.brake = False
        self._prepared_brake = False
        self._hold_changed = True
        self._draw_disturbance(0)
        self._dynamics(qdot0[:N_LEGS])
        load = np.zeros(N_AXES)
        self._coulomb(qdot0, self._fc)
        load[:N_LEGS] = self._Cq @ qdot0[:N_LEGS] + self._Gq + self._fc[:N_LEGS] + \
            self._dist[:N_LEGS]
        load[N_LEGS:] = self._fc[N_LEGS:] + self._dist[N_LEGS:]
        self._bank.reset_at_rest(q0, load, qdot0)
        # Bumpless start (P16): the drives are enabled with the first command, so their
        # integrators start from the equilibrium that includes its torque feedforward.
        self._rest = (q0.copy(), load.copy(), qdot0.copy())
        self._awaiting_first_command = True
        self._sat_before[:] = 0
        self.is_reset = True
        self.state = PlantState()
        self._output(self.state)
        return self.state.copy()

    # ------------------------------------------------------------------ pieces
    def _coulomb(self, v, out):
        """Regularised Coulomb friction F_c tanh(v / v_s) of every axis (into out)."""
        np.divide(v, self.options.friction_velocity, out=out)
        np.tanh(out, out=out)
        out *= self.coulomb
        return out

    def _set_jacobian(self):
        """J at the current r2 (eq. 18) and its inverse."""
        self._J[...] = self.kin.jacobian(self._r2)
        inv3(self._J, self._Jinv)

    def _dynamics(self, legs_dot):
        """M_q, C_q, G_q (x mass scale) at (r2, J) and the coupled load-force map."""
        np.dot(self._Jinv, legs_dot, out=self._r2dot)
        Mq, Cq, Gq = self.kin.leg_space_terms(self._r2, self._r2dot)
        s = self.mass_scale
        np.multiply(Mq, s, out=self._Mq)
        np.multiply(Cq, s, out=self._Cq)
        np.multiply(Gq, s, out=self._Gq)
        np.add(self._Mq, self._Rdiag, out=self._Mtot)
        inv3(self._Mtot, self._Minv)
        np.subtract(self._Mq, self._Ddiag, out=self._dM)
        A = np.dot(self._dM, self._Minv, out=self._Acoup)
        np.add(self._Gq, self._dist[:N_LEGS], out=self._hconst)
        # F_ext(legs) = h + A (kf i - b v - h), h = C v + hconst + fc
        #             = (I - A) C v - A b v + A kf i + (I - A) hconst + (I - A) fc
        IA = np.subtract(_EYE3, A, out=self._IA)
        P = self._P
        P[:, :N_LEGS] = IA @ self._Cq - A * self._b[:N_LEGS]
        P[:, N_LEGS:] = A * self._kf[:N_LEGS]
        self._p0[:N_LEGS] = IA @ self._hconst
        self._p0[N_LEGS:] = self._dist[N_LEGS:]
        self._Q[:N_LEGS, :N_LEGS] = IA
        self._bank.prepare_coupled(P, self._p0, self._Q)

    def _draw_disturbance(self, k):
        o = self.options
        d = self._dist
        d[:] = o.disturbance_force
        if self._random_disturb:
            self._rng_disturb.standard_normal(out=self._tmp5)
            self._tmp5 *= o.disturbance_std
            d += self._tmp5
        if self._sine:
            t = (k + 0.5) * self.T
            d += o.disturbance_amplitude * np.sin(2.0 * math.pi * o.disturbance_frequency * t)

    # ------------------------------------------------------------------ API
    def brake(self):
        """Latch the brake: every drive in speed control to zero under its current limit
        (position loop open, feedforwards off) until reset() or release_brake()."""
        self._latched_brake = True

    def release_brake(self):
        self._latched_brake = False

    @property
    def braking(self):
        return self._latched_brake

    @property
    def step_index(self):
        return self._step_index

    @property
    def time(self):
        return self._step_index * self.T

    _FIELDS = ('position_reference', 'compensation', 'velocity_feedforward',
               'torque_feedforward')

    def _load_command(self, command):
        """The command's four vectors as rows of a (4, 5) work array (None -> 0); raises
        CommandError for a missing reference, a wrong size, NaN/Inf or an unknown mode."""
        cmd = self._cmd
        for row, name in enumerate(self._FIELDS):
            value = getattr(command, name)
            if value is None:
                if row == 0:
                    raise CommandError('position_reference is missing')
                cmd[row] = 0.0
                continue
            try:
                cmd[row] = value
            except (ValueError, TypeError):
                raise CommandError('%s must have %d values, got %r'
                                   % (name, N_AXES, value)) from None
            if np.shape(value) != (N_AXES,):
                raise CommandError('%s must have %d values, got shape %s'
                                   % (name, N_AXES, np.shape(value)))
        np.isfinite(cmd, out=self._cmd_ok)
        if not self._cmd_ok.all():
            row = int(np.argmin(self._cmd_ok.all(axis=1)))
            raise CommandError('%s has a non-finite value: %s'
                               % (self._FIELDS[row], cmd[row].tolist()))
        if command.mode not in (MODE_RUN, MODE_HOLD):
            raise CommandError('unknown mode %r' % (command.mode,))
        return cmd

    def check_command(self, command):
        """Raise CommandError unless the command has 5 finite values in each field."""
        self._load_command(command)

    def step(self, command=None, out=None):
        """Apply `command` over [kT, (k+1)T) and return the state at (k+1)T.

        command None (or mode HOLD, or a latched brake) brakes for this period. `out`: a
        PlantState to fill in place (no allocation); otherwise a new one is returned.
        Raises CommandError (and changes nothing) for a bad command.
        """
        if not self.is_reset:
            raise RuntimeError('ServoPlant.step before reset()')
        if self._awaiting_first_command and command is not None and \
                command.mode == MODE_RUN and not self._latched_brake:
            cmd = self._load_command(command)
            q0, load, qdot0 = self._rest
            self._bank.reset_at_rest(q0, load, qdot0, cmd[3] / self._kf)
            self._awaiting_first_command = False
        if self._fused:
            return self._step_fused(command, out)
        if self.fast:
            return self._step_fast(command, out)
        bank = self._bank
        hold = self._latched_brake or command is None or command.mode == MODE_HOLD
        if not hold:
            cmd = self._load_command(command)
            bank.brake = False
            np.add(cmd[0], cmd[1], out=bank.r)
            bank.v_ff[:] = cmd[2]
            np.divide(cmd[3], self._kf, out=bank.i_ff)
        else:
            bank.brake = True
            bank.r[:] = bank.q
            bank.v_ff[:] = 0.0
            bank.i_ff[:] = 0.0
        k = self._step_index
        if k > 0:
            self._draw_disturbance(k)
        self._sat_before[:] = bank.saturation_count
        legs_v = bank.v[:N_LEGS]
        if self.options.dynamics_update == 'inner':
            for _ in range(self.inner_steps):
                self._dynamics(legs_v)
                bank.step_coupled()
                bank.finish_coupled()
                self._r2[...] = self.kin.forward(bank.q[:N_LEGS], self._r2)
                self._set_jacobian()
        else:
            if (k % self.options.dynamics_interval == 0 or bank.brake != self._prepared_brake
                    or self._hold_changed):
                self._dynamics(legs_v)
            else:
                np.dot(self._Jinv, legs_v, out=self._r2dot)
                np.add(self._Gq, self._dist[:N_LEGS], out=self._hconst)
                np.dot(self._IA, self._hconst, out=self._p0[:N_LEGS])
                self._p0[N_LEGS:] = self._dist[N_LEGS:]
                bank.prepare_inputs(self._p0)
            self._prepared_brake = bank.brake
            self._hold_changed = False
            for _ in range(self.inner_steps):
                bank.step_coupled()
            bank.finish_coupled()
            # warm start: r2 + r2dot T (first order), then Newton
            guess = self._r2 + self.T * self._r2dot
            self._r2[...] = self.kin.forward(bank.q[:N_LEGS], guess)
            self._set_jacobian()
        self._step_index = k + 1
        target = out if out is not None else PlantState()
        self._output(target)
        self.state = target
        return target

    def _step_fused(self, command, out):
        """_step_fast for dynamics_update 'period' without per-period disturbance draws, in
        one kernel call (_period_k): same kernels, arrays, order and errors."""
        bank = self._bank
        hold = self._latched_brake or command is None or command.mode == MODE_HOLD
        if hold:
            rows = self._zero_rows
        else:
            if command.mode != MODE_RUN:
                self._load_command(command)                 # raises CommandError
            rows = (command.position_reference, command.compensation,
                    command.velocity_feedforward, command.torque_feedforward) if HAVE_JIT \
                else self._load_command(command)            # plain Python: converted
        k = self._step_index
        full = k % self._interval == 0 or hold != self._prepared_brake or self._hold_changed
        if bank._pending:
            raise RuntimeError('finish_coupled() must end the previous period first')
        if not full:
            if hold != bank._prepared_brake:
                raise RuntimeError('prepare_coupled must follow a change of the brake state')
            if bank._fresh == 'python':
                bank._to_kernel()
        s = out if out is not None else _new_state()
        for attempt in (0, 1):
            try:
                status, any_mode, iterations, residual = _period_k(
                    self._pw, self._ph, *self._bank_arenas, rows[0], rows[1], rows[2],
                    rows[3], self._sat_before, hold, full, self.inner_steps, self.mass_scale,
                    self.T, self._tool_pose, bank._any_mode, s.position, s.velocity,
                    s.true_position, s.true_velocity, s.effort, s.current, s.saturated,
                    s.platform_position, s.platform_velocity, s.tool_position, s.tool_axis,
                    s.tool_rotation, s.tool_velocity, s.tool_angular_velocity)
                break
            except TypeError:
                # a row that is not the compiled array type (float64, C order, writable;
                # _warm_up closed the kernel to new types): nothing ran, convert and retry
                if attempt or hold:
                    raise
                rows = self._load_command(command)          # converts, or raises
        if status:
            self._period_failed(status, command, hold, full, any_mode, iterations, residual)
        bank.brake = hold
        self._bank_period_ran(hold, full, any_mode)
        return self._end_period(s, hold)

    def _end_period(self, s, hold):
        """The plant is one period on: its step index, and state s's index, time (s) and
        brake flag; then the measurement options. Returns s, the plant's state now."""
        self._step_index = k = self._step_index + 1
        s.step_index = k
        s.time = k * self.T
        s.braking = hold
        if self._measured:
            self._measure(s)
        self.state = s
        return s

    def _bank_period_ran(self, hold, full, any_mode):
        """run_period's bookkeeping after _period_k's bank period (full: prepared anew)."""
        bank = self._bank
        if full:
            bank._prepared_brake = 1 if hold else 0
        bank._fresh = 'kernel'
        bank._any_mode = any_mode
        self._prepared_brake = hold
        self._hold_changed = False

    def _period_failed(self, status, command, hold, full, any_mode, iterations, residual):
        """Raise the error of a failed _period_k, leaving the plant as _step_fast does."""
        if status == _P_COMMAND:
            self._load_command(command)                     # raises CommandError
            raise CommandError('the command has a non-finite value')
        bank = self._bank
        bank.brake = hold
        if status in (_P_LOAD_MAP, _P_FOLD):
            raise np.linalg.LinAlgError('singular 3x3 matrix')
        # the bank period ran, then the forward kinematics failed
        self._bank_period_ran(hold, full, any_mode)
        if status == _P_FORWARD:
            raise ForwardKinematicsError(iterations, residual, bank.q[:N_LEGS])
        raise np.linalg.LinAlgError('singular 3x3 matrix')

    def _step_fast(self, command, out):
        """step() on the compiled kernels: same sequence and formulas as the numpy path."""
        bank = self._bank
        hold = self._latched_brake or command is None or command.mode == MODE_HOLD
        if hold:
            rows = self._zero_rows
        else:
            rows = (command.position_reference, command.compensation,
                    command.velocity_feedforward, command.torque_feedforward)
            for a in rows:      # the array type the kernel was compiled for, else a copy
                if type(a) is not np.ndarray or a.dtype is not _F64 or a.shape != _SHAPE5 \
                        or not a.flags.carray:
                    rows = self._load_command(command)      # converts, or raises
                    break
            if command.mode != MODE_RUN:
                self._load_command(command)                 # raises CommandError
        if not _command_k(rows[0], rows[1], rows[2], rows[3], self._cmd, hold, self._kf,
                          bank.q, bank.r, bank.v_ff, bank.i_ff, bank.saturation_count,
                          self._sat_before):
            self._load_command(command)                     # raises CommandError
        bank.brake = hold
        k = self._step_index
        if k > 0 and self._dist_varies:
            self._draw_disturbance(k)
        arena = self._arena
        pw, ph = arena.data, arena.header
        target = out if out is not None else _new_state()
        o = self.options
        if o.dynamics_update == 'inner':
            for j in range(self.inner_steps):
                self._fast_dynamics(pw, ph, True)
                bank.run_period(1, 1)
                self._fast_forward(0.0, o.tool_pose and j == self.inner_steps - 1, target)
        else:
            if k % o.dynamics_interval == 0 or hold != self._prepared_brake or \
                    self._hold_changed:
                self._fast_dynamics(pw, ph, True)
                bank.run_period(self.inner_steps, 1)
            else:
                self._fast_dynamics(pw, ph, False)
                bank.run_period(self.inner_steps, 2)
            self._prepared_brake = hold
            self._hold_changed = False
            # warm start: r2 + r2dot T (first order), then Newton
            self._fast_forward(self.T, o.tool_pose, target)
        _output_k(pw, ph, bank.q, bank.v, bank.i, bank.saturation_count, self._sat_before,
                  target.position, target.velocity, target.true_position,
                  target.true_velocity, target.effort, target.current, target.saturated,
                  target.platform_position, target.platform_velocity)
        return self._end_period(target, hold)

    def _fast_dynamics(self, pw, ph, full):
        bank = self._bank
        if full:
            self._dynamics_kernel(self._kpar, self._r2, bank.v, self._Jinv, self._r2dot,
                                  self._Mraw, self._Craw, self._Graw, self._kw)
        if not _load_map_k(pw, ph, self.mass_scale, full, bank.v, bank._Pcc, bank._p0,
                           bank._Q):
            raise np.linalg.LinAlgError('singular 3x3 matrix')

    def _fast_forward(self, dt, with_tool, s):
        bank = self._bank
        status, iterations, residual = self._forward_kernel(
            self._kpar, bank.q, bank.v, self._r2, self._r2dot, dt, 1e-12, 30, 1e-7, with_tool,
            self._J, self._Jinv, self._kg, s.tool_position, s.tool_axis, s.tool_rotation,
            s.tool_velocity, self._wdot, s.tool_angular_velocity)
        if status == 1:
            raise ForwardKinematicsError(iterations, residual, bank.q[:N_LEGS])
        if status == 2:
            raise np.linalg.LinAlgError('singular 3x3 matrix')

    def _measure(self, s):
        """The measurement options: encoder quantisation and noise on position/velocity."""
        bank = self._bank
        o = self.options
        if self._quantise:
            res = self._res
            quantised = o.encoder_resolution > 0
            s.position[:] = np.where(quantised, np.rint(bank.q / res) * res, bank.q)
            s.velocity[:] = np.where(quantised, np.rint(bank.v / self._vres) * self._vres,
                                     bank.v)
        if self._random_measure:
            self._rng_measure.standard_normal(out=self._noise)
            self._noise *= o.position_noise_std
            s.position += self._noise
            self._rng_measure.standard_normal(out=self._noise)
            self._noise *= o.velocity_noise_std
            s.velocity += self._noise

    def _output(self, s):
        """Fill PlantState s from the bank at the current time (r2 and J are current)."""
        bank = self._bank
        o = self.options
        s.step_index = self._step_index
        s.time = self._step_index * self.T
        s.true_position[:] = bank.q
        s.true_velocity[:] = bank.v
        s.current[:] = bank.i
        s.braking = bool(bank.brake)
        np.greater(bank.saturation_count, self._sat_before, out=s.saturated)
        # effort now: axis accelerations from the coupled dynamics (terms of this period)
        fc = self._coulomb(bank.v, self._fc)
        vl = bank.v[:N_LEGS]
        hv = self._hv
        np.dot(self._Cq, vl, out=hv)
        hv += self._hconst
        hv += fc[:N_LEGS]
        vdot = self._tmp5
        np.multiply(self._kf, bank.i, out=vdot)
        vdot -= self._b * bank.v
        y = vdot[:N_LEGS] - hv
        np.dot(self._Minv, y, out=vdot[:N_LEGS])
        vdot[N_LEGS:] -= fc[N_LEGS:] + self._dist[N_LEGS:]
        vdot[N_LEGS:] /= bank.axis_mass[N_LEGS:]
        eff = s.effort
        np.multiply(self._kf, bank.i, out=eff)
        eff -= bank.reflected_damping * bank.v
        eff -= self.reflected_inertia * vdot
        s.platform_position[:] = self._r2
        np.dot(self._Jinv, vl, out=s.platform_velocity)
        # measurement
        if self._quantise:
            res = self._res
            quantised = o.encoder_resolution > 0
            s.position[:] = np.where(quantised, np.rint(bank.q / res) * res, bank.q)
            s.velocity[:] = np.where(quantised, np.rint(bank.v / self._vres) * self._vres,
                                     bank.v)
        else:
            s.position[:] = bank.q
            s.velocity[:] = bank.v
        if self._random_measure:
            self._rng_measure.standard_normal(out=self._noise)
            self._noise *= o.position_noise_std
            s.position += self._noise
            self._rng_measure.standard_normal(out=self._noise)
            self._noise *= o.velocity_noise_std
            s.velocity += self._noise
        if self.options.tool_pose:
            self.kin.tool(bank.q, bank.v, self._r2, s)

    # ------------------------------------------------------------------ conveniences
    def brake_to_rest(self, max_time=2.0, velocity_tolerance=1e-6):
        """Latch the brake and step until every axis is at rest (or max_time); returns the
        list of states."""
        self.brake()
        states = []
        steps = int(math.ceil(max_time / self.T))
        for _ in range(steps):
            states.append(self.step(None))
            if np.all(np.abs(self._bank.v) < velocity_tolerance):
                break
        return states

    def axis_constants(self):
        return self.constants

    def bank(self):
        return self._bank
