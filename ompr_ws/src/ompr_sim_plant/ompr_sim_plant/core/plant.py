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
kernels of ompr_kinematics.core.fast, ServoBank.run_period and those of _plant_kernels.py,
driven by plant_fast.py; benchmarks/bench_hotpath.py). With the dynamics once per period and
no disturbance drawn per period (the paper's runs) the compiled period is one kernel call
(period_kernel, ~15 us; the separate calls cost ~8 us more in dispatch and Python), bitwise
equal to the separate kernels (tests/unit/test_fast_paths_fused.py). The paths agree to
rounding (tests/unit/test_fast_paths_plant.py); each is deterministic.
ServoPlant(..., fast=False) selects the numpy path; a custom `kinematics` object always runs
on it.
"""

import collections
import math

import numpy as np

from ompr_kinematics.core.fast import inv3
from ompr_kinematics.core.jit import HAVE_JIT

from ._plant_kernels import PLANT_ARRAYS, PLANT_NAMES, period_kernel
from .arena import Arena
from .plant_fast import CompiledStep
from .plant_kinematics import PlantKinematics as _Kinematics
from .plant_io import (MODE_HOLD, MODE_RUN, N_AXES, N_LEGS, STATE_IMAGE, CommandError,
                       PlantCommand, PlantOptions, PlantState, state_image)
from .servo_bank import ServoBank

__all__ = ['PlantOptions', 'PlantCommand', 'PlantState', 'ServoPlant', 'N_AXES', 'N_LEGS',
           'MODE_RUN', 'MODE_HOLD', 'CommandError', 'STATE_IMAGE', 'state_image']

_EYE3 = np.eye(3)


class ServoPlant(CompiledStep):
    """The five servo axes with the robot's dynamics as the legs' load (module doc).

    Parameters
    ----------
    robot_model : RobotModel
        The robot (ompr_kinematics.core.robot_model): geometry, inertia and the five
        servo axes (AXIS_NAMES order).
    options : PlantOptions, optional
        Control period, inner steps, seed, measurement, disturbances, mismatch.
    kinematics : object, optional
        The kinematics and dynamics calls (_Kinematics API); a custom one always runs on
        the numpy path.
    fast : bool, optional
        None (default) runs the compiled step when numba is installed and the default
        kinematics is used, True forces the kernels (plain Python without numba: slow,
        for tests), False the numpy reference step.
    """

    def __init__(self, robot_model, options=None, kinematics=None, fast=None):
        self.robot = robot_model
        self.options = (options or PlantOptions()).validated()
        o = self.options
        self.T = o.control_period
        self.inner_steps = o.inner_steps
        self.h = self.T / self.inner_steps
        self.kin = kinematics if kinematics is not None else _Kinematics(robot_model)
        self.constants = tuple(robot_model.servo)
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
        self._arena = Arena(PLANT_ARRAYS, PLANT_NAMES)
        self._bind_views()
        self._tmp5 = np.zeros(N_AXES)
        self._hv = np.zeros(N_LEGS)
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
        self._arena.views['quantum'][:] = o.encoder_resolution
        self._dist_varies = self._random_disturb or self._sine
        self._set_transmission()
        self._latency = o.command_latency
        self._queue = collections.deque()
        self.is_reset = False
        self._init_compiled_step(
            (HAVE_JIT if fast is None else bool(fast)) and isinstance(self.kin, _Kinematics))

    _ARENA_ATTRIBUTES = (('_r2', 'r2'), ('_r2dot', 'r2dot'), ('_J', 'J'), ('_Jinv', 'Jinv'),
                         ('_Mq', 'Mq'), ('_Cq', 'Cq'), ('_Gq', 'Gq'), ('_Mtot', 'Mtot'),
                         ('_Minv', 'Minv'), ('_dM', 'dM'), ('_Acoup', 'A'), ('_IA', 'IA'),
                         ('_hconst', 'hconst'), ('_dist', 'dist'), ('_fc', 'fc'),
                         ('_Mraw', 'Mraw'), ('_Craw', 'Craw'), ('_Graw', 'Graw'),
                         ('_cmd', 'cmd'), ('_par', 'par'), ('_geometry', 'geometry'),
                         ('_dynamics_work', 'dynamics_work'), ('_wdot', 'wdot'),
                         ('_compliance', 'compliance'), ('_calibration', 'calibration'),
                         ('_previous', 'previous'))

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
        if self.__dict__.get('_fused') and getattr(period_kernel, '_can_compile', False):
            self._warm_up()         # a fresh process: close the fused kernel (_warm_up)

    # ------------------------------------------------------------------ setup
    def _set_transmission(self):
        """The elastic transmission (P17): compliance c = 1 / stiffness per axis (m/N,
        rad/(N*m); 0: rigid) and the calibration effort F_cal, the static effort with the
        tool at the mirror centre at rest (G_q x mass_scale for the legs, eq. 25; no
        gravity torque on the heads, P9), at which the machine's geometry is calibrated."""
        k = self.options.transmission_stiffness
        self._compliance[:] = np.where(k > 0.0, 1.0 / np.where(k > 0.0, k, 1.0), 0.0)
        self._compliant = bool(np.any(k > 0.0))
        self._calibration[:] = 0.0
        if self._compliant:
            _, r2 = self.kin.centre_pose()
            _, _, G = self.kin.leg_space_terms(np.asarray(r2, dtype=float), np.zeros(3))
            self._calibration[:N_LEGS] = np.asarray(G) * self.mass_scale

    @property
    def calibration_effort(self):
        """F_cal (5,), N and N*m: the effort at which the deflection is zero (P17)."""
        return self._calibration.copy()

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

    def reset(self, q0, qdot0=None) -> PlantState:
        """Start at q0 with velocity qdot0, every drive in its steady state against the load
        there (gravity at rest). Resets time, step index, brake and the random streams (a
        reset plant repeats itself).

        Parameters
        ----------
        q0 : (5,) array, m and rad, AXIS_NAMES order
            Leg lengths l1..l3 and head angles.
        qdot0 : (5,) array, m/s and rad/s, optional
            Default: at rest.

        Returns
        -------
        PlantState
            The state at time 0 (a copy).
        """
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
        self._queue.clear()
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
        self._output(self.state, start=True)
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

    def _delayed(self, command):
        """The command the drives apply now with `command_latency` d (P18): the one that
        arrived d periods ago, the first one until d have arrived (a hold or a missing
        command travels the same way). Raises CommandError for a bad one, changing nothing."""
        entry = None
        if command is not None and command.mode != MODE_HOLD:
            cmd = self._load_command(command)
            entry = (cmd.copy(), command.mode, command.step_index)
        queue = self._queue
        queue.append(entry)
        entry = queue.popleft() if len(queue) > self._latency else queue[0]
        if entry is None:
            return None
        cmd, mode, index = entry
        return PlantCommand(position_reference=cmd[0], compensation=cmd[1],
                            velocity_feedforward=cmd[2], torque_feedforward=cmd[3], mode=mode,
                            step_index=index)

    def check_command(self, command):
        """Raise CommandError unless the command has 5 finite values in each field."""
        self._load_command(command)

    def step(self, command: PlantCommand = None, out: PlantState = None) -> PlantState:
        """Apply `command` over [kT, (k+1)T) and return the state at (k+1)T.

        Parameters
        ----------
        command : PlantCommand, optional
            The five axes' position reference + compensation (m, rad), speed feedforward
            (m/s, rad/s) and torque feedforward (N, N*m). None (or mode HOLD, or a latched
            brake) brakes for this period.
        out : PlantState, optional
            A state to fill in place (no allocation); otherwise a new one is returned.

        Returns
        -------
        PlantState
            Measured and true joints, efforts, currents, platform and the true tool pose
            and velocity (world frame) at (k+1)T.

        Raises
        ------
        CommandError
            A bad command (nothing changes).
        """
        if not self.is_reset:
            raise RuntimeError('ServoPlant.step before reset()')
        if self._latency:
            command = self._delayed(command)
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
        return self._step_numpy(command, out)

    def _step_numpy(self, command, out):
        """step() on numpy: the reference of the compiled step (plant_fast.py)."""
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

    def _period_means(self, s, start=False):
        """P19: the encoder's position (rounded to its count) and its mean velocity over the
        period that ends now, (position - previous) / T; the tool's mean linear and angular
        velocity over the period from its pose change (angular: the rotation vector of
        R R_previous^T over T, world frame). At a reset (start) the instantaneous
        velocities stay. The numpy reference of _plant_kernels.measure_kernel."""
        prev = self._previous
        n = N_AXES
        res = self.options.encoder_resolution
        p = s.true_position.copy()
        quantised = res > 0.0
        if self._quantise:
            p[quantised] = np.floor(p[quantised] / res[quantised] + 0.5) * res[quantised]
        if start:
            s.velocity[:] = s.true_velocity
        else:
            s.velocity[:] = (p - prev[:n]) / self.T
        s.position[:] = p
        prev[:n] = p
        if not self.options.tool_pose:
            return
        if not start:
            s.tool_velocity[:] = (s.tool_position - prev[n:n + 3]) / self.T
            d = s.tool_rotation @ prev[n + 3:].reshape(3, 3).T
            w = 0.5 * np.array([d[2, 1] - d[1, 2], d[0, 2] - d[2, 0], d[1, 0] - d[0, 1]])
            sine = math.sqrt(w @ w)
            cosine = 0.5 * (d[0, 0] + d[1, 1] + d[2, 2] - 1.0)
            factor = math.atan2(sine, cosine) / sine if sine > 1e-300 else 1.0
            s.tool_angular_velocity[:] = w * factor / self.T
        prev[n:n + 3] = s.tool_position
        prev[n + 3:] = s.tool_rotation.reshape(-1)

    def _measure(self, s):
        """The measurement noise options: white Gaussian on the reported positions and
        velocities (P7), after the period means."""
        if self._random_measure:
            o = self.options
            self._rng_measure.standard_normal(out=self._noise)
            self._noise *= o.position_noise_std
            s.position += self._noise
            self._rng_measure.standard_normal(out=self._noise)
            self._noise *= o.velocity_noise_std
            s.velocity += self._noise

    def _output(self, s, start=False):
        """Fill PlantState s from the bank at the current time (r2 and J are current)."""
        bank = self._bank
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
        # P17: the axes after the transmission's deflection under the effort
        s.load_position[:] = bank.q - self._compliance * (eff - self._calibration)
        s.platform_position[:] = self._r2
        np.dot(self._Jinv, vl, out=s.platform_velocity)
        if self.options.tool_pose:
            self.kin.tool(s.load_position, bank.v, self._r2, s)
        self._period_means(s, start)
        self._measure(s)

    # ------------------------------------------------------------------ conveniences
    def brake_to_rest(self, max_time: float = 2.0, velocity_tolerance: float = 1e-6) -> list:
        """Latch the brake and step until every axis is slower than velocity_tolerance
        (m/s, rad/s) or max_time (s) has passed; returns the list of states."""
        self.brake()
        states = []
        steps = int(math.ceil(max_time / self.T))
        for _ in range(steps):
            states.append(self.step(None))
            if np.all(np.abs(self._bank.v) < velocity_tolerance):
                break
        return states

    def bank(self):
        """The ServoBank of the five axes (built at reset())."""
        return self._bank
