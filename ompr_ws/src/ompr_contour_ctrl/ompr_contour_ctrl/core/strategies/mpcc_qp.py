"""The quadratic program of the model predictive contouring controller (mpcc.py), in the
form OSQP solves: minimise 1/2 z^T P z + q^T z subject to l <= A z <= u.

Prediction model (one stage = `stage` s; the tool point per world axis, the speed loops
seen from their speed input as a first-order lag tau, assumption ST4; the path progress
theta measured in reference time, theta' = w):

    p' = v,   v' = (u - v) / tau,   theta' = w

discretised exactly over a stage (zero-order hold): with E = exp(-stage / tau),
a1 = tau (1 - E), b1 = stage - a1,

    p+ = p + a1 v + b1 u,   v+ = E v + (1 - E) u,   theta+ = theta + stage w.

Variables are deviations from the reference at the stage's time t_i (delta p = p - p_ref,
delta v = v - v_ref, delta theta = theta - t_i, delta u = u - (v_ref + tau a_ref),
delta w = w - 1), in the QP's units: micrometres, milliseconds, mm/s (so that OSQP's
tolerances mean something at the micrometre scale). The reference's own mismatch with the
model enters as the affine terms c_i of the equality constraints.

Cost per stage i = 1..N (Liniger, Domahidi, Morari, Optim. Control Appl. Methods 36(5),
628-647, 2015, eqs. 9-11, on a path parametrised by reference time): the path point at the
progress P(theta) is linearised at the previous solution's progress theta_bar,
P(theta) ~ P(theta_bar) + g (theta - theta_bar), g = dP/dtheta (the reference velocity),
and with d = p - P(theta) and the path's unit tangent t,

    e_l = t^T d (lag error),   e_c = (I - t t^T) d (contouring error, 2 components),
    J_i = |e_c|^2 + q_l e_l^2 + q_theta dtheta_i^2 + r_u |du_{i-1}|^2 + r_w dw_{i-1}^2

(the contouring weight is the unit). Bounds: |delta u| <= velocity_limit per axis,
0 <= w <= 2 (the progress never runs backwards).
"""

import math

import numpy as np
from scipy import sparse

NX, NU = 7, 4                   # delta p (3), delta v (3), delta theta; delta u (3), delta w
LENGTH = 1e-6                   # m per QP length unit (um)
TIME = 1e-3                     # s per QP time unit (ms) of the velocities
SPEED = LENGTH / TIME           # m/s per QP speed unit (mm/s)
PROGRESS = 1e-5                 # s of reference time per QP progress unit (10 us)
RATE = 1e-2                     # 1 (s/s) per QP progress-rate unit
# the weights' user units (1/ms^2 for the progress, 1 for its rate) in QP units
PROGRESS_WEIGHT_SCALE = (PROGRESS / 1e-3) ** 2
RATE_WEIGHT_SCALE = RATE ** 2


def stage_model(stage, tau):
    """(A, B) of one prediction stage in QP units (module docstring).

    Parameters
    ----------
    stage : float, s
    tau : float, s, the speed loops' time constant (> 0)

    Returns
    -------
    A : (7, 7) array, B : (7, 4) array
    """
    e = math.exp(-stage / tau)
    a1 = tau * (1.0 - e)
    b1 = stage - a1
    A = np.eye(NX)
    B = np.zeros((NX, NU))
    for j in range(3):
        A[j, 3 + j] = a1 / TIME
        B[j, j] = b1 / TIME
        A[3 + j, 3 + j] = e
        B[3 + j, j] = 1.0 - e
    B[6, 3] = stage * RATE / PROGRESS
    return A, B


def stage_coefficients(stage, tau):
    """(a1, b1, E) of the exact discretisation (s, s, 1)."""
    e = math.exp(-stage / tau)
    a1 = tau * (1.0 - e)
    return a1, stage - a1, e


class ContouringQp:
    """The MPCC's QP for a horizon of N stages, its sparsity fixed at construction.

    weights: dict with lag, progress, velocity, progress_rate (QP units, relative to the
    contouring error's 1 per um^2); velocity_limit in m/s; settings: OSQP's. Call
    `update(x0, tangent, g, r, c)` each period, then `solve()`.
    """

    def __init__(self, horizon, stage, tau, weights, velocity_limit, settings):
        self.N = int(horizon)
        self.stage, self.tau = float(stage), float(tau)
        self.weights = dict(weights)
        self.A_model, self.B_model = stage_model(self.stage, self.tau)
        self.n = (self.N + 1) * NX + self.N * NU
        self._build_pattern()
        self._build_constraints(velocity_limit)
        self.settings = dict(settings)
        self.solver = None

    # -- structure -------------------------------------------------------------------
    def x_index(self, i, j):
        return i * NX + j

    def u_index(self, i, j):
        return (self.N + 1) * NX + i * NU + j

    def _build_pattern(self):
        """The upper triangle of P: per state stage the (delta p, delta theta) block (the
        pattern of a general tangent), per input stage the diagonal."""
        rows, cols = [], []
        block = (0, 1, 2, 6)
        for i in range(1, self.N + 1):
            for a in range(4):
                for b in range(a, 4):
                    rows.append(self.x_index(i, block[a]))
                    cols.append(self.x_index(i, block[b]))
        for i in range(self.N):
            for j in range(NU):
                rows.append(self.u_index(i, j))
                cols.append(self.u_index(i, j))
        rows, cols = np.array(rows), np.array(cols)
        order = np.lexsort((rows, cols))              # CSC order: by column, then row
        self._order = order
        self._P_rows, self._P_cols = rows[order], cols[order]
        r = self.weights
        self._input_diagonal = np.tile(2.0 * np.array([r['velocity']] * 3
                                                       + [r['progress_rate']]), self.N)
        self._block_upper = [(a, b) for a in range(4) for b in range(a, 4)]

    def _build_constraints(self, velocity_limit):
        """A (constant): x_0 = x_meas, x_{i+1} - A x_i - B u_i = c_i, bounds on u."""
        N, A, B = self.N, self.A_model, self.B_model
        blocks = sparse.lil_matrix(((N + 1) * NX + N * NU, self.n))
        for j in range(NX):
            blocks[j, self.x_index(0, j)] = 1.0
        for i in range(N):
            r0 = (i + 1) * NX
            for a in range(NX):
                blocks[r0 + a, self.x_index(i + 1, a)] = 1.0
                for b in range(NX):
                    if A[a, b] != 0.0:
                        blocks[r0 + a, self.x_index(i, b)] = -A[a, b]
                for b in range(NU):
                    if B[a, b] != 0.0:
                        blocks[r0 + a, self.u_index(i, b)] = -B[a, b]
        r0 = (N + 1) * NX
        for i in range(N):
            for j in range(NU):
                blocks[r0 + i * NU + j, self.u_index(i, j)] = 1.0
        self.A = blocks.tocsc()
        limit = velocity_limit / SPEED
        self._u_low = np.tile([-limit, -limit, -limit, -1.0 / RATE], N)    # w >= 0
        self._u_high = np.tile([limit, limit, limit, 1.0 / RATE], N)       # w <= 2
        self.l = np.concatenate([np.zeros((N + 1) * NX), self._u_low])
        self.u = np.concatenate([np.zeros((N + 1) * NX), self._u_high])

    # -- per period ------------------------------------------------------------------
    def update(self, x0, tangent, g, r, c):
        """The period's data (QP units).

        x0 : (7,) the measured deviation state; tangent : (N, 3) unit tangents at the
        stages 1..N; g : (N, 3) dP/dtheta there (um per progress unit); r : (N, 3) the
        offset of
        the linearisation, d = delta p - g delta theta - r (um); c : (N, 7) the affine
        terms of the model's stages 0..N-1.
        """
        w = self.weights
        N = self.N
        # W = I + (q_l - 1) t t^T  (contouring weight 1, lag weight q_l)
        W = np.eye(3)[None] + (w['lag'] - 1.0) * tangent[:, :, None] * tangent[:, None, :]
        Wg = np.einsum('nij,nj->ni', W, g)
        H = np.empty((N, 4, 4))
        H[:, :3, :3] = W
        H[:, :3, 3] = -Wg
        H[:, 3, :3] = -Wg
        H[:, 3, 3] = np.einsum('ni,ni->n', g, Wg) + w['progress']
        H *= 2.0
        data = np.concatenate([H[:, a, b] for a, b in self._block_upper])
        # data laid out as the pattern: stage-major in _build_pattern, a/b-major here
        data = data.reshape(len(self._block_upper), N).T.reshape(-1)
        self.P_data = np.concatenate([data, self._input_diagonal])[self._order]
        Wr = np.einsum('nij,nj->ni', W, r)
        q = np.zeros(self.n)
        states = q[NX:(N + 1) * NX].reshape(N, NX)
        states[:, :3] = -2.0 * Wr
        states[:, 6] = 2.0 * np.einsum('ni,ni->n', g, Wr)
        self.q = q
        self.l[:NX] = x0
        self.u[:NX] = x0
        self.l[NX:(N + 1) * NX] = c.reshape(-1)
        self.u[NX:(N + 1) * NX] = c.reshape(-1)

    def P(self):
        """P (upper triangle, CSC) of the current data."""
        return sparse.csc_matrix((self.P_data, (self._P_rows, self._P_cols)),
                                 shape=(self.n, self.n))

    def solve(self):
        """OSQP on the current data, warm-started from the previous solution (the solver
        keeps its factorisation's pattern; P's values are updated in place).

        Returns (x, status_val, iterations): the solution (QP units), OSQP's status
        (1 solved, 2 solved inaccurately) and its iteration count. The per-period calls
        go to the extension's solver object (osqp.OSQP._solver: update_data_vec,
        update_data_mat, solve), which the Python wrapper's update() and solve() call
        too, without the wrapper's result objects (~100 us a period)."""
        import osqp
        if self.solver is None:
            self.solver = osqp.OSQP()
            self.solver.setup(self.P(), self.q, self.A, self.l, self.u, verbose=False,
                              warm_starting=True, **self.settings)
        else:
            ext = self.solver._solver
            ext.update_data_vec(q=self.q, l=self.l, u=self.u)
            ext.update_data_mat(P_x=self.P_data, P_i=None, A_x=None, A_i=None)
        ext = self.solver._solver
        ext.solve()
        info = ext.info
        return ext.solution.x, info.status_val, info.iter

    def dense_solution(self):
        """The equality-constrained QP solved by a dense KKT system (numpy), ignoring the
        bounds on u: the independent check of solve() when no bound is active."""
        P = self.P().toarray()
        P = P + np.triu(P, 1).T
        N = self.N
        m_eq = (N + 1) * NX
        A_eq = self.A.toarray()[:m_eq]
        b = self.l[:m_eq]
        kkt = np.block([[P, A_eq.T], [A_eq, np.zeros((m_eq, m_eq))]])
        rhs = np.concatenate([-self.q, b])
        return np.linalg.solve(kkt, rhs)[:self.n]
