"""Stability analysis of the OMPR contour control loops (Fig. 7, Fig. 8, eqs. 36-56).
Pure numpy/scipy, no ROS.

Two levels (docs/stability.md, assumptions S1-S9):

1. The single branch of eq. (36) / Fig. 8 (`analyse_branch`): the closed-loop poles of one
   axis's cascade (the plant's own `servo_branch.continuous_matrices`, rigid load), the gain
   and phase margins of its current, speed and position loops from the continuous model
   (scipy.signal frequency responses, each loop broken at its comparison point with the
   outer loops open), cross-checked against the exact discrete model the plant steps
   (eig(Phi_h) = exp(p h)) and the ZOH position loop at the inner step h.

2. The cross-coupled loop of Fig. 7 linearised along a path (`analyse_sample`): at a
   reference sample, the three leg servo loops coupled through the leg-space dynamics of
   eq. (25) linearised there (M_q, dtau/dLdot, dtau/dL), discretised exactly over the
   control period T with the command held (ZOH); the contour error map of eqs. (37)-(39)
   (J_e^-1, R_F^T, the estimator linearised at zero error, numerically from the
   controller's own estimator); the discrete G_c PID of cross_coupling.py at T; the
   compensation map R_F, J_e of eqs. (42)-(43) back to the position-loop inputs. The
   result is the sampled-data closed loop x[k+1] = A_cl x[k]: its eigenvalues and spectral
   radius, the margins of the loop broken at the compensation input u_q (a scalar gain
   sweep on the whole compensation, the characteristic loci of L(e^{jwT}) and the minimum
   return difference sigma_min(I + L)), and the Lyapunov equation of eq. (54) for the
   discrete closed loop and for its continuous counterpart (G_c as a continuous PID).

`check_gains` is the start-up check of ContourController: a few samples of the reference,
every single branch and the sampled closed loop; an unstable gain set raises StabilityError.

Frames and units: leg space in m (legs l1..l3), task errors in the world frame (m) and in
the Frenet frame (t, n, b) of the reference sample; frequencies in rad/s; margins as plain
ratios (gain), degrees (phase) and seconds (delay).
"""

import math
import warnings
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
from scipy import linalg, optimize

from ompr_kinematics.core.robot import OmprRobot
from ompr_sim_plant.core.servo_branch import (N_STATES, S_I, S_IF, S_Q, S_V, U_IFF, U_R, U_VFF,
                                              continuous_matrices, discretise, servo_constants)

from .contour_error import osculating_circle, tangential
from .cross_coupling import CrossCouplingController

__all__ = ['StabilityError', 'Margins', 'BranchAnalysis', 'SampleAnalysis', 'StrategyAnalysis',
           'LyapunovResult', 'analyse_branch', 'branch_loops', 'siso_margins',
           'linearise_leg_dynamics', 'leg_plant', 'cross_coupling_state_space',
           'error_map_jacobian', 'LoopModel', 'loop_model', 'analyse_sample',
           'analyse_strategy', 'lyapunov', 'check_gains', 'sample_indices', 'stability_report',
           'N_LEGS']

N_LEGS = 3
_STABLE_TOL = 1e-9          # spectral radius >= 1 - tol (or Re >= -tol * scale): not stable
_FD_ERROR = 1e-7            # m, central-difference step of the estimator linearisation
_FD_POSITION = 1e-6         # m, central-difference step of the dynamics in r2
_FD_VELOCITY = 1e-4         # m/s, central-difference step of the dynamics in Ldot
_GAIN_SWEEP_MAX = 1e4       # largest compensation gain factor searched


def _signal():
    """scipy.signal, imported on first use: it takes ~2 s to import (scipy.stats with it),
    and the controller node and prepare_run import this module (and ilc.py) without needing
    it (only the ILC law and the single-branch report use it)."""
    from scipy import signal
    return signal


class StabilityError(ValueError):
    """An unstable gain set: names the strategy, the gain set, the sample and the eigenvalue."""

    def __init__(self, message, strategy=None, gain_set=None, sample_index=None, time=None,
                 eigenvalue=None, spectral_radius=None):
        super().__init__(message)
        self.strategy = strategy
        self.gain_set = gain_set
        self.sample_index = sample_index
        self.time = time
        self.eigenvalue = eigenvalue
        self.spectral_radius = spectral_radius


# ------------------------------------------------------------------------------------------
# SISO margins
# ------------------------------------------------------------------------------------------

@dataclass
class Margins:
    """Classical margins of a SISO loop L (negative feedback, critical point -1).

    gain_margin: 1/|L| at the lowest-gain phase crossover with |L| < 1 (inf: none);
    gain_reduction_margin: 1/|L| at the phase crossover with |L| > 1 nearest to 1 (the
    factor the gain may drop to; 0: none); phase_margin (deg): 180 - |arg L| at the gain
    crossover with the smallest margin (inf: |L| never crosses 1); delay_margin (s):
    phase margin / crossover frequency.
    """

    gain_margin: float = math.inf
    gain_margin_db: float = math.inf
    phase_crossover: float = math.nan
    gain_reduction_margin: float = 0.0
    phase_margin: float = math.inf
    gain_crossover: float = math.nan
    delay_margin: float = math.inf

    def as_dict(self):
        return {k: _num(v) for k, v in self.__dict__.items()}


def _num(value):
    """JSON-friendly float: inf/nan as strings."""
    value = float(value)
    if math.isfinite(value):
        return value
    return 'nan' if math.isnan(value) else ('inf' if value > 0 else '-inf')


def _wrap_deg(angle_deg):
    return (angle_deg + 180.0) % 360.0 - 180.0


def siso_margins(response, w_min, w_max, points=3000):
    """Margins of a SISO loop from its frequency response `response(w) -> L(jw)` (array in,
    array out) on [w_min, w_max] rad/s (log grid, crossings refined with brentq)."""
    w = np.logspace(math.log10(w_min), math.log10(w_max), points)
    L = response(w)
    mag = np.abs(L)
    phase = np.unwrap(np.angle(L))
    out = Margins()

    def local_phase(x, i):
        # unwrapped phase at x in [w_i, w_i+1], continuous with the grid value at w_i
        return phase[i] + np.angle(response(np.array([x]))[0] / L[i])

    # gain crossovers |L| = 1
    pm_best, wc_best = math.inf, math.nan
    logmag = np.log(np.maximum(mag, 1e-300))
    for i in np.nonzero(np.sign(logmag[:-1]) * np.sign(logmag[1:]) < 0)[0]:
        x = optimize.brentq(lambda s: math.log(abs(response(np.array([s]))[0])), w[i], w[i + 1],
                            xtol=1e-12 * w[i])
        pm = 180.0 - abs(_wrap_deg(math.degrees(local_phase(x, i))))
        if pm < pm_best:
            pm_best, wc_best = pm, x
    out.phase_margin, out.gain_crossover = pm_best, wc_best
    if math.isfinite(pm_best):
        out.delay_margin = math.radians(pm_best) / wc_best if pm_best > 0 else 0.0
    # phase crossovers arg L = -180 (mod 360)
    shifted = (phase + math.pi) / (2.0 * math.pi)       # integer where arg L = -pi mod 2 pi
    gm, wpc, grm = math.inf, math.nan, 0.0
    cells = np.floor(shifted)
    for i in np.nonzero(cells[:-1] != cells[1:])[0]:
        target = (max(cells[i], cells[i + 1])) * 2.0 * math.pi - math.pi
        try:
            x = optimize.brentq(lambda s: local_phase(s, i) - target, w[i], w[i + 1],
                                xtol=1e-12 * w[i])
        except ValueError:
            continue
        m = abs(response(np.array([x]))[0])
        if m < 1.0 and 1.0 / m < gm:
            gm, wpc = 1.0 / m, x
        elif m > 1.0 and 1.0 / m > grm:
            grm = 1.0 / m
    out.gain_margin, out.phase_crossover, out.gain_reduction_margin = \
        float(gm), float(wpc), float(grm)
    out.gain_margin_db = 20.0 * math.log10(gm) if math.isfinite(gm) else math.inf
    return out


def _ss_response(A, B, C, D=0.0, dt=None):
    """w -> C (sI - A)^-1 B + D of a SISO state space, s = jw (or z = e^{jw dt}), by direct
    complex solves (scipy.signal.freqresp goes through zeros/poles, which loses accuracy
    on these stiff cascades; the test suite compares both)."""
    A = np.asarray(A, float)
    B = np.asarray(B, float).reshape(-1, 1)
    C = np.asarray(C, float).reshape(1, -1)
    eye = np.eye(A.shape[0])

    def response(w):
        w = np.atleast_1d(np.asarray(w, dtype=float))
        s = 1j * w if dt is None else np.exp(1j * w * dt)
        X = np.linalg.solve(s[:, None, None] * eye - A, np.broadcast_to(B, (w.size,) + B.shape))
        return (C @ X)[:, 0, 0] + D
    return response


# ------------------------------------------------------------------------------------------
# Single branch (eq. 36, Fig. 8)
# ------------------------------------------------------------------------------------------

def branch_loops(c, load_mass, load_viscous):
    """Open-loop state spaces (A, B, C) of the three loops of one axis, each broken at its
    comparison point with the outer loops open (the plant's continuous_matrices, edited):

    position: K_p q / v_c with K_p = 0 (speed control; v_c enters as the speed feedforward);
    speed:    v / e_v with the speed feedback removed as well (v_c - v -> e_v);
    current:  i_f / e_i with the current feedback removed too, the speed PI input at zero.
    Every loop is negative feedback: closing it gives back the axis model.
    """
    A_pos, B = continuous_matrices(c, load_mass, load_viscous, brake=True)   # K_p = 0
    b_vff = B[:, U_VFF]
    b_iff = B[:, U_IFF]
    # The speed error e_v = v_c - v enters A only through the rows that B[:, v_ff] feeds
    # (speed and current PI, inverter); adding b_vff to the v column removes "- v".
    A_speed = A_pos.copy()
    A_speed[:, S_V] += b_vff
    # The current error e_i = i_c - i_f enters through the rows that B[:, i_ff] feeds.
    A_current = A_speed.copy()
    A_current[:, S_IF] += b_iff
    row = np.zeros((1, N_STATES))
    c_q, c_v, c_if = row.copy(), row.copy(), row.copy()
    c_q[0, S_Q] = c.K_p
    c_v[0, S_V] = 1.0
    c_if[0, S_IF] = 1.0
    # In the current loop the speed PI sees e_v = v_ff = 0: z_v is held (not driven by
    # i_ff), so the open current loop is i_f / e_i with the back EMF and mechanics inside.
    return {
        'current': (A_current, b_iff[:, None], c_if),
        'speed': (A_speed, b_vff[:, None], c_v),
        'position': (A_pos, b_vff[:, None], c_q),
    }


@dataclass
class BranchAnalysis:
    """One axis alone with a rigid load (Fig. 8): poles and loop margins."""

    axis: str
    load_mass: float                 # kg or kg*m^2 (the axis load besides the rotor)
    axis_inertia: float              # reflected rotor + load
    poles: np.ndarray                # continuous closed-loop poles (7,), 1/s
    transfer_function_poles: np.ndarray   # roots of the ss2tf denominator (cross-check)
    min_damping: float               # of the complex pairs (1 if none)
    slowest_pole: complex
    stable: bool
    loops: dict                      # name -> Margins (continuous)
    inner_step: float                # h of the plant's exact discretisation, s
    discrete_pole_mismatch: float    # max |sorted eig(Phi_h) - exp(p h)|
    discrete_spectral_radius: float
    discrete_position_margins: Optional[Margins] = None   # ZOH position loop at h
    dc_gain: float = math.nan        # q / r at s = 0

    def as_dict(self):
        return {
            'axis': self.axis, 'load_mass': self.load_mass, 'axis_inertia': self.axis_inertia,
            'poles': _complex_list(self.poles), 'min_damping': self.min_damping,
            'slowest_pole': _complex_list([self.slowest_pole])[0], 'stable': self.stable,
            'dc_gain': _num(self.dc_gain),
            'loops': {k: v.as_dict() for k, v in self.loops.items()},
            'inner_step': self.inner_step,
            'discrete_pole_mismatch': self.discrete_pole_mismatch,
            'discrete_spectral_radius': self.discrete_spectral_radius,
            'discrete_position_margins': (self.discrete_position_margins.as_dict()
                                          if self.discrete_position_margins else None),
        }


def _complex_list(values):
    return [[float(np.real(v)), float(np.imag(v))] for v in np.asarray(values).reshape(-1)]


def _min_damping(poles):
    p = np.asarray(poles)
    scale = max(np.abs(p).max(), 1e-300)
    cpx = p[np.abs(p.imag) > 1e-9 * scale]
    if cpx.size == 0:
        return 1.0
    return float(np.min(-cpx.real / np.abs(cpx)))


def _eig_mismatch(a, b):
    """Largest distance between two eigenvalue sets matched one to one (assignment)."""
    cost = np.abs(np.asarray(a)[:, None] - np.asarray(b)[None, :])
    rows, cols = optimize.linear_sum_assignment(cost)
    return float(cost[rows, cols].max())


def analyse_branch(c, load_mass, load_viscous, inner_step=2e-4, margins=True):
    """Single-branch analysis of one axis (ServoConstants c) with a rigid load."""
    A, B = continuous_matrices(c, load_mass, load_viscous)
    poles = np.linalg.eigvals(A)
    c_out = np.zeros((1, N_STATES))
    c_out[0, S_Q] = 1.0
    signal = _signal()
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', signal.BadCoefficients)   # tiny leading numerator terms
        num, den = signal.ss2tf(A, B[:, [U_R]], c_out, np.zeros((1, 1)))
    tf_poles = np.roots(den)
    scale = np.abs(poles).max()
    stable = bool(np.all(poles.real < -_STABLE_TOL * scale))
    dc = float(np.polyval(num[0], 0.0) / np.polyval(den, 0.0)) if den[-1] != 0 else math.nan
    slowest = poles[np.argmax(poles.real)]
    loops = {}
    if margins:
        for name, (Al, Bl, Cl) in branch_loops(c, load_mass, load_viscous).items():
            loops[name] = siso_margins(_ss_response(Al, Bl, Cl), 1e-2, 1e6)
    # the exact discrete model the plant steps (ZOH over the inner step h)
    Phi, Gamma = discretise(A, B, inner_step)
    zd = np.linalg.eigvals(Phi)
    mismatch = _eig_mismatch(zd, np.exp(poles * inner_step))
    disc_margins = None
    if margins:
        Al, Bl, Cl = branch_loops(c, load_mass, load_viscous)['position']
        Pd, Gd = discretise(Al, Bl, inner_step)
        disc_margins = siso_margins(_ss_response(Pd, Gd, Cl, dt=inner_step), 1e-2,
                                    0.999 * math.pi / inner_step)
    mass = c.reflected_inertia + load_mass
    return BranchAnalysis(
        axis=c.axis, load_mass=float(load_mass), axis_inertia=float(mass), poles=poles,
        transfer_function_poles=tf_poles, min_damping=_min_damping(poles),
        slowest_pole=complex(slowest), stable=stable, loops=loops,
        inner_step=float(inner_step), discrete_pole_mismatch=mismatch,
        discrete_spectral_radius=float(np.max(np.abs(zd))),
        discrete_position_margins=disc_margins, dc_gain=dc)


# ------------------------------------------------------------------------------------------
# The three coupled leg loops, linearised along the reference (eq. 25)
# ------------------------------------------------------------------------------------------

def linearise_leg_dynamics(robot, r2, leg_velocity, leg_acceleration):
    """Leg-space dynamics of eq. (25) linearised at reference samples.

    tau(L, Ldot, Lddot) = M_q Lddot + C_q Ldot + G_q with r2 = r2(L), r2dot = J^-1 Ldot.
    Returns (M (S,3,3), D (S,3,3), K (S,3,3)): M_q, D = dtau/dLdot, K = dtau/dL, by central
    differences (r2 steps mapped by J^-1: dL = J dr2), vectorised over the S samples.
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
    tau = (np.einsum('nij,nj->ni', Mq, Af) + np.einsum('nij,nj->ni', Cq, Vf) + Gq).reshape(S, 13, 3)
    dtau_dr2 = np.stack([(tau[:, 1 + 2 * j] - tau[:, 2 + 2 * j]) / (2 * _FD_POSITION)
                         for j in range(3)], axis=-1)
    D = np.stack([(tau[:, 7 + 2 * j] - tau[:, 8 + 2 * j]) / (2 * _FD_VELOCITY)
                  for j in range(3)], axis=-1)
    J0 = J.reshape(S, 13, 3, 3)[:, 0]
    K = dtau_dr2 @ np.linalg.inv(J0)                     # dtau/dL = dtau/dr2 dr2/dL
    M = Mq.reshape(S, 13, 3, 3)[:, 0]
    return M, D, K


def leg_plant(constants, mass_matrix, damping_matrix=None, stiffness_matrix=None):
    """Continuous state space of the three leg servo loops coupled through the leg dynamics.

    Each axis is the plant's Fig. 8 cascade (continuous_matrices, axis-major state order:
    axis a's STATE_NAMES at 7a..7a+6); its velocity row is replaced by the coupled mechanics
        (M_q + R) Lddot = K_F i - b Ldot - D dLdot - K dL
    (R = diag(eta J n^2), b = eta B_1 n^2 + viscous friction, K_F = eta n K_T; D, K the
    linearised dtau/dLdot, dtau/dL; Coulomb friction left out, S4).
    Returns (A (21,21), B (21,3) position-reference inputs, C (3,21) leg positions).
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
        B[s, a] = Ba[:, U_R]
        C[a, N_STATES * a + S_Q] = 1.0
    vrows = [N_STATES * a + S_V for a in range(n)]
    for a in range(n):
        A[vrows[a], :] = 0.0
    for a in range(n):
        for b in range(n):
            A[vrows[a], N_STATES * b + S_I] += Minv[a, b] * kf[b]
            A[vrows[a], N_STATES * b + S_V] -= Minv[a, b] * damp[b]
            for j in range(n):
                A[vrows[a], N_STATES * j + S_V] -= Minv[a, b] * Dq[b, j]
                A[vrows[a], N_STATES * j + S_Q] -= Minv[a, b] * Kq[b, j]
    for a in range(n):
        A[N_STATES * a + S_Q, :] = 0.0
        A[N_STATES * a + S_Q, vrows[a]] = 1.0
    return A, B, C


# ------------------------------------------------------------------------------------------
# G_c and the contour error map
# ------------------------------------------------------------------------------------------

def cross_coupling_state_space(controller, discrete=True, components=(0, 1, 2)):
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
    Returns (Ac, Bc, Cc, Dc) with Bc (nc,3), Cc (3,nc), Dc (3,3).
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


def error_map_jacobian(estimator, curvature_radius, operating_error=None):
    """d eps / d E_F (3x3) of the contour error estimator (eqs. 35/39) at a Frenet
    deviation E_F (default zero), by central differences of the controller's own function.
    At zero error both estimators give diag(0, -1, -1) for any rho (S3)."""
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


def sample_indices(count, samples):
    """`samples` indices spread evenly over a reference of `count` samples (ends included)."""
    samples = max(1, min(int(samples), count))
    return np.unique(np.round(np.linspace(0, count - 1, samples)).astype(int))


def loop_model(robot_model, config, strategy, reference, control_period, indices,
               robot=None, delay=0, operating_error=None):
    """LoopModel at each reference sample index (list)."""
    robot = robot or OmprRobot(robot_model)
    strat = config.strategy(strategy) if isinstance(strategy, str) else strategy
    idx = np.asarray(indices, dtype=int)
    task = reference.task
    if task is None:
        raise ValueError('the joint reference carries no task reference (Frenet frames)')
    constants = [servo_constants(p, p.axis) for p in robot_model.servo[:N_LEGS]]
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


# ------------------------------------------------------------------------------------------
# Lyapunov equation (eq. 54)
# ------------------------------------------------------------------------------------------

@dataclass
class LyapunovResult:
    """P of A^T P + P A = -Q (continuous) or A^T P A - P = -Q (discrete), Q = I, in the
    balanced coordinates x = T x_b (scipy.linalg.matrix_balance; definiteness is invariant
    under this congruence). positive_definite: min eig(P) > 0 (Cholesky succeeds).

    With V = x_b^T P x_b (eq. 53) and Q = I (so lambda_min(Q) = 1 in eq. 56):
    continuous dV/dt = -|x_b|^2 <= -V / lambda_max(P): decay_rate = 1 / lambda_max(P) (1/s);
    discrete V[k+1] - V[k] = -|x_b|^2: V[k+1] <= contraction V[k], contraction =
    1 - 1 / lambda_max(P). Only meaningful when P is positive definite (else None)."""

    kind: str
    min_eigenvalue: float
    max_eigenvalue: float
    positive_definite: bool
    residual: float              # ||A^T P + P A + Q|| / sqrt(n) (or the discrete form)
    states: int
    decay_rate: Optional[float] = None
    contraction: Optional[float] = None

    def as_dict(self):
        return {k: (_num(v) if isinstance(v, float) else v) for k, v in self.__dict__.items()}


def lyapunov(A, discrete):
    """Solve eq. (54)'s first equation for the closed-loop matrix A (Q = I, balanced)."""
    A = np.asarray(A, float)
    Ab, T = linalg.matrix_balance(A, permute=False)
    n = A.shape[0]
    Q = np.eye(n)
    if discrete:
        P = linalg.solve_discrete_lyapunov(Ab.T, Q)
        residual = Ab.T @ P @ Ab - P + Q
    else:
        P = linalg.solve_continuous_lyapunov(Ab.T, -Q)
        residual = Ab.T @ P + P @ Ab + Q
    P = 0.5 * (P + P.T)
    eigs = np.linalg.eigvalsh(P)
    try:
        np.linalg.cholesky(P)
        chol = True
    except np.linalg.LinAlgError:
        chol = False
    pd = bool(chol and eigs[0] > 0.0)
    out = LyapunovResult(kind='discrete' if discrete else 'continuous',
                         min_eigenvalue=float(eigs[0]), max_eigenvalue=float(eigs[-1]),
                         positive_definite=pd,
                         residual=float(np.linalg.norm(residual) / math.sqrt(n)), states=n)
    if pd:
        if discrete:
            out.contraction = float(1.0 - 1.0 / eigs[-1])
        else:
            out.decay_rate = float(1.0 / eigs[-1])
    return out


# ------------------------------------------------------------------------------------------
# Analysis of one sample and of a strategy along a path
# ------------------------------------------------------------------------------------------

@dataclass
class SampleAnalysis:
    index: int
    time: float
    eigenvalues: np.ndarray              # of the sampled closed loop (z-plane)
    spectral_radius: float
    continuous_max_real: float           # max Re of the continuous counterpart's eigenvalues
    stable: bool
    gain_margin_upper: float = math.inf  # smallest k > 1 with spectral radius >= 1
    gain_margin_lower: float = 0.0       # largest k < 1 with spectral radius >= 1 (0: none)
    loci: Optional[Margins] = None       # characteristic loci of L(e^{jwT}) (uniform gain/phase)
    return_difference_min: float = math.nan   # min_w sigma_min(I + L)
    return_difference_frequency: float = math.nan
    disk_gain_margin: tuple = (0.0, math.inf)  # guaranteed independent per-channel factors
    disk_phase_margin: float = math.nan  # deg, guaranteed
    lyapunov_discrete: Optional[LyapunovResult] = None
    lyapunov_continuous: Optional[LyapunovResult] = None

    def as_dict(self, eigenvalues=True):
        d = {'index': self.index, 'time': self.time, 'spectral_radius': self.spectral_radius,
             'continuous_max_real': self.continuous_max_real, 'stable': self.stable,
             'gain_margin_upper': _num(self.gain_margin_upper),
             'gain_margin_lower': _num(self.gain_margin_lower),
             'loci': self.loci.as_dict() if self.loci else None,
             'return_difference_min': _num(self.return_difference_min),
             'return_difference_frequency': _num(self.return_difference_frequency),
             'disk_gain_margin': [_num(v) for v in self.disk_gain_margin],
             'disk_phase_margin': _num(self.disk_phase_margin),
             'lyapunov_discrete': (self.lyapunov_discrete.as_dict()
                                   if self.lyapunov_discrete else None),
             'lyapunov_continuous': (self.lyapunov_continuous.as_dict()
                                     if self.lyapunov_continuous else None)}
        if eigenvalues:
            d['eigenvalues'] = _complex_list(self.eigenvalues)
        return d


def _spectral_radius(A):
    return float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0


def _gain_sweep(model):
    """(k_upper, k_lower): the compensation gain factors at which the sampled loop loses
    stability above and below the nominal 1 (eigenvalues on a log grid, then bisection);
    inf / 0 when it stays stable up to _GAIN_SWEEP_MAX / down to 1e-4."""
    Ao, Bo, Co = model.open_loop_discrete()
    BC = Bo @ Co

    def unstable(k):
        return _spectral_radius(Ao + k * BC) >= 1.0 - _STABLE_TOL

    if unstable(1.0):
        return 1.0, 1.0
    upper, prev = math.inf, 1.0
    for k in np.geomspace(1.0, _GAIN_SWEEP_MAX, 41)[1:]:
        if unstable(k):
            upper = _bisect(unstable, prev, k)
            break
        prev = k
    lower, prev = 0.0, 1.0
    for k in np.geomspace(1.0, 1e-4, 21)[1:]:
        if unstable(k):
            lower = _bisect(unstable, prev, k)
            break
        prev = k
    return upper, lower


def _bisect(unstable, stable_k, unstable_k):
    """The stability boundary between two positive gains (geometric bisection, 1e-6)."""
    for _ in range(80):
        mid = math.sqrt(stable_k * unstable_k)
        if unstable(mid):
            unstable_k = mid
        else:
            stable_k = mid
        if abs(unstable_k - stable_k) <= 1e-6 * stable_k:
            break
    return unstable_k


def _track_loci(values):
    """Order eigenvalues (F, m) so that each column is a continuous locus in frequency."""
    out = values.copy()
    for i in range(1, out.shape[0]):
        prev = out[i - 1]
        cur = out[i]
        cost = np.abs(prev[:, None] - cur[None, :])
        rows, cols = optimize.linear_sum_assignment(cost)
        out[i, rows] = cur[cols]
    return out


def _loci_margins(model, points=1500):
    """Uniform gain and phase margins from the characteristic loci of L(e^{jwT}), and the
    minimum return difference sigma_min(I + L) (disk margins) over (0, pi/T)."""
    T = model.period
    w = np.logspace(-2, math.log10(0.999 * math.pi / T), points)
    L = model.loop_response(w)
    lam = np.linalg.eigvals(L)
    scale = np.max(np.abs(lam))
    lam = _track_loci(lam)
    keep = np.max(np.abs(lam), axis=0) > 1e-9 * scale
    result = Margins()
    for col in np.nonzero(keep)[0]:
        locus = lam[:, col]
        # interpolate on the grid (the grid is dense): gain crossovers
        mag = np.log(np.abs(locus) + 1e-300)
        ang = np.unwrap(np.angle(locus))
        for i in np.nonzero(np.sign(mag[:-1]) * np.sign(mag[1:]) < 0)[0]:
            f = mag[i] / (mag[i] - mag[i + 1])
            a = ang[i] + f * (ang[i + 1] - ang[i])
            wc = w[i] * (w[i + 1] / w[i]) ** f
            pm = 180.0 - abs(_wrap_deg(math.degrees(a)))
            if pm < result.phase_margin:
                result.phase_margin, result.gain_crossover = pm, wc
                result.delay_margin = math.radians(pm) / wc if pm > 0 else 0.0
        cells = np.floor((ang + math.pi) / (2 * math.pi))
        for i in np.nonzero(cells[:-1] != cells[1:])[0]:
            target = max(cells[i], cells[i + 1]) * 2 * math.pi - math.pi
            f = (target - ang[i]) / (ang[i + 1] - ang[i])
            m = math.exp(mag[i] + f * (mag[i + 1] - mag[i]))
            wpc = w[i] * (w[i + 1] / w[i]) ** f
            if m < 1.0 and 1.0 / m < result.gain_margin:
                result.gain_margin, result.phase_crossover = 1.0 / m, wpc
            elif m > 1.0 and 1.0 / m > result.gain_reduction_margin:
                result.gain_reduction_margin = 1.0 / m
        # at the Nyquist frequency a real locus may end on the negative real axis
        end = locus[-1]
        if end.real < 0 and abs(end.imag) < 1e-3 * abs(end) and abs(end) < 1.0:
            if 1.0 / abs(end) < result.gain_margin:
                result.gain_margin, result.phase_crossover = 1.0 / abs(end), w[-1]
    if math.isfinite(result.gain_margin):
        result.gain_margin_db = 20 * math.log10(result.gain_margin)
    sig = np.linalg.svd(np.eye(3)[None] + L, compute_uv=False)[:, -1]
    i = int(np.argmin(sig))
    return result, float(sig[i]), float(w[i])


def analyse_sample(model, margins=True, lyapunov_check=True):
    """SampleAnalysis of one LoopModel."""
    Acl = model.closed_loop_discrete()
    eig = np.linalg.eigvals(Acl)
    rho = float(np.max(np.abs(eig)))
    Acont = model.closed_loop_continuous()
    cmax = float(np.max(np.linalg.eigvals(Acont).real))
    out = SampleAnalysis(index=model.index, time=model.time, eigenvalues=eig,
                         spectral_radius=rho, continuous_max_real=cmax,
                         stable=bool(rho < 1.0 - _STABLE_TOL))
    if margins and model.cross_coupling:
        out.gain_margin_upper, out.gain_margin_lower = _gain_sweep(model)
        out.loci, alpha, walpha = _loci_margins(model)
        out.return_difference_min, out.return_difference_frequency = alpha, walpha
        if alpha < 1.0:
            out.disk_gain_margin = (1.0 / (1.0 + alpha), 1.0 / (1.0 - alpha))
        else:
            out.disk_gain_margin = (1.0 / (1.0 + alpha), math.inf)
        out.disk_phase_margin = math.degrees(2.0 * math.asin(min(alpha, 2.0) / 2.0))
    if lyapunov_check:
        out.lyapunov_discrete = lyapunov(Acl, discrete=True)
        out.lyapunov_continuous = lyapunov(Acont, discrete=False)
    return out


@dataclass
class StrategyAnalysis:
    strategy: str
    gain_set: str
    cross_coupling: bool
    gains: dict
    samples: list = field(default_factory=list)

    @property
    def stable(self):
        return all(s.stable for s in self.samples)

    @property
    def worst(self):
        """The worst values along the path (each with its sample index)."""
        s = self.samples
        if not s:
            return {}
        pick = {
            'spectral_radius': max(s, key=lambda a: a.spectral_radius),
            'continuous_max_real': max(s, key=lambda a: a.continuous_max_real),
        }
        out = {k: {'value': getattr(v, k), 'index': v.index, 'time': v.time}
               for k, v in pick.items()}
        if self.cross_coupling and s[0].loci is not None:
            for key, get in (('gain_margin_upper', lambda a: a.gain_margin_upper),
                             ('loci_gain_margin', lambda a: a.loci.gain_margin),
                             ('loci_phase_margin', lambda a: a.loci.phase_margin),
                             ('return_difference_min', lambda a: a.return_difference_min),
                             ('disk_phase_margin', lambda a: a.disk_phase_margin)):
                a = min(s, key=get)
                out[key] = {'value': get(a), 'index': a.index, 'time': a.time}
            a = max(s, key=lambda a: a.gain_margin_lower)
            out['gain_margin_lower'] = {'value': a.gain_margin_lower, 'index': a.index,
                                        'time': a.time}
            a = min(s, key=lambda a: a.loci.gain_crossover
                    if math.isfinite(a.loci.gain_crossover) else math.inf)
            out['crossover'] = {'value': a.loci.gain_crossover, 'index': a.index,
                                'time': a.time}
        for kind in ('lyapunov_discrete', 'lyapunov_continuous'):
            if getattr(s[0], kind) is not None:
                a = min(s, key=lambda a: getattr(a, kind).min_eigenvalue)
                r = getattr(a, kind)
                out[kind + '_min_eigenvalue'] = {'value': r.min_eigenvalue, 'index': a.index,
                                                 'time': a.time,
                                                 'positive_definite': all(
                                                     getattr(b, kind).positive_definite
                                                     for b in s)}
        return out

    def as_dict(self, eigenvalues=False):
        worst = {k: {kk: (_num(vv) if isinstance(vv, float) else vv) for kk, vv in v.items()}
                 for k, v in self.worst.items()}
        return {'strategy': self.strategy, 'gain_set': self.gain_set,
                'cross_coupling': self.cross_coupling, 'gains': self.gains,
                'stable': self.stable, 'worst': worst,
                'samples': [a.as_dict(eigenvalues) for a in self.samples]}


def _gain_set(config, strategy):
    strat = config.strategy(strategy)
    key = 'strategies.%s' % strat.name
    if strat.cross_coupling:
        key += '.cross_coupling_controller'
    return '%s: %s' % (config.source, key)


def _gains_dict(strat):
    g = strat.cross_coupling_controller
    d = {'speed_feedforward_gain': strat.speed_feedforward_gain,
         'torque_feedforward': strat.torque_feedforward}
    if g is not None:
        d.update(kp=g.kp, ki=g.ki, kd=g.kd, derivative_filter_time=g.derivative_filter_time,
                 output_limit=g.output_limit)
    return d


def analyse_strategy(robot_model, config, strategy, reference, control_period, samples=25,
                     margins=True, lyapunov_check=True, robot=None, delay=0,
                     operating_error=None, indices=None):
    """StrategyAnalysis of one strategy at `samples` evenly spread reference samples."""
    strat = config.strategy(strategy)
    idx = sample_indices(reference.sample_count, samples) if indices is None else indices
    models = loop_model(robot_model, config, strat, reference, control_period, idx,
                        robot=robot, delay=delay, operating_error=operating_error)
    result = StrategyAnalysis(strategy=strat.name, gain_set=_gain_set(config, strat.name),
                              cross_coupling=strat.cross_coupling, gains=_gains_dict(strat))
    for m in models:
        result.samples.append(analyse_sample(m, margins=margins,
                                             lyapunov_check=lyapunov_check))
    return result


# ------------------------------------------------------------------------------------------
# Start-up check and the whole report
# ------------------------------------------------------------------------------------------

def _branch_loads(robot_model, reference, robot):
    """Load mass of each axis as the plant takes it: M_q(i,i) at the first reference pose
    for the legs (P10), the head load inertia for the heads."""
    constants = [servo_constants(p, p.axis) for p in robot_model.servo]
    r2 = reference.platform_position[:1]
    Mq, _, _ = robot.dynamics.leg_space_terms(r2, np.zeros((1, 3)))
    loads = [float(np.asarray(Mq).reshape(-1, 3, 3)[0][i, i]) for i in range(N_LEGS)]
    loads += [c.load_inertia for c in constants[N_LEGS:]]
    return constants, loads


def check_gains(robot_model, config, strategy, reference, control_period, samples=5,
                robot=None):
    """Refuse an unstable gain set (StabilityError, a ValueError) before a run starts.

    Checks every axis's single branch (continuous closed-loop poles, Re < 0) and the
    sampled cross-coupled loop of the legs at `samples` evenly spread reference samples
    (spectral radius < 1). Returns the largest spectral radius found."""
    robot = robot or OmprRobot(robot_model)
    strat = config.strategy(strategy)
    gain_set = _gain_set(config, strat.name)
    constants, loads = _branch_loads(robot_model, reference, robot)
    for c, load in zip(constants, loads):
        A, _ = continuous_matrices(c, load, c.viscous_friction)
        poles = np.linalg.eigvals(A)
        worst = poles[np.argmax(poles.real)]
        if not worst.real < -_STABLE_TOL * np.abs(poles).max():
            raise StabilityError(
                'strategy %r: the servo loops of axis %s (robot %s, servo gains K_p=%g, '
                'K_pv=%g, tau_v=%g, K_pl=%g, tau_l=%g) are unstable alone: closed-loop pole '
                '%s with Re >= 0' % (strat.name, c.axis, robot_model.source, c.K_p, c.K_pv,
                                     c.tau_v, c.K_pl, c.tau_l, _fmt_complex(worst)),
                strategy=strat.name, gain_set='%s: servo.%s' % (robot_model.source, c.axis),
                eigenvalue=complex(worst))
    idx = sample_indices(reference.sample_count, samples)
    models = loop_model(robot_model, config, strat, reference, control_period, idx,
                        robot=robot)
    worst_rho = 0.0
    for m in models:
        eig = np.linalg.eigvals(m.closed_loop_discrete())
        j = int(np.argmax(np.abs(eig)))
        rho = float(abs(eig[j]))
        worst_rho = max(worst_rho, rho)
        if not rho < 1.0 - _STABLE_TOL:
            raise StabilityError(
                'strategy %r is unstable with the gain set %s (%s) at control period %g s: '
                'the sampled closed loop (legs + G_c, linearised at reference sample %d, '
                't = %.3f s) has the eigenvalue %s, |z| = %.6g >= 1'
                % (strat.name, gain_set, _fmt_gains(strat), control_period, m.index, m.time,
                   _fmt_complex(eig[j]), rho),
                strategy=strat.name, gain_set=gain_set, sample_index=m.index, time=m.time,
                eigenvalue=complex(eig[j]), spectral_radius=rho)
    return worst_rho


def _fmt_complex(z):
    z = complex(z)
    return '%.6g%+.6gj' % (z.real, z.imag)


def _fmt_gains(strat):
    g = strat.cross_coupling_controller
    if g is None:
        return 'no cross-coupling'
    return 'kp=%g, ki=%g, kd=%g, derivative_filter_time=%g' % (
        g.kp, g.ki, g.kd, g.derivative_filter_time)


def stability_report(robot_model, config, reference, control_period, strategies=None,
                     samples=25, inner_steps=5, margins=True, delay=0):
    """The whole report as a plain dict: single branches, then each strategy along the
    reference (JSON-friendly except for the `objects` entry)."""
    robot = OmprRobot(robot_model)
    constants, loads = _branch_loads(robot_model, reference, robot)
    h = control_period / inner_steps
    branches = [analyse_branch(c, load, c.viscous_friction, inner_step=h, margins=margins)
                for c, load in zip(constants, loads)]
    names = list(config.strategies) if not strategies else list(strategies)
    results = [analyse_strategy(robot_model, config, name, reference, control_period,
                                samples=samples, margins=margins, robot=robot, delay=delay)
               for name in names]
    task = reference.task
    return {
        'robot_file': robot_model.source, 'gains_file': config.source,
        'path': getattr(task, 'path_name', '') if task is not None else '',
        'control_period': control_period, 'inner_step': h, 'delay_steps': int(delay),
        'reference_samples': reference.sample_count, 'analysed_samples': samples,
        'branches': [b.as_dict() for b in branches],
        'strategies': {r.strategy: r.as_dict() for r in results},
        'objects': {'branches': branches, 'strategies': results},
    }
