"""Model predictive contouring control (strategy `mpcc`).

Lam, D., Manzie, C., Good, M.: Model predictive contouring control. 49th IEEE Conference
on Decision and Control, 6137-6142 (2010), for machine-tool axes; the linearised
contouring and lag errors and the path progress as a state as in Liniger, A., Domahidi,
A., Morari, M.: Optimization-based autonomous racing of 1:43 scale RC cars. Optimal
Control Applications and Methods 36(5), 628-647 (2015). Every control period a QP
(mpcc_qp.py) over a horizon of N stages trades the contouring error (weight 1) against
the lag error, the progress's deviation from the planned time law and the commands, and
the first stage's command is applied (receding horizon). The QP is solved by OSQP,
warm-started from the previous period's solution.

On this robot (docs/strategies.md, assumption ST4): the controller plans the tool point S
in the world frame; its model of the machine is the legs' speed loops seen from their
speed inputs (a first-order lag tau per world axis, from the servo constants: tau =
(eta J n^2 + M_q,ii) / (K_pv eta n K_T), about 2.6 ms); the legs' position inputs are set
to their measured positions (the drives' position loops add nothing, the MPCC closes the
position loop itself at the control rate), their speed inputs to qdot_ref + J_e (u - v_ref)
with u the planned tool velocity command; the heads keep their three-loop servo with speed
feedforward, their error enters the measured tool deviation (eq. 37). The inverse-dynamics
feedforward of eq. (25) is added (torque_feedforward).

The QP is solved every `solve_every` periods; in between the first stage's command is held
(the model's zero-order hold over a stage, so solve_every <= prediction_step).
"""

import time

import numpy as np
from scipy import linalg

from ..stability import StabilityError
from .base import Parameter, Strategy
from .mpcc_qp import (LENGTH, NU, NX, PROGRESS, PROGRESS_WEIGHT_SCALE, RATE,
                      RATE_WEIGHT_SCALE, SPEED, ContouringQp, stage_coefficients,
                      stage_model)


class ModelPredictiveContouring(Strategy):
    """MPCC with OSQP (module docstring)."""

    summary = 'model predictive contouring control (a QP with OSQP every period)'
    citation = ('Lam, Manzie, Good: Model predictive contouring control. IEEE CDC 2010; '
                'Liniger, Domahidi, Morari: Optimization-based autonomous racing of 1:43 '
                'scale RC cars. Optim. Control Appl. Methods 36(5), 2015')
    parameters = (
        Parameter('horizon', 10, 'prediction stages N', 'stages', 'int', 2, 200),
        Parameter('prediction_step', 4, 'control periods per prediction stage', 'periods',
                  'int', 1, 100),
        Parameter('lag_weight', 0.1, 'q_l: the lag error\'s weight (the contouring '
                  'error\'s is 1 per um^2)', '1/um^2', minimum=0.0, maximum=1e6),
        Parameter('progress_weight', 100.0, 'q_theta: the progress\'s deviation from the '
                  'planned time law', '1/ms^2', minimum=0.0, maximum=1e9),
        Parameter('velocity_weight', 40.0, 'r_u: the tool velocity command\'s deviation '
                  'from the reference\'s', '1/(mm/s)^2', minimum=1e-9, maximum=1e9),
        Parameter('progress_rate_weight', 2e5, 'r_w: the progress rate\'s deviation from '
                  'the time law\'s 1', '1', minimum=1e-9, maximum=1e12),
        Parameter('velocity_limit', 0.05, 'bound on the velocity command\'s deviation per '
                  'world axis', 'm/s', minimum=1e-6, maximum=1.0),
        Parameter('speed_lag', 0.0, 'tau of the model (0: from the servo constants)', 's',
                  minimum=0.0, maximum=1.0),
        Parameter('torque_feedforward', True, 'add the inverse dynamics of eq. (25)',
                  kind='bool'),
        Parameter('solve_every', 1, 'periods between QP solves (the first stage\'s '
                  'command is held in between)', 'periods', 'int', 1, 100),
        Parameter('tolerance', 1e-5, 'OSQP eps_abs and eps_rel (QP units; the polished '
                  'solution is the exact one of its active set)', '1', minimum=1e-12,
                  maximum=1e-2),
        Parameter('max_iterations', 4000, 'OSQP iterations per solve', '1', 'int', 10,
                  1000000),
    )

    def __init__(self, context):
        super().__init__(context)
        p = self.parameters
        if p['solve_every'] > p['prediction_step']:
            raise ValueError('strategy_parameters.%s.solve_every (%d) must not exceed '
                             'prediction_step (%d): the held command is the first stage\'s'
                             % (self.name, p['solve_every'], p['prediction_step']))
        self.control_period = context.period
        self.stage = p["prediction_step"] * self.control_period
        self.tau = p['speed_lag'] or speed_lag(context)
        self.qp = ContouringQp(
            p['horizon'], self.stage, self.tau,
            {'lag': p['lag_weight'], 'progress': p['progress_weight'] * PROGRESS_WEIGHT_SCALE,
             'velocity': p['velocity_weight'],
             'progress_rate': p['progress_rate_weight'] * RATE_WEIGHT_SCALE},
            p['velocity_limit'],
            {'eps_abs': p['tolerance'], 'eps_rel': p['tolerance'], 'polishing': True,
             'max_iter': p['max_iterations'], 'check_termination': 5})
        self.a1, self.b1, self.decay = stage_coefficients(self.stage, self.tau)
        self._tables(context.tables)
        self.solve_times = []
        self.reset()

    def _tables(self, controller):
        """The reference on the control grid t_j = j T, j = 0 .. J (the stages of every
        period's horizon lie on it): tool position, velocity, acceleration, the unit
        tangents, the weight matrices' t t^T and the model's affine terms c_j of the stage
        from t_j to t_j + stage (QP units)."""
        m, N = self.parameters['prediction_step'], self.parameters['horizon']
        reference = self.context.reference
        steps = int(np.ceil((reference.time[-1] - reference.time[0]) / self.control_period))
        J = max(steps, 0) + (N + 1) * m + 1
        times = reference.time[0] + np.arange(J) * self.control_period
        self._tool = controller.tool_reference()
        p, v, a = self._tool.evaluate_many(times)
        u_ref = v + self.tau * a
        self._v, self._a = v, a
        c = np.zeros((J, NX))
        c[:J - m, :3] = (p[:-m] + self.a1 * v[:-m] + self.b1 * u_ref[:-m] - p[m:]) / LENGTH
        c[:J - m, 3:6] = (self.decay * v[:-m] + (1.0 - self.decay) * u_ref[:-m]
                          - v[m:]) / SPEED
        self._c = c
        self._tangent = _tangents(controller.samples, times)
        self._t0 = float(reference.time[0])
        self._stride = m
        self._stages = np.arange(N + 1) * m

    def reset(self):
        self.theta = 0.0                      # s: progress - planned time, at this period
        self.plan_theta = None                # QP units, the previous plan's delta theta
        self.held = None                      # (delta u (3) m/s, delta w) of the last solve
        self.since_solve = 0
        self.solve_times = []
        if self.qp.solver is not None:
            self.qp.solver = None

    # -- start-up check ---------------------------------------------------------------
    def check_stability(self):
        """The unconstrained receding-horizon law on its own model, applied every control
        period: spectral radius of A_T + B_T K < 1 (K: the first stage's input per
        initial state, from the QP's KKT system) at five reference samples."""
        task = self.context.reference.task
        idx = np.linspace(0, task.sample_count - 1, 5).astype(int)
        A_T, B_T = stage_model(self.control_period, self.tau)
        worst = 0.0
        for i in idx:
            gain = self.feedback_gain(float(task.time[i]))
            radius = float(np.max(np.abs(np.linalg.eigvals(A_T + B_T @ gain))))
            worst = max(worst, radius)
            if not radius < 1.0:
                raise StabilityError(
                    'strategy %r is unstable on its own model with the parameters %s: '
                    'strategy_parameters.%s (horizon %d, prediction_step %d, weights %s): '
                    'the closed loop at t = %.3f s has spectral radius %.6g >= 1'
                    % (self.name, self.context.source, self.name, self.qp.N,
                       self.parameters['prediction_step'], self.qp.weights,
                       task.time[i], radius), strategy=self.name,
                    gain_set='%s: strategy_parameters.%s' % (self.context.source, self.name),
                    time=float(task.time[i]), spectral_radius=radius)
        return {'spectral_radius': worst, 'speed_lag_s': self.tau}

    def feedback_gain(self, t):
        """K (4, 7): the unconstrained QP's first input per unit initial state at time t
        (QP units), from its KKT system with the reference's data at t."""
        self._update_qp(t, np.zeros(NX))
        qp = self.qp
        P = qp.P().toarray()
        P = P + np.triu(P, 1).T
        m_eq = (qp.N + 1) * NX
        A_eq = qp.A.toarray()[:m_eq]
        kkt = np.block([[P, A_eq.T], [A_eq, np.zeros((m_eq, m_eq))]])
        rhs = np.zeros((qp.n + m_eq, NX))
        rhs[qp.n:qp.n + NX] = np.eye(NX)                 # x_0 = e_j, zero affine terms
        z = linalg.solve(kkt, rhs)[:qp.n]
        u0 = qp.u_index(0, 0)
        return z[u0:u0 + NU]

    # -- per period -------------------------------------------------------------------
    def _update_qp(self, t, x0):
        """The QP's data at period time t from the reference tables over the horizon."""
        j = int(round((t - self._t0) / self.control_period))
        rows = np.clip(j + self._stages, 0, self._c.shape[0] - 1)
        v, a = self._v[rows[1:]], self._a[rows[1:]]
        theta_bar = np.zeros(self.qp.N) if self.plan_theta is None else self.plan_theta
        dtheta = (theta_bar * PROGRESS)[:, None]                   # s
        g = v + a * dtheta                                         # dP/dtheta at theta_bar
        r = -0.5 * a * dtheta ** 2                                 # P(theta_bar) - p_ref - g dtheta
        self.qp.update(x0, self._tangent[rows[1:]], g * (PROGRESS / LENGTH), r / LENGTH,
                       self._c[rows[:-1]])

    def step(self, sample, measured, command):
        t = sample.time
        j_e = sample.error_jacobian
        if self.held is None or self.since_solve >= self.parameters['solve_every']:
            j_e_inv, j_heads = sample.error_jacobian_inverse, sample.head_jacobian
            qdot, qdot_ref = measured.joint_velocity, sample.joint_velocity
            velocity_error = j_e_inv @ (qdot[:3] - qdot_ref[:3]) + \
                j_heads @ (qdot[3:] - qdot_ref[3:])               # eq. (37), rates
            x0 = np.concatenate([measured.tracking_error_world / LENGTH,
                                 velocity_error / SPEED, [self.theta / PROGRESS]])
            self._update_qp(t, x0)
            started = time.perf_counter()
            z, status, iterations = self.qp.solve()
            self.solve_times.append(time.perf_counter() - started)
            if status not in (1, 2):                        # solved, solved inaccurately
                raise RuntimeError('OSQP status %d after %d iterations' % (status, iterations))
            u0 = self.qp.u_index(0, 0)
            self.held = (z[u0:u0 + 3] * SPEED, float(z[u0 + 3]) * RATE)
            thetas = z[6:(self.qp.N + 1) * NX:NX]                  # stages 0..N
            shift = self.control_period / self.stage
            self.plan_theta = np.interp(np.arange(1, self.qp.N + 1) + shift,
                                        np.arange(self.qp.N + 1), thetas)
            self.since_solve = 0
        du, dw = self.held
        self.since_solve += 1
        self.theta += self.control_period * dw
        a_now = self._a[min(max(int(round((t - self._t0) / self.control_period)), 0),
                            self._a.shape[0] - 1)]
        command.compensation[:3] = -measured.leg_tracking_error   # position loops neutral
        command.velocity_feedforward[:3] = sample.joint_velocity[:3] + \
            j_e @ (self.tau * a_now + du)
        command.compensation_world[:] = measured.tracking_error_world
        if self.parameters['torque_feedforward']:
            command.torque_feedforward[:3] = sample.dynamic_force


def speed_lag(context):
    """tau (s) of the legs' speed loops seen from their speed input: the load
    (eta J n^2 + M_q,ii at the first reference pose) over the speed loop gain
    K_pv eta n K_T, averaged over the three legs."""
    model, robot = context.model, context.robot
    r2 = context.reference.platform_position[:1]
    m_q, _, _ = robot.dynamics.leg_space_terms(r2, np.zeros((1, 3)))
    m_q = np.asarray(m_q).reshape(-1, 3, 3)[0]
    taus = []
    for i in range(3):
        c = model.servo[i]
        mass = c.efficiency * c.J * c.transmission ** 2 + m_q[i, i]
        taus.append(mass / (c.K_pv * c.force_constant))
    return float(np.mean(taus))


def _tangents(frames, times):
    """Unit path tangents (n, 3) at many times: the Frenet table's t column (R_F's first
    column, entries 0, 3, 6 of the row-major 3x3) interpolated and normalised."""
    v = frames.values
    x = np.clip((np.asarray(times) - frames.t0) / frames.h, 0.0, frames.segments)
    i = np.minimum(x.astype(int), max(frames.segments - 1, 0))
    s = (x - i)[:, None]
    rows = v[i] + s * (v[np.minimum(i + 1, frames.segments)] - v[i])
    t = rows[:, [0, 3, 6]]
    return t / np.linalg.norm(t, axis=1)[:, None]
