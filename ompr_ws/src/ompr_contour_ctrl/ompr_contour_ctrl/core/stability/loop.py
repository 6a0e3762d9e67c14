"""The cross-coupled loop of Fig. 7 linearised along a path: at a reference sample, the
three leg servo loops coupled through the leg-space dynamics of eq. (25) linearised there
(M_q, dtau/dLdot, dtau/dL), discretised exactly over the control period T with the command
held (ZOH); the contour error map of eqs. (37)-(39) (J_e^-1, R_F^T, the estimator linearised
at zero error, numerically from the controller's own estimator); the discrete G_c PID of
cross_coupling.py at T; the compensation map R_F, J_e of eqs. (42)-(43) back to the
position-loop inputs (`LoopModel`, `loop_model`). Pure numpy/scipy.

Frames and units: leg space in m (legs l1..l3), task errors in the world frame (m) and in the
Frenet frame (t, n, b) of the reference sample.
"""

from dataclasses import dataclass
from typing import Optional

import numpy as np

from ompr_kinematics.core.robot import OmprRobot
from ompr_kinematics.core.servo_model import (INPUT, N_STATES, STATE, continuous_matrices,
                                              discretise)

from ..contour_error import osculating_circle, tangential
from ..cross_coupling import CrossCouplingController

__all__ = ['N_LEGS', 'linearise_leg_dynamics', 'leg_plant', 'cross_coupling_state_space',
           'error_map_jacobian', 'LoopModel', 'sample_indices', 'loop_model']

N_LEGS = 3
_FD_ERROR = 1e-7            # m, central-difference step of the estimator linearisation
_FD_POSITION = 1e-6         # m, central-difference step of the dynamics in r2
_FD_VELOCITY = 1e-4         # m/s, central-difference step of the dynamics in Ldot


# ------------------------------------------------------------------------------------------
# The three coupled leg loops, linearised along the reference (eq. 25)
# ------------------------------------------------------------------------------------------

def linearise_leg_dynamics(robot: OmprRobot, r2: np.ndarray, leg_velocity: np.ndarray,
                           leg_acceleration: np.ndarray):
    """Leg-space dynamics of eq. (25) linearised at reference samples.

    tau(L, Ldot, Lddot) = M_q Lddot + C_q Ldot + G_q with r2 = r2(L), r2dot = J^-1 Ldot;
    D = dtau/dLdot and K = dtau/dL by central differences (r2 steps mapped by J^-1:
    dL = J dr2), vectorised over the S samples.

    Parameters
    ----------
    robot : OmprRobot
        Its parallel module and dynamics (ompr_kinematics).
    r2 : (S, 3) array, m, fixed frame O1
        The platform position O2 at each sample.
    leg_velocity, leg_acceleration : (S, 3) arrays, m/s and m/s^2
        Ldot and Lddot of the three legs.

    Returns
    -------
    M, D, K : (S, 3, 3) arrays
        M_q (kg), dtau/dLdot (N s/m), dtau/dL (N/m).
    """
    r2 = np.atleast_2d(np.asarray(r2, float))
    v = np.atleast_2d(np.asarray(leg_velocity, float))
    a = np.atleast_2d(np.asarray(leg_acceleration, float))
    S = r2.shape[0]
    par, dyn = robot.parallel, robot.dynamics
    # 13 evaluations per sample: nominal, +-r2_j, +-Ldot_j
    R = np.repeat(r2[:, None, :], 13, axis=1)
    V = np.repeat(v[:, None, :], 13, axis=1)
    for j in range(3):
        R[:, 1 + 2 * j, j] += _FD_POSITION
        R[:, 2 + 2 * j, j] -= _FD_POSITION
        V[:, 7 + 2 * j, j] += _FD_VELOCITY
        V[:, 8 + 2 * j, j] -= _FD_VELOCITY
    Rf, Vf = R.reshape(-1, 3), V.reshape(-1, 3)
    Af = np.repeat(a[:, None, :], 13, axis=1).reshape(-1, 3)
    J = np.asarray(par.jacobian(Rf)).reshape(-1, 3, 3)
    r2dot = np.linalg.solve(J, Vf[..., None])[..., 0]
    Mq, Cq, Gq = dyn.leg_space_terms(Rf, r2dot)
    tau = (np.einsum('nij,nj->ni', Mq, Af) + np.einsum('nij,nj->ni', Cq, Vf)
           + Gq).reshape(S, 13, 3)
    dtau_dr2 = np.stack([(tau[:, 1 + 2 * j] - tau[:, 2 + 2 * j]) / (2 * _FD_POSITION)
                         for j in range(3)], axis=-1)
    D = np.stack([(tau[:, 7 + 2 * j] - tau[:, 8 + 2 * j]) / (2 * _FD_VELOCITY)
                  for j in range(3)], axis=-1)
    J0 = J.reshape(S, 13, 3, 3)[:, 0]
    K = dtau_dr2 @ np.linalg.inv(J0)                     # dtau/dL = dtau/dr2 dr2/dL
    M = Mq.reshape(S, 13, 3, 3)[:, 0]
    return M, D, K


def leg_plant(constants, mass_matrix: np.ndarray, damping_matrix: np.ndarray = None,
              stiffness_matrix: np.ndarray = None):
    """Continuous state space of the three leg servo loops coupled through the leg dynamics.

    Each axis is the plant's Fig. 8 cascade (continuous_matrices, axis-major state order:
    axis a's STATE_NAMES at 7a..7a+6); its velocity row is replaced by the coupled mechanics
        (M_q + R) Lddot = K_F i - b Ldot - D dLdot - K dL
    (R = diag(eta J n^2), b = eta B_1 n^2 + viscous friction, K_F = eta n K_T; D, K the
    linearised dtau/dLdot, dtau/dL; Coulomb friction left out, S4).

    Parameters
    ----------
    constants : sequence of 3 ServoAxisParams
        The legs' drives.
    mass_matrix : (3, 3) array, kg
        M_q at the sample.
    damping_matrix, stiffness_matrix : (3, 3) arrays, optional
        D (N s/m) and K (N/m) of linearise_leg_dynamics (default zero).

    Returns
    -------
    A : (21, 21) array, 1/s
    B : (21, 3) array
        From the position-loop inputs r (m).
    C : (3, 21) array
        To the leg positions (m).
    """
    n = N_LEGS
    ns = N_STATES * n
    A = np.zeros((ns, ns))
    B = np.zeros((ns, n))
    C = np.zeros((n, ns))
    Mq = np.asarray(mass_matrix, float)
    Dq = np.zeros((n, n)) if damping_matrix is None else np.asarray(damping_matrix, float)
    Kq = np.zeros((n, n)) if stiffness_matrix is None else np.asarray(stiffness_matrix, float)
    refl = np.array([c.reflected_inertia for c in constants])
    kf = np.array([c.force_constant for c in constants])
    damp = np.array([c.reflected_damping + c.viscous_friction for c in constants])
    Minv = np.linalg.inv(Mq + np.diag(refl))
    for a, c in enumerate(constants):
        Aa, Ba = continuous_matrices(c, Mq[a, a], c.viscous_friction)
        s = slice(N_STATES * a, N_STATES * (a + 1))
        A[s, s] = Aa
        B[s, a] = Ba[:, INPUT.r]
        C[a, N_STATES * a + STATE.q] = 1.0
    vrows = [N_STATES * a + STATE.v for a in range(n)]
    for a in range(n):
        A[vrows[a], :] = 0.0
    for a in range(n):
        for b in range(n):
            A[vrows[a], N_STATES * b + STATE.i] += Minv[a, b] * kf[b]
            A[vrows[a], N_STATES * b + STATE.v] -= Minv[a, b] * damp[b]
            for j in range(n):
                A[vrows[a], N_STATES * j + STATE.v] -= Minv[a, b] * Dq[b, j]
                A[vrows[a], N_STATES * j + STATE.q] -= Minv[a, b] * Kq[b, j]
    for a in range(n):
        A[N_STATES * a + STATE.q, :] = 0.0
        A[N_STATES * a + STATE.q, vrows[a]] = 1.0
    return A, B, C


# ------------------------------------------------------------------------------------------
# G_c and the contour error map
# ------------------------------------------------------------------------------------------

def cross_coupling_state_space(controller, discrete: bool = True, components=(0, 1, 2)):
    """G_c of cross_coupling.py as a state space over the 3 Frenet components (no clamp).

    `components`: the Frenet components the linearised loop drives; the others get no
    states and zero output (their input is identically zero, so their integrators would
    be uncontrollable marginal modes at z = 1, S3).

    Discrete (the controller's backward-Euler update at its period T), per component with
    the states that are not identically zero: integral i (if ki != 0), filtered derivative d
    and the previous error e (if kd != 0):
        i+ = i + ki T e,   d+ = a d + g (e - e_prev),   e_prev+ = e,
        eps_c = kp e + i+ + d+ = (kp + ki T + g) e + i + a d - g e_prev,
        a = tf / (tf + T), g = kd / (tf + T).
    Continuous: kp + ki / s + kd s / (tf s + 1) (tf = 0 with kd != 0 uses tf = T).

    Parameters
    ----------
    controller : CrossCouplingController
        Its gains kp, ki, kd (3,), derivative filter time tf (s) and period T (s).
    discrete : bool
        The discrete update at T (True) or the continuous PID.
    components : tuple of int
        The Frenet components (0 t, 1 n, 2 b) the loop drives.

    Returns
    -------
    Ac, Bc, Cc, Dc : arrays (nc, nc), (nc, 3), (3, nc), (3, 3)
        From the contour error eps (m, Frenet frame) to the compensation eps_c (m).
    """
    kp, ki, kd = controller.kp, controller.ki, controller.kd
    T, tf = controller.period, controller.tf
    blocks = []                          # per component: list of (A, B, C) parts, D
    for k in range(3):
        parts, D = [], 0.0
        if k in components:
            D = kp[k]
            if ki[k] != 0.0:
                if discrete:
                    parts.append(([[1.0]], [ki[k] * T], [1.0]))
                    D += ki[k] * T
                else:
                    parts.append(([[0.0]], [ki[k]], [1.0]))
            if kd[k] != 0.0:
                if discrete:
                    a, g = tf / (tf + T), kd[k] / (tf + T)
                    parts.append(([[a, -g], [0.0, 0.0]], [g, 1.0], [a, -g]))
                    D += g
                else:
                    tau = tf if tf > 0.0 else T
                    parts.append(([[-1.0 / tau]], [1.0 / tau], [-kd[k] / tau]))
                    D += kd[k] / tau
        blocks.append((parts, D))
    nc = sum(len(B) for parts, _ in blocks for _, B, _ in parts)
    Ac = np.zeros((nc, nc))
    Bc = np.zeros((nc, 3))
    Cc = np.zeros((3, nc))
    Dc = np.zeros((3, 3))
    o = 0
    for k, (parts, D) in enumerate(blocks):
        for A, B, C in parts:
            m = len(B)
            Ac[o:o + m, o:o + m] = A
            Bc[o:o + m, k] = B
            Cc[k, o:o + m] = C
            o += m
        Dc[k, k] = D
    return Ac, Bc, Cc, Dc


def error_map_jacobian(estimator: str, curvature_radius: float,
                       operating_error: np.ndarray = None) -> np.ndarray:
    """d eps / d E_F (3x3) of the contour error estimator (eqs. 35/39) at a Frenet
    deviation E_F (default zero), by central differences of the controller's own function.
    At zero error both estimators give diag(0, -1, -1) for any rho (S3).

    Parameters
    ----------
    estimator : str
        'osculating_circle' (eq. 35) or 'tangential'.
    curvature_radius : float, m
        rho of the reference sample.
    operating_error : (3,) array, m, Frenet frame, optional
        The deviation E_F to linearise at.

    Returns
    -------
    (3, 3) array
        d eps / d E_F (dimensionless).
    """
    e0 = np.zeros(3) if operating_error is None else np.asarray(operating_error, float)
    out = np.zeros((3, 3))
    for j in range(3):
        d = np.zeros(3)
        d[j] = _FD_ERROR
        pair = np.stack([e0 + d, e0 - d])
        if estimator == 'osculating_circle':
            eps = osculating_circle(pair, np.array([curvature_radius] * 2))
        elif estimator == 'tangential':
            eps = tangential(pair)
        else:
            raise ValueError('unknown estimator %r' % estimator)
        out[:, j] = (eps[0] - eps[1]) / (2 * _FD_ERROR)
    out[np.abs(out) < 1e-6] = 0.0          # difference noise (true entries are 1 or k E)
    return out


# ------------------------------------------------------------------------------------------
# The cross-coupled loop at one reference sample
# ------------------------------------------------------------------------------------------

@dataclass
class LoopModel:
    """The linearised Fig. 7 loop at one reference sample (legs only).

    Continuous plant (A, B, C): r (3, position-loop inputs) -> q (3, leg positions);
    discrete plant (Phi, Gamma) over T (ZOH). Error map Ke = Keps R_F^T J_e^-1 (eps per leg
    deviation q - q_ref), compensation map Mx = J_e R_F (u_q per eps_c). G_c discrete
    (Ac, Bc, Cc, Dc) and continuous (Acc, Bcc, Ccc, Dcc); None without cross-coupling.
    `delay` whole control periods between the measurement and the command (0: lock-step).
    """

    index: int
    time: float
    period: float
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    Phi: np.ndarray
    Gamma: np.ndarray
    Ke: Optional[np.ndarray] = None
    Mx: Optional[np.ndarray] = None
    gc_discrete: Optional[tuple] = None
    gc_continuous: Optional[tuple] = None
    delay: int = 0

    @property
    def cross_coupling(self):
        return self.gc_discrete is not None

    # -- open loop broken at the compensation input u_q ------------------------------------
    def open_loop_discrete(self):
        """(Ao, Bo, Co): u_in (3) -> u_out (3) = compensation the loop produces; the closed
        loop is u_in = u_out, i.e. L = -Co (zI - Ao)^-1 Bo with negative feedback."""
        n = self.Phi.shape[0]
        Ac, Bc, Cc, Dc = self.gc_discrete
        nc = Ac.shape[0]
        d = self.delay
        nd = 3 * d
        N = n + nd + nc
        Ao = np.zeros((N, N))
        Bo = np.zeros((N, 3))
        Co = np.zeros((3, N))
        Ao[:n, :n] = self.Phi
        Bo[:n] = self.Gamma
        # measured leg positions y_k = C x_{k-d} (shift register of d samples)
        if d:
            Ao[n:n + 3, :n] = self.C
            for j in range(1, d):
                Ao[n + 3 * j:n + 3 * (j + 1), n + 3 * (j - 1):n + 3 * j] = np.eye(3)
            ymap = np.zeros((3, N))
            ymap[:, n + 3 * (d - 1):n + 3 * d] = np.eye(3)
        else:
            ymap = np.zeros((3, N))
            ymap[:, :n] = self.C
        eps = self.Ke @ ymap                                  # eps_k per state
        Ao[n + nd:, :] += Bc @ eps
        Ao[n + nd:, n + nd:] += Ac
        Co[:, :] = self.Mx @ (Dc @ eps)
        Co[:, n + nd:] += self.Mx @ Cc
        return Ao, Bo, Co

    def closed_loop_discrete(self, gain=1.0):
        """x[k+1] = A_cl x[k] of the sampled loop, with the compensation scaled by `gain`."""
        if not self.cross_coupling:
            return self.Phi.copy()
        Ao, Bo, Co = self.open_loop_discrete()
        return Ao + gain * Bo @ Co

    def closed_loop_continuous(self):
        """The continuous counterpart: continuous plant, G_c as a continuous PID, no sampling
        (and no delay)."""
        if not self.cross_coupling:
            return self.A.copy()
        Ac, Bc, Cc, Dc = self.gc_continuous
        n, nc = self.A.shape[0], Ac.shape[0]
        Acl = np.zeros((n + nc, n + nc))
        KeC = self.Ke @ self.C
        Acl[:n, :n] = self.A + self.B @ self.Mx @ Dc @ KeC
        Acl[:n, n:] = self.B @ self.Mx @ Cc
        Acl[n:, :n] = Bc @ KeC
        Acl[n:, n:] = Ac
        return Acl

    def loop_response(self, w):
        """L(e^{jwT}) (F, 3, 3) at the compensation input, negative-feedback convention."""
        w = np.asarray(w, float)
        z = np.exp(1j * w * self.period)
        n = self.Phi.shape[0]
        eye = np.eye(n)
        X = np.linalg.solve(z[:, None, None] * eye - self.Phi, np.broadcast_to(
            self.Gamma, (z.size,) + self.Gamma.shape))
        P = self.C @ X                                        # (F, 3, 3)
        if self.delay:
            P = P * (z ** -self.delay)[:, None, None]
        Ac, Bc, Cc, Dc = self.gc_discrete
        nc = Ac.shape[0]
        if nc:
            Y = np.linalg.solve(z[:, None, None] * np.eye(nc) - Ac,
                                np.broadcast_to(Bc, (z.size,) + Bc.shape))
            G = Cc @ Y + Dc
        else:
            G = np.broadcast_to(Dc, (z.size, 3, 3))
        return -(self.Mx @ G @ self.Ke @ P)


def _error_jacobians(robot, config, q):
    if config.error_point == 'tool':
        return robot.error_jacobian(q)
    return robot.paper_error_jacobian(q, world=True)


def sample_indices(count: int, samples: int) -> np.ndarray:
    """`samples` indices spread evenly over a reference of `count` samples (ends included)."""
    samples = max(1, min(int(samples), count))
    return np.unique(np.round(np.linspace(0, count - 1, samples)).astype(int))


def loop_model(robot_model, config, strategy, reference, control_period: float, indices,
               robot: OmprRobot = None, delay: int = 0, operating_error=None) -> list:
    """The linearised Fig. 7 loop (LoopModel) at each of the given reference samples.

    The legs of linearise_leg_dynamics and leg_plant, discretised over T with the command
    held (ZOH, S2); with cross-coupling the error map Ke = Keps R_F^T J_e^-1 (eqs. 37-39)
    and the compensation map Mx = J_e R_F (eqs. 42-44), G_c discrete and continuous.

    Parameters
    ----------
    robot_model : RobotModel
    config : ControllerConfig
        The gains file (estimator, error point, strategies).
    strategy : str or strategy config
        The strategy name (pid, ccc, ff_ccc, ff_ccc_ilc) or its config.
    reference : JointSamples
        The joint reference with its task reference (Frenet frames).
    control_period : float, s
    indices : sequence of int
        The reference samples.
    robot : OmprRobot, optional
        Reused when given.
    delay : int
        Whole control periods between measurement and command (0: lock-step).
    operating_error : (3,) array, m, Frenet frame, optional
        The deviation the estimator is linearised at (default zero).

    Returns
    -------
    list of LoopModel
    """
    robot = robot or OmprRobot(robot_model)
    strat = config.strategy(strategy) if isinstance(strategy, str) else strategy
    idx = np.asarray(indices, dtype=int)
    task = reference.task
    if task is None:
        raise ValueError('the joint reference carries no task reference (Frenet frames)')
    constants = list(robot_model.servo[:N_LEGS])
    q = reference.position[idx]
    M, D, K = linearise_leg_dynamics(robot, reference.platform_position[idx],
                                     reference.velocity[idx, :N_LEGS],
                                     reference.acceleration[idx, :N_LEGS])
    if strat.cross_coupling:
        g = strat.cross_coupling_controller
        cc = CrossCouplingController(g.kp, g.ki, g.kd, g.derivative_filter_time,
                                     g.output_limit, control_period)
        j_e = np.asarray(_error_jacobians(robot, config, q)).reshape(-1, 3, 3)
    models = []
    for s, k in enumerate(idx):
        A, B, C = leg_plant(constants, M[s], D[s], K[s])
        Phi, Gamma = discretise(A, B, control_period)        # ZOH over T (S2)
        Ke = Mx = gc_d = gc_c = None
        if strat.cross_coupling:
            R_F = np.stack([task.tangent[k], task.normal[k], task.binormal[k]], axis=-1)
            Keps = error_map_jacobian(config.estimator, task.curvature_radius[k],
                                      operating_error)
            Je = j_e[s]
            # eq. (37): deviation A - D = J_e^-1 (q - q_ref); eq. (38): R_F^T; eq. (39)
            Ke = Keps @ R_F.T @ np.linalg.inv(Je)
            Mx = Je @ R_F                                      # eqs. (42)-(43), (44)
            active = tuple(int(i) for i in np.nonzero(np.abs(Keps).max(axis=1) > 1e-9)[0])
            gc_d = cross_coupling_state_space(cc, True, active)
            gc_c = cross_coupling_state_space(cc, False, active)
        models.append(LoopModel(index=int(k), time=float(reference.time[k]),
                                period=float(control_period), A=A, B=B, C=C, Phi=Phi,
                                Gamma=Gamma, Ke=Ke, Mx=Mx, gc_discrete=gc_d,
                                gc_continuous=gc_c, delay=int(delay)))
    return models
