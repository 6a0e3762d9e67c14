"""The compiled step of ServoPlant (plant.py): the methods that drive the kernels of
_plant_kernels.py and the servo bank's compiled period, with the same sequence, formulas and
errors as the numpy step (ServoPlant.step). ServoPlant inherits them (`CompiledStep`); they
work on its attributes.
"""

import copy

import numpy as np

from ompr_kinematics.core.fast import FastKinematics, dynamics_kernel, forward_tool_kernel
from ompr_kinematics.core.jit import HAVE_JIT
from ompr_kinematics.core.parallel import ForwardKinematicsError

from ._plant_kernels import (P_COMMAND, P_FOLD, P_FORWARD, P_LOAD_MAP, command_kernel,
                             load_map_kernel, measure_kernel, output_kernel, period_kernel)
from .plant_io import (MODE_HOLD, MODE_RUN, N_AXES, N_LEGS, CommandError, PlantCommand,
                       PlantState, new_state)

__all__ = ['CompiledStep']

_F64 = np.dtype(np.float64)
_SHAPE5 = (N_AXES,)


class CompiledStep:
    """ServoPlant's compiled step (module doc)."""

    def _init_compiled_step(self, fast):
        """The compiled step (plant.py's module doc): its kernels are compiled (or loaded
        from numba's cache) and run once here, never inside the 1 ms loop. The whole period
        is one kernel call (period_kernel) where the options allow it: the dynamics once per
        period, no disturbance drawn per period and a rigid transmission (the paper's runs)."""
        o = self.options
        self.fast = fast
        self._fused = self.fast and o.dynamics_update == 'period' and \
            not self._dist_varies and not self._compliant
        self._interval = o.dynamics_interval
        self._tool_pose = o.tool_pose
        self._load_scratch = None
        self._fastkin = None
        if self.fast:
            self._fastkin = FastKinematics(self.robot)
            self._par[:] = self._fastkin.params
            self._zero_rows = (np.zeros(N_AXES),) * 4
            self._warm_up()

    def _warm_up(self):
        """Run every kernel of the compiled step once on a scratch copy of the plant; then
        close the fused kernel to other argument types (_step_fused converts those)."""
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
            period_kernel.disable_compile()
        command = PlantCommand(position_reference=q0, mode=MODE_RUN)
        scratch.step(command)
        scratch.step(command, out=PlantState())
        if self._fused:             # the separate kernels too (the other options' path)
            scratch._step_fast(command, None)
            scratch._step_fast(command, PlantState())

    def _step_fused(self, command, out):
        """_step_fast for dynamics_update 'period' without per-period disturbance draws, in
        one kernel call (period_kernel): same kernels, arrays, order and errors."""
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
        s = out if out is not None else new_state()
        for attempt in (0, 1):
            try:
                status, any_mode, iterations, residual = period_kernel(
                    self._pw, self._ph, *self._bank_arenas, rows[0], rows[1], rows[2],
                    rows[3], self._sat_before, hold, full, self.inner_steps, self.mass_scale,
                    self.T, self._tool_pose, bank._any_mode, s.position, s.velocity,
                    s.true_position, s.true_velocity, s.effort, s.current, s.saturated,
                    s.platform_position, s.platform_velocity, s.tool_position, s.tool_axis,
                    s.tool_rotation, s.tool_velocity, s.tool_angular_velocity,
                    s.load_position)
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
        if self._random_measure:
            self._measure(s)
        self.state = s
        return s

    def _bank_period_ran(self, hold, full, any_mode):
        """run_period's bookkeeping after period_kernel's bank period (full: prepared anew)."""
        bank = self._bank
        if full:
            bank._prepared_brake = 1 if hold else 0
        bank._fresh = 'kernel'
        bank._any_mode = any_mode
        self._prepared_brake = hold
        self._hold_changed = False

    def _period_failed(self, status, command, hold, full, any_mode, iterations, residual):
        """Raise the error of a failed period_kernel, leaving the plant as _step_fast does."""
        if status == P_COMMAND:
            self._load_command(command)                     # raises CommandError
            raise CommandError('the command has a non-finite value')
        bank = self._bank
        bank.brake = hold
        if status in (P_LOAD_MAP, P_FOLD):
            raise np.linalg.LinAlgError('singular 3x3 matrix')
        # the bank period ran, then the forward kinematics failed
        self._bank_period_ran(hold, full, any_mode)
        if status == P_FORWARD:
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
        if not command_kernel(rows[0], rows[1], rows[2], rows[3], self._cmd, hold, self._kf,
                          bank.q, bank.r, bank.v_ff, bank.i_ff, bank.saturation_count,
                          self._sat_before):
            self._load_command(command)                     # raises CommandError
        bank.brake = hold
        k = self._step_index
        if k > 0 and self._dist_varies:
            self._draw_disturbance(k)
        arena = self._arena
        pw, ph = arena.data, arena.header
        target = out if out is not None else new_state()
        o = self.options
        rigid_tool = o.tool_pose and not self._compliant    # else the tool after output
        if o.dynamics_update == 'inner':
            for j in range(self.inner_steps):
                self._fast_dynamics(pw, ph, True)
                bank.run_period(1, 1)
                self._fast_forward(0.0, rigid_tool and j == self.inner_steps - 1, target)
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
            self._fast_forward(self.T, rigid_tool, target)
        output_kernel(pw, ph, bank.q, bank.v, bank.i, bank.saturation_count, self._sat_before,
                  target.position, target.velocity, target.true_position,
                  target.true_velocity, target.effort, target.current, target.saturated,
                  target.platform_position, target.platform_velocity, target.load_position)
        if o.tool_pose and self._compliant:
            self._fast_load_tool(target)
        measure_kernel(self._previous, self._arena.views['quantum'], self.T, False,
                       o.tool_pose, target.true_position, target.true_velocity,
                       target.position, target.velocity, target.tool_position,
                       target.tool_rotation, target.tool_velocity,
                       target.tool_angular_velocity)
        return self._end_period(target, hold)

    def _fast_load_tool(self, s):
        """The tool pose at the axes after the transmission's deflection (P17): the
        forward kinematics of s.load_position from the plant's r2 (kept for the dynamics)."""
        scratch = self._load_scratch
        if scratch is None:
            scratch = self._load_scratch = (np.zeros(3), np.zeros(3), np.zeros((3, 3)),
                                            np.zeros((3, 3)), np.zeros_like(self._geometry),
                                            np.zeros(3))
        r2, r2dot, J, Jinv, geometry, wdot = scratch
        r2[:] = self._r2
        status, iterations, residual = forward_tool_kernel(
            self._par, s.load_position, s.true_velocity, r2, r2dot, 0.0, 1e-12, 30, 1e-7,
            True, J, Jinv, geometry, s.tool_position, s.tool_axis, s.tool_rotation,
            s.tool_velocity, wdot, s.tool_angular_velocity)
        if status == 1:
            raise ForwardKinematicsError(iterations, residual, s.load_position[:N_LEGS])
        if status == 2:
            raise np.linalg.LinAlgError('singular 3x3 matrix')

    def _fast_dynamics(self, pw, ph, full):
        bank = self._bank
        if full:
            dynamics_kernel(self._par, self._r2, bank.v, self._Jinv, self._r2dot, self._Mraw,
                            self._Craw, self._Graw, self._dynamics_work)
        if not load_map_kernel(pw, ph, self.mass_scale, full, bank.v, bank._Pcc, bank._p0,
                           bank._Q):
            raise np.linalg.LinAlgError('singular 3x3 matrix')

    def _fast_forward(self, dt, with_tool, s):
        bank = self._bank
        status, iterations, residual = forward_tool_kernel(
            self._par, bank.q, bank.v, self._r2, self._r2dot, dt, 1e-12, 30, 1e-7, with_tool,
            self._J, self._Jinv, self._geometry, s.tool_position, s.tool_axis, s.tool_rotation,
            s.tool_velocity, self._wdot, s.tool_angular_velocity)
        if status == 1:
            raise ForwardKinematicsError(iterations, residual, bank.q[:N_LEGS])
        if status == 2:
            raise np.linalg.LinAlgError('singular 3x3 matrix')
