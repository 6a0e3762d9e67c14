"""The contour controller of Fig. 7: per-axis references, cross-coupling contour
compensation (eqs. 37-44) and speed + dynamic feedforward, one step per control period.

Strategies (controller_gains.yaml): `pid` (the three-loop servos alone), `ccc` (plus the
cross-coupling compensation), `ff_ccc` (plus K_sv speed feedforward and the torque
feedforward of the inverse dynamics). Axis order AXIS_NAMES: legs l1..l3 (m), heads psi,
phi (rad). Frames: contour errors in the Frenet frame (t, n, b) of the reference and in
the world frame O-XYZ.

Everything that depends on the reference only (Frenet frames, error Jacobians, the
inverse dynamics) is computed once, vectorised over the reference samples; `step` then
only interpolates and does a handful of 3x3 products. It runs as one compiled kernel
(_step_kernel, numba; ~3 us) when numba is installed, else on the numpy/float reference
path (`step_reference`, ~30 us): the same formulas as QuinticReference, LinearReference,
osculating_circle_1 / tangential_1 and CrossCouplingController.update, whose state it
updates in place (tests/unit/test_fast_paths.py compares both paths).
"""

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
from numpy.typing import ArrayLike

from ompr_kinematics.core.jit import HAVE_JIT, kernel
from ompr_kinematics.core.robot import OmprRobot

from .contour_error import osculating_circle_1, tangential_1
from .reference_interpolation import LinearReference, QuinticReference
from .strategies.base import (Command, Measurement, ReferenceSample, StrategyContext,
                              StrategyError, StrategyFault)
from .strategies.paper import PaperStrategy
from .strategies.registry import strategy_class
from .trajectories.passes import pass_windows

_HEAD_STEP = 1e-6   # rad, central-difference step of the heads' tool Jacobian


@dataclass
class ControlOutput:
    """One control step's command (5 axes each) and contour error sample."""

    step_index: int
    position_reference: np.ndarray     # m / rad, q_ref
    compensation: np.ndarray           # m / rad, u_q of eq. (43) (zero for the heads)
    velocity_feedforward: np.ndarray   # m/s / rad/s
    torque_feedforward: np.ndarray     # N / N*m, equivalent force at the leg (see below)
    error_frenet: np.ndarray           # m, eps in (t, n, b)
    error_world: np.ndarray            # m, R_F eps
    tracking_error_world: np.ndarray   # m, tool deviation actual - reference (eq. 37)
    leg_tracking_error: np.ndarray     # m, E_q = l_ref - l_actual
    compensation_world: np.ndarray     # m, eps_r of eq. (42)
    curvature_radius: float            # m

    @property
    def magnitude(self):
        return float(np.linalg.norm(self.error_frenet))


def actuator_equivalent_force(servo, leg_velocity, leg_acceleration, friction_velocity):
    """Force at the leg (N) the drive must produce besides the robot's own dynamics.

    Motor: J th'' = K_T i - B_1 th' - lead/(2 pi eta) F. With th = 2 pi L / lead the current
    is i = lead/(2 pi eta K_T) * F_eq, F_eq = F + eta (2 pi / lead)^2 (J L'' + B_1 L'), and
    F contains the leg's viscous and (smoothed) Coulomb friction.
    """
    k = 2.0 * np.pi / servo.screw_lead
    rotor = servo.efficiency * k * k * (servo.J * leg_acceleration + servo.B_1 * leg_velocity)
    friction = servo.viscous_friction * leg_velocity + \
        servo.coulomb_friction * np.tanh(leg_velocity / friction_velocity)
    return rotor + friction


# Layout of the compiled step's constant vector (cf) and flags (ci).
_CF_QT0, _CF_QH, _CF_LT0, _CF_LH, _CF_TF, _CF_PERIOD = range(6)
_CF_START = 6            # start position (5)
_CF_END = 11             # end position (5)
_CF_VGAIN = 16           # speed feedforward gains (5)
_CF_KP, _CF_KI, _CF_KD, _CF_LIMIT = 21, 24, 27, 30     # G_c gains (3 each)
_CF_SIZE = 33
_CI_QSEG, _CI_LSEG, _CI_OSCULATING, _CI_HEADS, _CI_CC = range(5)
# output buffer: q_ref, compensation, v_ff, torque_ff (5 each), eps, eps_world,
# deviation, E_q, eps_r (3 each)
_OUT_SIZE = 35
# that buffer by ControlOutput field: (name, start, stop) (ContourController.step_into)
OUTPUT_IMAGE = (('position_reference', 0, 5), ('compensation', 5, 10),
                ('velocity_feedforward', 10, 15), ('torque_feedforward', 15, 20),
                ('error_frenet', 20, 23), ('error_world', 23, 26),
                ('tracking_error_world', 26, 29), ('leg_tracking_error', 29, 32),
                ('compensation_world', 32, 35))


@kernel
def _sign(x):
    """np.sign for a float (nan stays nan)."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return x * 0.0 if x == x else x


@kernel
def _step_kernel(t, q, coefficients, values, cf, ci, integral, derivative, previous, output,
                 first, out):
    """ContourController.step_reference on floats: the quintic joint reference, the
    linearly interpolated reference quantities (layout of _precompute), eq. (37), the
    contour error (eq. 39 or the tangent), G_c (CrossCouplingController.update, its state
    arrays updated in place) and eqs. (42)-(43). Writes `out` (layout _OUT_SIZE) and
    returns rho."""
    # QuinticReference.evaluate
    x = (t - cf[_CF_QT0]) / cf[_CF_QH]
    segments = ci[_CI_QSEG]
    if x < 0.0 or x > segments:
        base = _CF_START if x < 0.0 else _CF_END
        for a in range(5):
            out[a] = cf[base + a]
            out[10 + a] = 0.0                           # v_ff = gain * 0
    else:
        i = min(int(x), segments - 1)
        s = x - i
        s2 = s * s
        p0, p1, p2, p3, p4, p5 = 1.0, s, s2, s2 * s, s2 * s2, s2 * s2 * s
        C = coefficients[i]
        for a in range(5):
            out[a] = (p0 * C[0, a] + p1 * C[1, a] + p2 * C[2, a] + p3 * C[3, a]
                      + p4 * C[4, a] + p5 * C[5, a])
            v = (p0 * C[0, 5 + a] + p1 * C[1, 5 + a] + p2 * C[2, 5 + a] + p3 * C[3, 5 + a]
                 + p4 * C[4, 5 + a] + p5 * C[5, 5 + a])
            out[10 + a] = cf[_CF_VGAIN + a] * v
    # LinearReference.evaluate, one row: frenet (9), curvature, J_e (9), J_e^-1 (9),
    # J_heads (6), force (3)
    x = (t - cf[_CF_LT0]) / cf[_CF_LH]
    last = ci[_CI_LSEG]
    if x <= 0.0:
        i, s, clamp = 0, 0.0, True
    elif x >= last:
        i, s, clamp = last, 0.0, True
    else:
        i = int(x)
        s = x - i
        clamp = False
    row0 = values[i]
    row1 = values[i + 1] if not clamp else values[i]

    def value(k):
        a = row0[k]
        return a if clamp else a + s * (row1[k] - a)
    F = (value(0), value(1), value(2), value(3), value(4), value(5), value(6), value(7),
         value(8))
    curvature = value(9)
    rho = 1.0 / curvature if curvature > 0.0 else math.inf
    # eq. (37): E_q, the tool deviation A - D (world) by J_e^-1, plus the heads
    e0, e1, e2 = out[0] - q[0], out[1] - q[1], out[2] - q[2]
    out[29], out[30], out[31] = e0, e1, e2
    for r in range(3):
        out[26 + r] = -(value(19 + 3 * r) * e0 + value(20 + 3 * r) * e1
                        + value(21 + 3 * r) * e2)
    if ci[_CI_HEADS]:
        h0, h1 = q[3] - out[3], q[4] - out[4]
        for r in range(3):
            out[26 + r] = out[26 + r] + (value(28 + 2 * r) * h0 + value(29 + 2 * r) * h1)
    ex, ey, ez = out[26], out[27], out[28]
    tx, ty, tz = F[0], F[3], F[6]                       # R_F columns t, n, b
    nx, ny, nz = F[1], F[4], F[7]
    bx, by, bz = F[2], F[5], F[8]
    if ci[_CI_OSCULATING]:                              # osculating_circle_1
        et = ex * tx + ey * ty + ez * tz
        en = ex * nx + ey * ny + ez * nz
        eb = ex * bx + ey * by + ez * bz
        kappa = 1.0 / rho if rho != math.inf else 0.0
        ke = kappa * en - 1.0
        dd = math.sqrt(kappa * kappa * et * et + ke * ke)
        if dd == 0.0:
            ft, fn, fb = -et, -en, -eb
        else:
            qq = (2.0 * en - kappa * (et * et + en * en)) / ((1.0 + dd) * dd)
            h = kappa * qq
            ft, fn, fb = h * et, h * en - qq, -eb
    else:                                               # tangential_1
        en = ex * nx + ey * ny + ez * nz
        eb = ex * bx + ey * by + ez * bz
        ft, fn, fb = 0.0, -en, -eb
    out[20], out[21], out[22] = ft, fn, fb
    out[23] = ft * tx + fn * nx + fb * bx
    out[24] = ft * ty + fn * ny + fb * by
    out[25] = ft * tz + fn * nz + fb * bz
    for a in range(5):
        out[5 + a] = 0.0
        out[15 + a] = 0.0
    out[32], out[33], out[34] = 0.0, 0.0, 0.0
    if ci[_CI_CC]:                                      # CrossCouplingController.update
        tf, period = cf[_CF_TF], cf[_CF_PERIOD]
        for j in range(3):
            err = out[20 + j]
            if first:
                previous[j] = err
            kp, ki, kd, limit = cf[_CF_KP + j], cf[_CF_KI + j], cf[_CF_KD + j], \
                cf[_CF_LIMIT + j]
            derivative[j] = (tf * derivative[j] + kd * (err - previous[j])) / (tf + period)
            previous[j] = err
            candidate = integral[j] + ki * period * err
            unclamped = kp * err + candidate + derivative[j]
            saturated = abs(unclamped) > limit
            pushing = _sign(unclamped) == _sign(err)
            if not (saturated and pushing):
                integral[j] = candidate
            o = kp * err + integral[j] + derivative[j]
            if o < -limit:
                o = -limit
            elif o > limit:
                o = limit
            output[j] = o
        # eq. (42): eps_r = R_F eps_c (world); eq. (43): u_q = J_e eps_r
        c0, c1, c2 = output[0], output[1], output[2]
        for r in range(3):
            out[32 + r] = F[3 * r] * c0 + F[3 * r + 1] * c1 + F[3 * r + 2] * c2
        for r in range(3):
            out[5 + r] = (value(10 + 3 * r) * out[32] + value(11 + 3 * r) * out[33]
                          + value(12 + 3 * r) * out[34])
    for r in range(3):
        out[15 + r] = value(34 + r)
    return rho


class ContourController:
    """Fig. 7 for one reference, with any registered strategy: `step(k, q, qdot)` ->
    ControlOutput.

    Parameters
    ----------
    robot_model : RobotModel
        The (nominal) robot the controller believes in.
    reference : JointSamples
        The joint reference, with its TaskSamples (the Frenet frames) as `task`.
    config : ControllerConfig
        Gains, estimator and the strategies' settings (controller_gains.yaml).
    strategy : str
        A registered strategy name (strategies.registry: 'pid' | 'ccc' | 'ff_ccc' |
        'ff_ccc_ilc' of Fig. 7 and ilc.py, the published baselines, other packages' entry
        points).
    control_period : float
        T, s.
    check_stability : bool
        Run the strategy's model-based start-up check (Strategy.check_stability; for
        Fig. 7 stability.check_gains at a few reference samples; raises StabilityError, a
        ValueError).
    fast : bool, optional
        None (default) steps the Fig. 7 strategies on the compiled kernel when numba is
        installed, True on the kernel anyway (plain Python without numba: slow, for
        tests), False on the reference path (generic_period). Other strategies run
        generic_period.
    check_convergence : bool, optional
        A learning strategy's convergence condition (ilc.check_convergence;
        LearningConvergenceError, a ValueError); default check_stability.
    """

    def __init__(self, robot_model, reference, config, strategy: str, control_period: float,
                 check_stability: bool = True, fast: Optional[bool] = None,
                 check_convergence: Optional[bool] = None):
        if reference.task is None:
            raise ValueError('the joint reference carries no task reference (Frenet frames)')
        self.model = robot_model
        self.config = config
        self.strategy = config.strategy(strategy)      # StrategyConfig
        self.period = float(control_period)
        self.osculating = config.estimator == 'osculating_circle'
        self.reference = reference
        self.robot = OmprRobot(robot_model)
        cls = strategy_class(self.strategy.name)
        self.joints = QuinticReference(reference.time, reference.position, reference.velocity,
                                       reference.acceleration)
        fig7 = self.strategy.parameters is None
        self._precompute(reference, force=self.strategy.torque_feedforward or not fig7)
        self.velocity_gains = np.array([self.strategy.speed_feedforward_gain] * 3
                                       + [config.head_speed_feedforward_gain] * 2)
        self._pid_gains = np.array([0.0] * 3 + [config.head_speed_feedforward_gain] * 2)
        self._extras = None
        self.context = StrategyContext(
            name=self.strategy.name, model=robot_model, robot=self.robot,
            reference=reference, config=config, parameters=self.strategy.parameters or {},
            period=self.period, source=config.source, tables=self)
        try:
            self.implementation = cls(self.context)
        except StrategyError:
            raise
        except (ValueError, np.linalg.LinAlgError) as error:
            raise StrategyError('strategy %s cannot be built for this reference: %s'
                                % (self.strategy.name, error)) from error
        self.stability = self.implementation.check_stability() if check_stability else None
        if check_convergence is None:
            check_convergence = check_stability
        self.convergence = None
        learning_check = getattr(self.implementation, 'check_convergence', None)
        if learning_check is not None and check_convergence:
            self.convergence = learning_check()
        self.reset()
        self.fast = HAVE_JIT if fast is None else bool(fast)
        if self.fast:
            self._setup_fast()
        self._cross_coupling = self.cross_coupling     # the strategy's G_c (fixed object)
        self._fused = self.fast and self.learning is None and \
            type(self.implementation).run_period is PaperStrategy.run_period

    @property
    def cross_coupling(self):
        """G_c of a Fig. 7 strategy (its state), else None."""
        return getattr(self.implementation, 'cross_coupling', None)

    @property
    def learning(self):
        """The learning law of ff_ccc_ilc (ilc.IterativeLearning), else None."""
        return getattr(self.implementation, 'learning', None)

    @property
    def fused(self):
        """Whether step_into runs (the compiled Fig. 7 period, no learning)."""
        return self._fused

    # -- offline part, vectorised over the reference samples ---------------------------
    def _precompute(self, ref, force=True):
        task = ref.task
        q = ref.position
        frenet = np.stack([task.tangent, task.normal, task.binormal], axis=-1)   # R_F columns
        curvature = np.where(np.isfinite(task.curvature_radius),
                             1.0 / task.curvature_radius, 0.0)
        if self.config.error_point == 'tool':
            j_e = self.robot.error_jacobian(q)                     # dL/dS, heads held
        else:
            j_e = self.robot.paper_error_jacobian(q, world=True)   # eq. (37): J of O2
        j_e_inv = np.linalg.inv(j_e)
        j_heads = self._head_jacobian(q)
        dynamic_force = self._inverse_dynamics(ref) if force else np.zeros((q.shape[0], 3))
        columns = [frenet.reshape(-1, 9), curvature[:, None], j_e.reshape(-1, 9),
                   j_e_inv.reshape(-1, 9), j_heads.reshape(-1, 6), dynamic_force]
        self._layout = np.cumsum([0] + [c.shape[1] for c in columns])
        self.samples = LinearReference(ref.time, np.concatenate(columns, axis=1))

    def _head_jacobian(self, q):
        """dS/d(psi, phi) (N, 3, 2), world, by central differences of the forward kinematics."""
        out = np.empty((q.shape[0], 3, 2))
        for j, axis in enumerate((3, 4)):
            dq = np.zeros(5)
            dq[axis] = _HEAD_STEP
            plus = self.robot.forward(q + dq).position
            minus = self.robot.forward(q - dq).position
            out[:, :, j] = (plus - minus) / (2 * _HEAD_STEP)
        return out

    def _inverse_dynamics(self, ref):
        """Equivalent leg forces (N, 3): eq. (25) along the reference plus the actuators."""
        dynamics = self.robot.dynamics
        legs_dot, legs_ddot = ref.velocity[:, :3], ref.acceleration[:, :3]
        r2 = ref.platform_position
        r2dot = np.linalg.solve(self.robot.parallel.jacobian(r2), legs_dot[..., None])[..., 0]
        m_q, c_q, g_q = dynamics.leg_space_terms(r2, r2dot)
        force = np.einsum('nij,nj->ni', m_q, legs_ddot) + \
            np.einsum('nij,nj->ni', c_q, legs_dot) + g_q               # eq. (25)
        for i in range(3):
            force[:, i] += actuator_equivalent_force(self.model.servo[i], legs_dot[:, i],
                                                     legs_ddot[:, i],
                                                     self.config.friction_velocity)
        return force

    # -- online part -------------------------------------------------------------------
    def reset(self):
        """Back to the start: the strategy's state (G_c's; for ff_ccc_ilc everything
        learned)."""
        self.implementation.reset()

    def _unpack(self, row):
        s = self._layout
        return (row[s[0]:s[1]].reshape(3, 3), row[s[1]], row[s[2]:s[3]].reshape(3, 3),
                row[s[3]:s[4]].reshape(3, 3), row[s[4]:s[5]].reshape(3, 2), row[s[5]:s[6]])

    def _setup_fast(self):
        """The compiled step's constants (module constants _CF_*, _CI_*), then one step on
        scratch G_c state so that numba compiles (or loads its cache) here."""
        j, s = self.joints, self.samples
        if self._layout.tolist() != [0, 9, 10, 19, 28, 34, 37] or j._m != 5:
            raise AssertionError('reference layout out of sync with _step_kernel')
        cf = np.zeros(_CF_SIZE)
        cf[_CF_QT0], cf[_CF_QH], cf[_CF_LT0], cf[_CF_LH] = j.t0, j.h, s.t0, s.h
        cf[_CF_PERIOD] = self.period
        cf[_CF_START:_CF_START + 5] = j.start_position
        cf[_CF_END:_CF_END + 5] = j.end_position
        cf[_CF_VGAIN:_CF_VGAIN + 5] = self.velocity_gains
        ci = np.zeros(5, dtype=np.int64)
        ci[_CI_QSEG], ci[_CI_LSEG] = j.segments, s.segments
        ci[_CI_OSCULATING] = self.osculating
        ci[_CI_HEADS] = bool(self.config.include_head_errors)
        cc = self.cross_coupling
        if cc is not None:
            ci[_CI_CC] = 1
            cf[_CF_TF] = cc.tf
            cf[_CF_PERIOD] = cc.period
            for base, value in ((_CF_KP, cc.kp), (_CF_KI, cc.ki), (_CF_KD, cc.kd),
                                (_CF_LIMIT, cc.limit)):
                cf[base:base + 3] = value
        self._cf, self._ci = cf, ci
        self._coefficients = np.ascontiguousarray(j._coefficients)
        self._values = np.ascontiguousarray(s.values)
        self._scratch3 = np.zeros((4, 3))
        _step_kernel(0.0, j.start_position.copy(), self._coefficients, self._values, cf, ci,
                     *self._scratch3, True, np.empty(_OUT_SIZE))

    def step(self, k: int, q_measured: ArrayLike, qdot_measured: ArrayLike) -> ControlOutput:
        """Control period k (t = k T): measured joint state in, command + contour error out
        (the strategy's Strategy.run_period).

        Parameters
        ----------
        k : int
            Step index, t = k T.
        q_measured, qdot_measured : array_like, (5,)
            Measured axis positions (m, rad) and velocities (m/s, rad/s), AXIS_NAMES order.

        Returns
        -------
        ControlOutput
            The command of the 5 axes (q_ref, compensation u_q of eq. 43, velocity and
            torque feedforward) and the contour error eps (eqs. 37-39) in (t, n, b) and
            world (m), with the reference's curvature radius (m).

        Raises
        ------
        StrategyFault
            The strategy raised or gave a non-finite command (naming it and the step).
        """
        return self.implementation.run_period(self, k, q_measured, qdot_measured)

    def step_into(self, k: int, q_measured: np.ndarray, out: np.ndarray) -> float:
        """step() on the compiled kernel without a ControlOutput (the batch loop): its
        vectors go into `out` (float64, C order, OUTPUT_IMAGE layout: 35 values), the
        curvature radius (m) is returned. Needs `fast` and no learning (else TypeError);
        q_measured: the measured positions, float64 C array whose first 5 values are used
        (m / rad)."""
        if not self._fused:
            raise TypeError('step_into needs the compiled step of a Fig. 7 strategy and no '
                            'learning')
        if out.shape[0] < _OUT_SIZE or q_measured.shape[0] < 5:
            raise ValueError('step_into needs 35 output and 5 position values, got %d, %d'
                             % (out.shape[0], q_measured.shape[0]))
        return self._kernel_step(k, q_measured, out)

    def _kernel_step(self, k, q, buf):
        """The compiled step of period k into buf (OUTPUT_IMAGE layout); returns rho (m)."""
        cc = self._cross_coupling
        if cc is not None:
            first = cc.previous_error is None
            if first:
                cc.previous_error = np.zeros(3)
            state = (cc.integral, cc.derivative, cc.previous_error, cc.output)
        else:
            first = False
            state = self._scratch3
        integral, derivative, previous, output = state
        return _step_kernel(k * self.period, q, self._coefficients, self._values, self._cf,
                            self._ci, integral, derivative, previous, output, first, buf)

    def _step_fast(self, k, q):
        buf = np.empty(_OUT_SIZE)
        rho = self._kernel_step(k, q, buf)
        out = ControlOutput.__new__(ControlOutput)
        out.__dict__.update(
            step_index=int(k), position_reference=buf[0:5], compensation=buf[5:10],
            velocity_feedforward=buf[10:15], torque_feedforward=buf[15:20],
            error_frenet=buf[20:23], error_world=buf[23:26], tracking_error_world=buf[26:29],
            leg_tracking_error=buf[29:32], compensation_world=buf[32:35],
            curvature_radius=rho)
        return out

    def step_reference(self, k, q_measured, qdot_measured):
        """step() on numpy arrays and floats (the reference of the compiled kernel): the
        strategy's step() inside generic_period."""
        return self.generic_period(self.implementation, k, q_measured, qdot_measured)

    def generic_period(self, strategy, k, q_measured, qdot_measured):
        """One period of the strategy interface: the reference sample at t = k T, the
        contour error estimate from the measured joints (eqs. 37-39), the command
        prefilled with pid's, strategy.step(sample, measured, command), and the command
        checked (StrategyFault if step raised or left a non-finite or misshapen field)."""
        t = k * self.period
        q_ref, qdot_ref, qddot_ref = self.joints.evaluate(t)
        frenet, curvature, j_e, j_e_inv, j_heads, force = self._unpack(self.samples.evaluate(t))
        rho = 1.0 / curvature if curvature > 0.0 else np.inf
        e_q = q_ref[:3] - q_measured[:3]                              # eq. (37) E_q
        deviation = -(j_e_inv @ e_q)                                  # eq. (37): A - D, world
        if self.config.include_head_errors:
            deviation = deviation + j_heads @ (q_measured[3:] - q_ref[3:])
        t_, n_, b_ = frenet[:, 0], frenet[:, 1], frenet[:, 2]      # eq. (38): R_F^T in there
        if self.osculating:
            eps, eps_world = osculating_circle_1(deviation, t_, n_, b_, rho)   # eq. (39)
        else:
            eps, eps_world = tangential_1(deviation, t_, n_, b_)
        measured = Measurement(q_measured, qdot_measured, e_q, deviation, np.array(eps),
                               np.array(eps_world))
        command = Command(q_ref, np.zeros(5), self._pid_gains * qdot_ref, np.zeros(5),
                          np.zeros(3))
        sample = self._sample(k, t, q_ref, qdot_ref, qddot_ref, frenet, curvature, rho, j_e,
                              j_e_inv, j_heads, force)
        try:
            strategy.step(sample, measured, command)
        except Exception as error:
            raise StrategyFault(strategy.name, k, '%s raised %s: %s' % (
                type(strategy).__name__, type(error).__name__, error)) from error
        fields = _checked_command(strategy.name, k, command)
        return ControlOutput(
            step_index=int(k), position_reference=fields[0], compensation=fields[1],
            velocity_feedforward=fields[2], torque_feedforward=fields[3],
            error_frenet=measured.error_frenet, error_world=measured.error_world,
            tracking_error_world=deviation, leg_tracking_error=e_q,
            compensation_world=fields[4], curvature_radius=rho)

    def tool_reference(self):
        """The tool point's reference (QuinticReference of the task samples: position,
        velocity, acceleration, world frame), for strategies that look ahead."""
        if self._extras is None:
            self._extras = _ReferenceExtras(self)
        return self._extras.tool

    def _sample(self, k, t, q_ref, qdot_ref, qddot_ref, frenet, curvature, rho, j_e,
                j_e_inv, j_heads, force):
        """The ReferenceSample of period k (one object, its fields set anew each period)."""
        extras = self._extras
        if extras is None:
            self.tool_reference()
            extras = self._extras
        sample = extras.sample
        sample.k, sample.time, sample.pass_index = int(k), t, extras.pass_index(t)
        sample.joint_position, sample.joint_velocity = q_ref, qdot_ref
        sample.joint_acceleration = qddot_ref
        (sample.tool_position, sample.tool_velocity,
         sample.tool_acceleration) = extras.tool.evaluate(t)
        sample.frenet, sample.curvature, sample.curvature_radius = frenet, curvature, rho
        sample.error_jacobian, sample.error_jacobian_inverse = j_e, j_e_inv
        sample.head_jacobian, sample.dynamic_force = j_heads, force
        sample.parallel_jacobian = extras.parallel.evaluate(t).reshape(3, 3)
        return sample


_COMMAND_SHAPES = (('position_reference', (5,)), ('compensation', (5,)),
                   ('velocity_feedforward', (5,)), ('torque_feedforward', (5,)),
                   ('compensation_world', (3,)))


def _checked_command(name, k, command):
    """The command's five fields as float arrays, or StrategyFault naming the field."""
    fields = []
    for field_name, shape in _COMMAND_SHAPES:
        value = np.asarray(getattr(command, field_name), dtype=float)
        if value.shape != shape:
            raise StrategyFault(name, k, 'command field %s has shape %s, not %s'
                                % (field_name, value.shape, shape))
        fields.append(value)
    if not math.isfinite(sum(float(v.sum()) for v in fields)):
        for (field_name, _), value in zip(_COMMAND_SHAPES, fields):
            bad = np.flatnonzero(~np.isfinite(value))
            if bad.size:
                raise StrategyFault(name, k, 'non-finite command: %s[%d] = %r'
                                    % (field_name, bad[0], float(value[bad[0]])))
        raise StrategyFault(name, k, 'the command overflows (|values| near 1e308)')
    return fields


class _ReferenceExtras:
    """What the interface's ReferenceSample has beyond the Fig. 7 kernel's table: the tool
    reference (quintic like the joints'), the parallel Jacobian J (eq. 18) along the
    reference and the pass windows of a multi-pass reference."""

    def __init__(self, controller):
        ref = controller.reference
        task = ref.task
        self.tool = QuinticReference(task.time, task.position, task.velocity,
                                     task.acceleration)
        jac = controller.robot.parallel.jacobian(ref.platform_position)
        self.parallel = LinearReference(ref.time, np.asarray(jac).reshape(-1, 9))
        windows = pass_windows(task.path_parameters)
        self.starts = np.array([w[0] for w in windows]) if windows else np.zeros(1)
        self.sample = ReferenceSample()

    def pass_index(self, t):
        """0-based index of the pass running at t (the last one started)."""
        return max(int(np.searchsorted(self.starts, t + 1e-12, side='right')) - 1, 0)
