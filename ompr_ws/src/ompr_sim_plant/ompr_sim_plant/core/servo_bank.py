"""The servo axes of the plant stepped together (`ServoBank`), and one axis alone with a
rigid load (`ServoBranch`). The model of an axis (its constants, continuous matrices and
exact discretisation, eq. 36 / Fig. 8) is ompr_kinematics.core.servo_model; the compiled
period is _servo_kernels.bank_period. Pure numpy/scipy, no ROS.

The linear part of every axis is discretised exactly (zero-order hold, matrix exponential,
computed once) for each of the four saturation modes; the mode of each axis is chosen at
the start of each inner step from the unsaturated loop outputs (assumption P5).
"""

import math

import numpy as np

from ompr_kinematics.core.fast import inv3
from ompr_kinematics.core.jit import HAVE_JIT
from ompr_kinematics.core.servo_model import (INPUT, N_INPUTS, N_STATES, STATE_NAMES,
                                              continuous_matrices, discretise,
                                              discretise_foh, equilibrium_state,
                                              output_rows)

from ._servo_kernels import (CONST_NAMES, INT_NAMES, MODE_BOTH_LIMITS, MODE_CURRENT_LIMIT,
                             MODE_LINEAR, MODE_VOLTAGE_LIMIT, N_MODES, PER_BRAKE,
                             WORK_NAMES, bank_period, int_arrays, work_arrays)
from .arena import Arena

__all__ = ['ServoBank', 'ServoBranch', 'MODE_LINEAR', 'MODE_CURRENT_LIMIT',
           'MODE_VOLTAGE_LIMIT', 'MODE_BOTH_LIMITS', 'N_MODES']


class ServoBank:
    """n independent servo axes, stepped together at the inner step h.

    Global layout "by quantity": state s of axis a is x[s*n + a] (x has 7n entries); input
    j of axis a is u[j*n + a]. The work buffer `buf` = [x | u] holds the inputs.

    Two ways to step:
    - `step()`: the load forces F_ext are whatever is in the buffer (held over h).
    - `prepare_coupled(P, p0, Q)` once per control period (or `prepare_inputs` after new
      commands only), then `step_coupled()` per inner step and `finish_coupled()` at the end
      of the period: the load force is an affine function of the state plus a nonlinear
      part, F_ext = P x + p0 + Q f(v), f the Coulomb friction F_c tanh(v / v_s) of every
      axis (`set_friction`). The affine part is integrated as an implicit first-order hold,
      f by Heun's predictor-corrector; both are folded into one matrix so that an inner
      step costs one matrix-vector product over [x | f_now | f_before] (the limit check
      rides along).
    In both, an axis whose unsaturated loop output exceeds a limit at the start of an inner
    step is stepped with its saturated mode's exact matrices instead (slow path, with the
    load force held over the step: first order).
    `run_period(steps, fold)` does a whole control period of the coupled stepping in one
    compiled kernel (_servo_kernels.bank_period; `fast` tells whether it is compiled) with
    the same algebra; the arrays it writes live in flat arenas (views), shared with the
    methods above, which may be mixed with it.

    Parameters
    ----------
    constants : sequence of ServoAxisParams
        The axes (n of them).
    load_mass, load_viscous : float or (n,) array
        The load of each axis besides its rotor (kg, kg*m^2) and its viscous friction
        besides the motor's (N*s/m, N*m*s/rad).
    h : float
        The inner step, s.
    coupled : sequence of int, optional
        The axes whose load force depends on the state (default all).
    coupled_states : tuple of str
        The states (of the coupled axes) it depends on; prepare_coupled takes the
        load-force map restricted to those rows and columns.
    """

    def __init__(self, constants, load_mass, load_viscous, h, coupled=None,
                 coupled_states=('v', 'i')):
        self.constants = tuple(constants)
        n = self.n = len(self.constants)
        self._coupled = np.arange(n) if coupled is None else np.array(coupled, dtype=int)
        self._coupled_cols = np.array([STATE_NAMES.index(name) * n + a
                                       for name in coupled_states for a in self._coupled])
        self.h = float(h)
        if not self.h > 0.0:
            raise ValueError('inner step must be positive, got %r' % h)
        self.load_mass = np.broadcast_to(np.asarray(load_mass, dtype=float), (n,)).copy()
        self.load_viscous = np.broadcast_to(np.asarray(load_viscous, dtype=float),
                                            (n,)).copy()
        self.ns = N_STATES * n
        self.size = (N_STATES + N_INPUTS) * n
        self._discretise_axes()
        self.current_limit = np.array([c.current_limit for c in self.constants])
        self.pwm_limit = np.array([c.pwm_limit for c in self.constants])
        self._limits = np.concatenate([self.current_limit, self.pwm_limit])
        self.force_constant = np.array([c.force_constant for c in self.constants])
        self.reflected_inertia = np.array([c.reflected_inertia for c in self.constants])
        self.reflected_damping = np.array([c.reflected_damping for c in self.constants])
        self.axis_mass = self.reflected_inertia + self.load_mass
        self.axis_damping = self.reflected_damping + self.load_viscous
        self._allocate_work()
        self._split_step_matrices()
        self._consts = self._kernel_constants()
        # the compiled period needs the Woodbury solve of 3 coupled axes (inv3)
        self.fast = HAVE_JIT and self._coupled.size == 3
        # which copy of the folded step is current: 'python' (Mz, Kf1 of the numpy
        # methods), 'kernel' (Kf1T, G1ST, cz of run_period) or 'both'
        self._fresh = 'both'
        self.brake = False
        self._pending = False        # a Heun correction Kf1 (f - f_prev) is owed to x
        self._prepared_brake = None
        self._any_mode = False
        self._inv_limits = 1.0 / self._limits

    def _discretise_axes(self):
        """The exact step of every axis in every mode and brake state, placed in the bank's
        layout: _full[brake] = [Phi | Gamma] (linear mode), _gamma1[brake] (its ramp term),
        _axis_rows[brake][axis][mode], _out[brake] (rows of i_c and u_pwm), _ucsat."""
        n, ns, size = self.n, self.ns, self.size

        def cols(a):
            return np.array([s * n + a for s in range(N_STATES)] +
                            [ns + j * n + a for j in range(N_INPUTS)])

        self._rows = [np.array([s * n + a for s in range(N_STATES)]) for a in range(n)]
        self._axis_rows = [[[None] * N_MODES for _ in range(n)] for _ in range(2)]
        self._full = [np.zeros((ns, size)) for _ in range(2)]
        self._gamma1 = [np.zeros((ns, N_INPUTS * n)) for _ in range(2)]
        self._out = [np.zeros((2 * n, size)) for _ in range(2)]
        self._ucsat = np.zeros((n, size))
        for brake in (0, 1):
            for a, c in enumerate(self.constants):
                ca = cols(a)
                for mode in range(N_MODES):
                    A, B = continuous_matrices(
                        c, self.load_mass[a], self.load_viscous[a],
                        current_limited=bool(mode & MODE_CURRENT_LIMIT),
                        voltage_limited=bool(mode & MODE_VOLTAGE_LIMIT), brake=bool(brake))
                    if mode == MODE_LINEAR:
                        Phi, Gamma, Gamma1 = discretise_foh(A, B, self.h)
                    else:
                        Phi, Gamma = discretise(A, B, self.h)
                    rows = np.zeros((N_STATES, size))
                    rows[:, ca] = np.hstack([Phi, Gamma])
                    self._axis_rows[brake][a][mode] = rows
                    if mode == MODE_LINEAR:
                        self._full[brake][self._rows[a]] = rows
                        g1 = np.zeros((N_STATES, N_INPUTS * n))
                        g1[:, ca[N_STATES:] - ns] = Gamma1
                        self._gamma1[brake][self._rows[a]] = g1
                ic, u_free, u_csat = output_rows(c, bool(brake))
                self._out[brake][a, ca] = ic
                self._out[brake][n + a, ca] = u_free
                if brake == 0:
                    self._ucsat[a, ca] = u_csat

    def _allocate_work(self):
        """The work and integer arenas the numpy methods and the kernels share. The state
        lives in xa = [x | f | f_prev | 1]: f the nonlinear load part (friction) at x,
        f_prev the one the last coupled step held (its Heun correction is pending), and a
        constant 1 that carries the step's constant part (last column of _Mz)."""
        n = self.n
        nc, ncols = self._coupled.size, self._coupled_cols.size
        self._work = Arena(work_arrays(n, nc, ncols), WORK_NAMES)
        self._ints = Arena(int_arrays(n, nc, ncols), INT_NAMES, dtype=np.int64)
        self._bind_views()
        self.xa[-1] = 1.0
        self._Q[...] = np.eye(n)
        self._inv_vs[:] = 1.0
        self._ints.views['coupled'][:] = self._coupled
        self._ints.views['coupled_cols'][:] = self._coupled_cols
        self._absy = np.zeros(2 * n)
        self._over = np.zeros(2 * n, dtype=bool)
        self._eye_c = np.eye(nc)
        self._tmpA = np.zeros((self.ns, n))
        self._tmpB = np.zeros((self.ns + 2 * n, n))

    def _split_step_matrices(self):
        """The parts of the linear step prepare_coupled folds, per brake state: Phi, the
        load-force columns G0 (held) and G1 (ramp) of Gamma, their coupled columns and
        rows, and Cs, the loop-output rows scaled by the limits."""
        n, ns = self.n, self.ns
        fcols = slice(ns + INPUT.F_ext * n, ns + (INPUT.F_ext + 1) * n)
        self._phi = [np.ascontiguousarray(self._full[b][:, :ns]) for b in (0, 1)]
        self._G0 = [np.ascontiguousarray(self._full[b][:, fcols]) for b in (0, 1)]
        self._G1 = [np.ascontiguousarray(
            self._gamma1[b][:, INPUT.F_ext * n:(INPUT.F_ext + 1) * n]) for b in (0, 1)]
        self._G0c = [np.ascontiguousarray(g[:, self._coupled]) for g in self._G0]
        self._G1c = [np.ascontiguousarray(g[:, self._coupled]) for g in self._G1]
        self._G1c_rows = [np.ascontiguousarray(g[self._coupled_cols]) for g in self._G1c]
        self._G01c = [self._G0c[b] - self._G1c[b] for b in (0, 1)]
        self._Cs = [self._out[b][:, :ns] / self._limits[:, None] for b in (0, 1)]

    def _kernel_constants(self):
        """The kernels' constants of both brake states (CONSTS layout; copies: they never
        change)."""
        n, ns, size = self.n, self.ns, self.size
        nc = self._coupled.size
        T = np.transpose
        ext = np.zeros((2 * n, nc + n))             # G01c and G0 do not enter y
        per_brake = {'AT': [np.vstack([np.hstack([self._phi[b], self._G01c[b], self._G0[b]]),
                                       np.hstack([self._Cs[b], ext])]).T for b in (0, 1)],
                     'G0T': [T(a) for a in self._G0],
                     'G1T': [T(a) for a in self._G1], 'G1cT': [T(a) for a in self._G1c],
                     'G1cr': self._G1c_rows, 'G01cT': [T(a) for a in self._G01c],
                     'full': self._full,
                     'fullT_u': [T(a[:, ns:]) for a in self._full], 'out': self._out,
                     'axis_rows': [np.array(self._axis_rows[b]).reshape(
                         n * N_MODES * N_STATES, size) for b in (0, 1)]}
        consts = [('%s%d' % (name, b), per_brake[name][b]) for name in PER_BRAKE
                  for b in (0, 1)]
        consts += [('ucsat', self._ucsat), ('limits', self._limits),
                   ('inv_limits', 1.0 / self._limits), ('current_limit', self.current_limit),
                   ('pwm_limit', self.pwm_limit)]
        return Arena.packed(consts, CONST_NAMES)

    # the arrays that live in the work arena (attribute, name in WORK_NAMES)
    _ARENA_VIEWS = (('xa', 'xa'), ('buf', 'buf'), ('_next', 'next'), ('_y', 'y'),
                    ('_Mz', 'Mz'), ('_z', 'z'), ('_p0', 'p0'), ('_Q', 'Q'), ('_Ftmp', 'Ftmp'),
                    ('_Kf1', 'Kf1'), ('_G1S', 'G1S'), ('_Pcc', 'Pcc'), ('_Sm', 'Sm'),
                    ('_S', 'S'), ('_Xb', 'Xb'), ('_MK', 'MK'), ('_coulomb', 'coulomb'),
                    ('_inv_vs', 'inv_vs'), ('_Kf1T', 'Kf1T'), ('_G1ST', 'G1ST'),
                    ('_czk', 'cz'), ('x', 'x'), ('f', 'f'), ('f_prev', 'f_prev'),
                    ('F_ext', 'F_ext'), ('r', 'r'), ('v_ff', 'v_ff'), ('i_ff', 'i_ff'),
                    ('i_sat', 'i_sat'), ('u_sat', 'u_sat'))

    def _to_python(self):
        """Bring the numpy methods' folded step (Mz, Kf1) up to date after run_period: fold
        the kernel's last P, p0, Q and inputs again (prepare_coupled, same brake state)."""
        if self._fresh == 'kernel':
            brake = self.brake
            self.brake = bool(self._prepared_brake)
            self._fresh = 'both'
            self.prepare_coupled(self._Pcc.copy(), self._p0.copy(), self._Q.copy())
            self.brake = brake
            self._fresh = 'both'

    def _to_kernel(self):
        """Bring the kernel's copies up to date after the numpy methods."""
        if self._fresh == 'python':
            self._Kf1T[...] = self._Kf1.T
            self._G1ST[...] = self._G1S.T
            self._czk[...] = self._cz
            self._fresh = 'both'

    def _bind_views(self):
        """Bind the state, input and work attributes to their places in the arenas."""
        n = self.n
        for attribute, name in self._ARENA_VIEWS:
            setattr(self, attribute, self._work.views[name])
        self.modes = self._ints.views['modes']
        self.saturation_count = self._ints.views['saturation_count']  # inner steps at a limit
        self._cz = self._Mz[:, -1]              # a view: the constant column
        for s, name in enumerate(STATE_NAMES):  # q, v, z_v, z_i, u_a, i, i_f: blocks of x
            setattr(self, name, self.x[s * n:(s + 1) * n])

    def __getstate__(self):
        """Pickle/deepcopy: the arenas carry the values; the views are bound again."""
        state = self.__dict__.copy()
        for attribute in self._VIEW_ATTRIBUTES:
            state.pop(attribute, None)
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._bind_views()

    _VIEW_ATTRIBUTES = tuple(a for a, _ in _ARENA_VIEWS) + (
        'modes', 'saturation_count', '_cz') + STATE_NAMES

    # -- state ---------------------------------------------------------------------------
    def set_state(self, states):
        """Set the (n, 7) per-axis states (STATE_NAMES order)."""
        states = np.asarray(states, dtype=float).reshape(self.n, N_STATES)
        self.x[:] = states.T.reshape(-1)

    def get_state(self):
        """A copy of the (n, 7) per-axis states."""
        return self.x.reshape(N_STATES, self.n).T.copy()

    def reset_at_rest(self, q, load_force=0.0, v=0.0, i_ff=0.0):
        """Every axis in its steady state (servo_model.equilibrium_state) at q (m, rad),
        moving at v (m/s, rad/s) against load_force (N, N*m) with the current feedforward
        i_ff (A); scalars or (n,) arrays. The inputs hold r = q, v_ff = v, i_ff."""
        q = np.broadcast_to(np.asarray(q, dtype=float), (self.n,))
        load_force = np.broadcast_to(np.asarray(load_force, dtype=float), (self.n,))
        v = np.broadcast_to(np.asarray(v, dtype=float), (self.n,))
        i_ff = np.broadcast_to(np.asarray(i_ff, dtype=float), (self.n,))
        self.set_state([equilibrium_state(c, self.load_mass[a], self.load_viscous[a], q[a],
                                          v[a], load_force[a], i_ff[a])
                        for a, c in enumerate(self.constants)])
        self.f[:] = 0.0
        self.f_prev[:] = 0.0
        self._pending = False
        self.buf[:] = 0.0
        self.r[:] = q
        self.v_ff[:] = v
        self.i_ff[:] = i_ff
        self.F_ext[:] = load_force
        self.modes[:] = MODE_LINEAR
        self.saturation_count[:] = 0

    def set_command(self, r, v_ff, i_ff):
        """The position reference r (m, rad), speed feedforward v_ff (m/s, rad/s) and
        current feedforward i_ff (A) of every axis, held until the next command."""
        self.r[:] = r
        self.v_ff[:] = v_ff
        self.i_ff[:] = i_ff

    # -- plain stepping (F_ext in the buffer) ---------------------------------------------
    def step(self):
        """Advance every axis by h with the inputs now in the buffer (F_ext, r, v_ff, i_ff)."""
        b = 1 if self.brake else 0
        buf = self.buf
        buf[:self.ns] = self.x
        np.dot(self._out[b], buf, out=self._y)
        np.abs(self._y, out=self._absy)
        np.greater(self._absy, self._limits, out=self._over)
        if not self._over.any():
            np.dot(self._full[b], buf, out=self.x)
            if self.modes.any():
                self.modes[:] = MODE_LINEAR
            return
        self._step_limited(b)
        self._any_mode = True

    def _step_limited(self, b):
        """The slow path: buf[:ns] = x and buf's inputs are set, self._y holds the outputs."""
        n = self.n
        buf = self.buf
        y = self._y
        modes = self.modes
        for a in range(n):
            mode = MODE_LINEAR
            if abs(y[a]) > self.current_limit[a]:
                mode = MODE_CURRENT_LIMIT
                self.i_sat[a] = math.copysign(self.current_limit[a], y[a])
                u = float(self._ucsat[a] @ buf)
            else:
                u = y[n + a]
            if abs(u) > self.pwm_limit[a]:
                mode |= MODE_VOLTAGE_LIMIT
                self.u_sat[a] = math.copysign(self.pwm_limit[a], u)
            modes[a] = mode
        np.dot(self._full[b], buf, out=self._next)
        for a in range(n):
            if modes[a]:
                self._next[self._rows[a]] = self._axis_rows[b][a][modes[a]] @ buf
                self.saturation_count[a] += 1
        self.x[:] = self._next

    # -- coupled stepping ----------------------------------------------------------------
    def prepare_coupled(self, P, p0, Q):
        """Fold the load force F_ext = P x + p0 + Q f into the step matrices (call at the start
        of a control period after set_command and any change of `brake`).

        P: (len(coupled), len(coupled_cols)): the map from the coupled states (coupled_states
        of the coupled axes, in that order) to the coupled axes' load forces (every other
        entry of the full (n, 7n) map is zero); p0 (n,); Q (n, n).

        Over an inner step the affine part P x ramps linearly between its values at both
        ends (exact first-order hold, implicit: solved for the end state); p0 is held; the
        friction f is held at its start value f0 and then corrected with its value f1 at the
        predicted end state (Heun):
            x1p = Phi x0 + G0 (P x0 + p0 + Q f0) + G1 P (x1p - x0) + Gamma_u u
            x1  = x1p + K G1 Q (f1 - f0),     K = (I - G1 P)^-1
        The correction is carried into the next step's product (the state stored is x1p,
        with f1 and f0), so one product [x | f | f_prev] per inner step does everything.
        Second-order accurate in h for coupling and friction; the implicit ramp keeps the
        explicit mass coupling stable whatever its size.
        """
        b = 1 if self.brake else 0
        ns, n = self.ns, self.n
        if self._pending:
            raise RuntimeError('finish_coupled() must end the previous period first')
        cols = self._coupled_cols
        Pcc = self._Pcc
        Pcc[...] = P
        self._p0[...] = p0
        self._Q[...] = Q
        G1c, G1cr = self._G1c[b], self._G1c_rows[b]
        # K X = X + G1_c S (P X[cols]), S = (I - P G1_c[cols])^-1 (Woodbury, rank len(c))
        np.subtract(self._eye_c, Pcc @ G1cr, out=self._Sm)
        S = inv3(self._Sm, self._S) if self._Sm.shape == (3, 3) else np.linalg.inv(self._Sm)
        G1S = np.dot(G1c, S, out=self._G1S)
        Xb = self._Xb
        Xb[:, :ns] = self._phi[b]
        Xb[:, cols] += self._G01c[b] @ Pcc
        np.dot(self._G0[b], self._Q, out=self._tmpA)
        Xb[:, ns:ns + n] = self._tmpA
        np.dot(self._G1[b], self._Q, out=self._tmpA)
        Xb[:, ns + n:] = self._tmpA
        Xb += G1S @ (Pcc @ Xb[cols])
        # Xb = [Mx | Mf | Kf1]
        Mz = self._Mz
        Mz[:ns, :ns] = Xb[:, :ns]
        Mz[ns:, :ns] = self._Cs[b]
        Kf1 = self._Kf1
        Kf1[...] = Xb[:, ns + n:]
        np.dot(Mz[:, :ns], Kf1, out=self._MK)
        np.negative(self._MK, out=self._tmpB)
        Mz[:, ns + n:ns + 2 * n] = self._tmpB
        Mz[:, ns:ns + n] = self._MK
        Mz[:ns, ns:ns + n] += Xb[:, ns:ns + n]
        self._prepared_brake = b
        self._fresh = 'python'
        self.prepare_inputs()

    def prepare_inputs(self, p0=None):
        """Refresh the constant part of the folded step after new commands (r, v_ff, i_ff)
        or a new p0, keeping the matrices of the last prepare_coupled (same brake state)."""
        b = 1 if self.brake else 0
        if b != self._prepared_brake:
            raise RuntimeError('prepare_coupled must follow a change of the brake state')
        self._to_python()
        self._fresh = 'python'
        ns = self.ns
        if p0 is not None:
            self._p0[...] = p0
        self.F_ext[:] = self._p0
        u = self.buf[ns:]
        g = np.dot(self._full[b][:, ns:], u, out=self._next)
        cz = self._cz
        cz[:ns] = self._G1S @ (self._Pcc @ g[self._coupled_cols]) + g
        cz[ns:] = (self._out[b][:, ns:] @ u) * self._inv_limits

    def load_force(self, out=None):
        """F_ext = P x + p0 + Q f for the current state and f (coupled stepping)."""
        out = self._Ftmp if out is None else out
        out[:] = self._p0
        out[self._coupled] += self._Pcc @ self.x[self._coupled_cols]
        out += self._Q @ self.f
        return out

    def set_friction(self, coulomb, velocity):
        """The Coulomb friction of the coupled stepping: F_c tanh(v / v_s) per axis."""
        self._coulomb[:] = coulomb
        self._inv_vs[:] = 1.0 / np.asarray(velocity, dtype=float)

    def friction(self, v, out):
        """F_c tanh(v / v_s) of every axis into `out`."""
        np.multiply(v, self._inv_vs, out=out)
        np.tanh(out, out=out)
        out *= self._coulomb
        return out

    def step_coupled(self):
        """One inner step of the coupled system (see prepare_coupled). An axis at a limit
        makes the step fall back to the saturated modes' exact matrices with the load force
        held over the step (slow path)."""
        self._to_python()
        f = self.f
        np.multiply(self.v, self._inv_vs, out=f)
        np.tanh(f, out=f)
        f *= self._coulomb
        if not self._pending:
            self.f_prev[:] = f
        z = self._z
        np.dot(self._Mz, self.xa, out=z)
        ns = self.ns
        y = z[ns:]
        if max(y.max(), -y.min()) <= 1.0:
            self.x[:] = z[:ns]
            self.f_prev[:] = f
            self._pending = True
            if self._any_mode:
                self.modes[:] = MODE_LINEAR
                self._any_mode = False
            return
        # slow path: settle the pending correction, then step with the load force held
        self._settle()
        self.friction(self.v, self.f)
        self.F_ext[:] = self.load_force()
        self.buf[:ns] = self.x
        np.dot(self._out[1 if self.brake else 0], self.buf, out=self._y)
        self._step_limited(1 if self.brake else 0)
        self._any_mode = True

    def _settle(self):
        self._to_python()
        if self._pending:
            np.subtract(self.f, self.f_prev, out=self._Ftmp)
            self.x += self._Kf1 @ self._Ftmp
            self._pending = False

    def finish_coupled(self):
        """End of a control period: apply the last step's pending friction correction so
        that x is the state at the period end."""
        if self._pending:
            self.friction(self.v, self.f)
            self._settle()
        self.f_prev[:] = self.f

    def run_period(self, steps, fold):
        """The compiled equivalent of one control period of the coupled stepping:
        prepare_coupled (fold=1; P, p0 and Q already written into _Pcc, _p0 and _Q) or
        prepare_inputs (fold=2; p0 in _p0) or neither (0), then `steps` step_coupled() and
        finish_coupled(). Same formulas (sums in another order: ~1e-16 relative). Needs
        `fast` (numba and three coupled axes)."""
        b = 1 if self.brake else 0
        if self._pending:
            raise RuntimeError('finish_coupled() must end the previous period first')
        if fold == 2 and b != self._prepared_brake:
            raise RuntimeError('prepare_coupled must follow a change of the brake state')
        if fold != 1:
            self._to_kernel()
        c, w, i = self._consts, self._work, self._ints
        ok, any_mode = bank_period(c.data, c.header, w.data, w.header, i.data, i.header,
                                   b, fold, steps, self._any_mode)
        if not ok:
            raise np.linalg.LinAlgError('singular 3x3 matrix')
        if fold == 1:
            self._prepared_brake = b
        self._fresh = 'kernel'
        self._any_mode = any_mode

    def current_command(self):
        """The (saturated) current command i_c of each axis now (A)."""
        b = 1 if self.brake else 0
        self.buf[:self.ns] = self.x
        ic = self._out[b][:self.n] @ self.buf
        return np.clip(ic, -self.current_limit, self.current_limit)


class ServoBranch:
    """One axis alone with a rigid load (no robot): the single-branch model of Fig. 8.

    `step(r, v_ff=0, F_ff=0, F_ext=0, steps=1)` advances `steps` inner steps of length h with
    the inputs held; F_ff is the force/torque feedforward (N, N*m), converted to the current
    feedforward by the drive's force constant eta n K_T.

    Parameters
    ----------
    constants : ServoAxisParams
    h : float
        The inner step, s.
    load_mass : float, optional
        kg or kg*m^2 besides the rotor (default: the axis's load_inertia).
    load_viscous : float, optional
        N*s/m or N*m*s/rad besides the motor's (default: its viscous_friction).
    """

    def __init__(self, constants, h, load_mass=None, load_viscous=None):
        c = constants
        if load_mass is None:
            load_mass = c.load_inertia
        if load_viscous is None:
            load_viscous = c.viscous_friction
        self.constants = c
        self.bank = ServoBank([c], load_mass, load_viscous, h)
        self.h = self.bank.h
        self.time = 0.0

    def reset(self, q0=0.0, load_force=0.0):
        """At rest at q0 (m, rad) against load_force (N, N*m), position loop closed."""
        self.bank.reset_at_rest(q0, load_force)
        self.bank.brake = False
        self.time = 0.0

    def step(self, r, v_ff=0.0, F_ff=0.0, F_ext=0.0, steps=1):
        """`steps` inner steps with the position reference r (m, rad), speed feedforward
        v_ff, force feedforward F_ff and load force F_ext (N, N*m) held; returns (q, v)."""
        bank = self.bank
        bank.r[0] = r
        bank.v_ff[0] = v_ff
        bank.i_ff[0] = F_ff / bank.force_constant[0]
        bank.F_ext[0] = F_ext
        for _ in range(steps):
            bank.step()
        self.time += steps * self.h
        return float(bank.q[0]), float(bank.v[0])

    def brake(self, on=True):
        """Speed control to zero under the current limit (feedforwards off), or back."""
        self.bank.brake = bool(on)
        if on:
            self.bank.r[0] = 0.0
            self.bank.v_ff[0] = 0.0
            self.bank.i_ff[0] = 0.0

    @property
    def state(self):
        return self.bank.get_state()[0]

    @property
    def position(self):
        return float(self.bank.q[0])

    @property
    def velocity(self):
        return float(self.bank.v[0])

    @property
    def current(self):
        return float(self.bank.i[0])

    def driving_force(self):
        """Force the transmission gives the axis, eta n (K_T i - B_1 omega - J domega/dt),
        for the rigid load: m_load dv/dt + b_load v + F_ext."""
        bank = self.bank
        mf = bank.force_constant[0] * bank.i[0] - bank.axis_damping[0] * bank.v[0]
        accel = (mf - bank.F_ext[0]) / bank.axis_mass[0]
        return float(bank.force_constant[0] * bank.i[0] - bank.reflected_damping[0] * bank.v[0]
                     - bank.reflected_inertia[0] * accel)
