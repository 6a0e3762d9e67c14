"""A reference solution of the plant's full nonlinear ODE with scipy's solve_ivp, to measure
the integration error of ServoPlant (assumption P10). Slow; for tests and benchmarks only.

The continuous model is the same physics as ServoPlant: every axis's Fig. 8 cascade
(continuous_matrices), the legs' load from the coupled leg-space dynamics evaluated at the
current state (forward kinematics for r2, then M_q, C_q, G_q of eq. 25) at every right-hand
side evaluation, the regularised Coulomb friction, the disturbance and the commands held over
each control period (as the plant applies them). Limits are handled by evaluating the
saturation mode at every right-hand side call (adequate for runs that stay clear of them;
the error tests use such runs).
"""

import numpy as np
from scipy.integrate import solve_ivp

from ompr_kinematics.core.servo_model import (N_INPUTS, N_STATES, continuous_matrices,
                                              output_rows)

from .plant_io import MODE_HOLD, N_AXES, N_LEGS
from .servo_bank import (MODE_BOTH_LIMITS, MODE_CURRENT_LIMIT, MODE_LINEAR,
                         MODE_VOLTAGE_LIMIT, N_MODES)

__all__ = ['ReferenceSolver']


class ReferenceSolver:
    """Integrate the plant's continuous model with solve_ivp, period by period.

    Construct from a ServoPlant that was reset (its constants, masses, options, state);
    `run(commands)` returns the true positions and velocities (K+1, 5) at the period ends.
    """

    def __init__(self, plant, rtol=1e-10, atol=1e-13, method='DOP853'):
        self.plant = plant
        self.rtol = rtol
        self.atol = atol
        self.method = method
        bank = plant.bank()
        self.n = N_AXES
        self.mats = [[continuous_matrices(c, bank.load_mass[a], bank.load_viscous[a],
                                          current_limited=bool(m & MODE_CURRENT_LIMIT),
                                          voltage_limited=bool(m & MODE_VOLTAGE_LIMIT))
                      for m in range(N_MODES)] for a, c in enumerate(plant.constants)]
        self.out_rows = [output_rows(c, False) for c in plant.constants]
        self.D = bank.load_mass[:N_LEGS].copy()
        self.b = bank.axis_damping.copy()
        self.kf = bank.force_constant.copy()
        self.R = bank.reflected_inertia[:N_LEGS].copy()
        self.current_limit = bank.current_limit
        self.pwm_limit = bank.pwm_limit
        states = bank.get_state()                       # (5, 7)
        self.x0 = states.reshape(-1).copy()
        self.r2 = plant._r2.copy()
        self.evaluations = 0

    def _rhs(self, t, X, u, dist):
        p = self.plant
        kin = p.kin
        X5 = X.reshape(N_AXES, N_STATES)
        L = X5[:N_LEGS, 0]
        Ld = X5[:N_LEGS, 1]
        i = X5[:, 5]
        self.r2 = np.asarray(kin.forward(L, self.r2), float)
        J = kin.jacobian(self.r2)
        r2dot = np.linalg.solve(J, Ld)
        Mq, Cq, Gq = kin.leg_space_terms(self.r2, r2dot)
        s = p.mass_scale
        Mq, Cq, Gq = Mq * s, Cq * s, Gq * s
        fc = np.tanh(X5[:, 1] / p.options.friction_velocity) * p.coulomb
        h = Cq @ Ld + Gq + fc[:N_LEGS] + dist[:N_LEGS]
        Mtot = Mq + np.diag(self.R)
        acc = np.linalg.solve(Mtot, self.kf[:N_LEGS] * i[:N_LEGS] - self.b[:N_LEGS] * Ld - h)
        F = np.empty(N_AXES)
        # F_ext such that the axis model (R + D) vdot = kf i - b v - F_ext gives acc
        F[:N_LEGS] = self.kf[:N_LEGS] * i[:N_LEGS] - self.b[:N_LEGS] * Ld - \
            (self.R + self.D) * acc
        F[N_LEGS:] = fc[N_LEGS:] + dist[N_LEGS:]
        dX = np.empty_like(X5)
        for a in range(N_AXES):
            ua = np.zeros(N_INPUTS)
            ua[0] = F[a]
            ua[1:4] = u[a]
            xu = np.concatenate([X5[a], ua])
            ic_row, uf_row, _ = self.out_rows[a]
            ic = ic_row @ xu
            mode = MODE_LINEAR
            if abs(ic) > self.current_limit[a]:
                mode = MODE_CURRENT_LIMIT
                ua[4] = np.copysign(self.current_limit[a], ic)
                upwm = p.constants[a].K_pl * (ua[4] - X5[a, 6]) + X5[a, 3]
            else:
                upwm = uf_row @ xu
            if abs(upwm) > self.pwm_limit[a]:
                mode = MODE_BOTH_LIMITS if mode == MODE_CURRENT_LIMIT else MODE_VOLTAGE_LIMIT
                ua[5] = np.copysign(self.pwm_limit[a], upwm)
            A, B = self.mats[a][mode]
            dX[a] = A @ X5[a] + B @ ua
        self.evaluations += 1
        return dX.reshape(-1)

    def run(self, commands, disturbances=None):
        """commands: a list of PlantCommand (mode RUN), one per period. disturbances: (K, 5)
        per-period load disturbances (default: the plant's constant disturbance_force).
        Returns (q (K+1, 5), qdot (K+1, 5))."""
        p = self.plant
        T = p.T
        X = self.x0.copy()
        qs = [X.reshape(N_AXES, N_STATES)[:, 0].copy()]
        vs = [X.reshape(N_AXES, N_STATES)[:, 1].copy()]
        for k, cmd in enumerate(commands):
            if cmd.mode == MODE_HOLD:
                raise ValueError('the reference solver integrates RUN commands only')
            u = np.zeros((N_AXES, 3))
            u[:, 0] = cmd.position_reference + (0.0 if cmd.compensation is None
                                                else cmd.compensation)
            if cmd.velocity_feedforward is not None:
                u[:, 1] = cmd.velocity_feedforward
            if cmd.torque_feedforward is not None:
                u[:, 2] = np.asarray(cmd.torque_feedforward) / self.kf
            dist = (np.asarray(p.options.disturbance_force, float) if disturbances is None
                    else np.asarray(disturbances[k], float))
            sol = solve_ivp(self._rhs, (k * T, (k + 1) * T), X, method=self.method,
                            rtol=self.rtol, atol=self.atol, args=(u, dist))
            if not sol.success:
                raise RuntimeError('solve_ivp failed at period %d: %s' % (k, sol.message))
            X = sol.y[:, -1].copy()
            qs.append(X.reshape(N_AXES, N_STATES)[:, 0].copy())
            vs.append(X.reshape(N_AXES, N_STATES)[:, 1].copy())
        return np.array(qs), np.array(vs)
