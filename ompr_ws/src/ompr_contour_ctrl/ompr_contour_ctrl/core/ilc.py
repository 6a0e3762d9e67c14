"""Iterative learning control across passes (strategy `ff_ccc_ilc`; beyond the paper).

Mirror polishing repeats the same path, and most of what is left of ff_ccc's contour error
repeats with it (friction at velocity reversals, the heads' uncompensated inertia and
friction seen at the tool, the residual of the dynamic feedforward). The learning law, per
pass j of a multi-pass reference (trajectories/passes.py):

    delta_{j+1} = Q (delta_j + L e_j),    e_j = D - A over pass j (world, m),

e the tool-point deviation the controller measures (eq. 37 with the heads' part:
J_e^-1 E_q - J_heads e_heads, from the measured joints), delta a learned offset of the
tool reference (world, all three components: tangential too, for the dwell), L =
gamma z^lead (a gain and a phase lead of `lead_steps` control periods: the error lead
periods after an instant is learned into it) and Q a zero-phase Butterworth low-pass
(scipy.signal.filtfilt, magnitude |B/A|^2). The offset acts through the legs, mapped by
the error Jacobian of eq. (43): u = J_e delta (leg position reference offsets, m) plus
K_sv du/dt at their speed-feedforward inputs; the heads keep their own servo (assumption
L2). The learned offset shifts the reference of the whole ff_ccc loop: the cross-coupling
controller sees the measured legs against q_ref + u. ContourController does this outside
its compiled step by handing it q - u (so E_q = (q_ref + u) - q), then adds u and
K_sv du/dt to the command: one table row and a few vector additions per step. The
learning update runs at the end of every pass (one filtfilt over the pass, ~ms).

Convergence condition (checked from the model at construction, `check_convergence`):

    max_w sigma_max( Q(e^jwT) (I - L(e^jwT) G(e^jwT)) ) < convergence_bound (< 1)

with G = J_e^-1 G_q J_e the closed loop from delta to the tool deviation, G_q the sampled
cross-coupled leg loop of stability.py (the three Fig. 8 cascades coupled through the
linearised eq. 25, the contour error map, G_c and the compensation map) at
`convergence_samples` reference samples,
    G_q = (I - H)^-1 (P_r + K_sv D P_v - H),   H = P_r J_e R_F G_c K_eps R_F^T J_e^-1,
P_r, P_v the legs' responses to their position and speed-feedforward inputs (ZOH over T)
and D(z) = (z - z^-1) / (2T) the central difference that makes du/dt; evaluated twice,
with the legs sliding and with the legs stuck in the Coulomb friction's steep zone
(extra damping F_c / friction_velocity, assumption L4).
"""

import math
from dataclasses import dataclass, field

import numpy as np

from ompr_kinematics.core.robot import OmprRobot
from ompr_kinematics.core.servo_model import INPUT, N_STATES, continuous_matrices, discretise

from .stability.loop import (N_LEGS, leg_plant, linearise_leg_dynamics, loop_model,
                             sample_indices)
from .stability.margins import scipy_signal
from .trajectories.passes import pass_windows, septic

__all__ = ['LearningConvergenceError', 'ConvergenceReport', 'check_convergence',
           'convergence_spectrum', 'q_filter', 'IterativeLearning', 'frequency_grid']

N_AXES = 5
_FREQUENCY_MIN = 0.01           # Hz, lowest frequency of the check (G_c's integrator at 0)
_REGIMES = ('sliding', 'stuck')
END_RELEASE_TIME = 0.2          # s, the learned offset goes to zero after the last pass (L8)


class LearningConvergenceError(ValueError):
    """ILC gains that violate the convergence condition for this reference."""

    def __init__(self, message, regime=None, frequency=None, value=None, sample_index=None):
        super().__init__(message)
        self.regime = regime
        self.frequency = frequency
        self.value = value
        self.sample_index = sample_index


def q_filter(learning, period):
    """(b, a) of the Butterworth low-pass Q, run forward and backward (filtfilt)."""
    nyquist = 0.5 / period
    if not learning.q_cutoff < nyquist:
        raise LearningConvergenceError(
            'ilc.q_filter.cutoff %g Hz must be below the Nyquist frequency %g Hz of the '
            'control period %g s' % (learning.q_cutoff, nyquist, period))
    return scipy_signal().butter(learning.q_order, learning.q_cutoff / nyquist)


def frequency_grid(period, points=800):
    """Hz: log-spaced from _FREQUENCY_MIN plus linear up to the Nyquist frequency."""
    nyquist = 0.5 / period
    return np.unique(np.concatenate([
        np.logspace(math.log10(_FREQUENCY_MIN), math.log10(nyquist), points),
        np.linspace(1.0, nyquist, points // 2)]))


def q_response(learning, period, f):
    """|Q(e^{j 2 pi f T})| of the forward-backward filter (the Butterworth's |H|^2)."""
    b, a = q_filter(learning, period)
    _, h = scipy_signal().freqz(b, a, worN=2 * np.pi * np.asarray(f, float) * period)
    return np.abs(h) ** 2


def _response(Phi, Gamma, C, z):
    """C (zI - Phi)^-1 Gamma at every z: (F, outputs, inputs)."""
    n = Phi.shape[0]
    X = np.linalg.solve(z[:, None, None] * np.eye(n) - Phi,
                        np.broadcast_to(Gamma, (z.size,) + Gamma.shape))
    return C @ X


def _velocity_inputs(constants):
    """B columns of the legs' speed-feedforward inputs (axis-major states, leg_plant's
    order); v_ff enters the speed PI only, so the load does not change them."""
    n = len(constants)
    B = np.zeros((N_STATES * n, n))
    for a, c in enumerate(constants):
        _, Ba = continuous_matrices(c, 1.0, c.viscous_friction)
        B[N_STATES * a:N_STATES * (a + 1), a] = Ba[:, INPUT.v_ff]
    return B


@dataclass
class ConvergenceReport:
    """Result of check_convergence: the worst max_w sigma_max(Q (I - L G)) per regime
    (sliding, stuck legs) over the analysed reference samples and where it is reached;
    `learning_band` (Hz): the lowest frequency where sigma_max(I - L G) reaches 1 (the
    learning is effective below it; Q must have rolled off above it)."""

    bound: float
    values: dict = field(default_factory=dict)       # regime -> value
    frequencies: dict = field(default_factory=dict)  # regime -> Hz
    samples: dict = field(default_factory=dict)      # regime -> reference sample index
    learning_band: float = math.inf
    q_at_band: float = 0.0
    delay: int = 0

    @property
    def worst(self):
        return max(self.values.values())

    def as_dict(self):
        return {'bound': self.bound, 'worst': self.worst,
                'regimes': {r: {'value': self.values[r], 'frequency_hz': self.frequencies[r],
                                'sample': self.samples[r]} for r in self.values},
                'learning_band_hz': self.learning_band, 'q_at_band': self.q_at_band,
                'delay_steps': self.delay}


def convergence_spectrum(robot_model, config, strategy, reference, control_period,
                         robot=None, delay=0, frequencies=None, samples=None):
    """sigma_max of Q (I - L G) and of I - L G along frequency, per regime and sample.

    Returns (f (F,) Hz, {regime: (S, F) with Q}, {regime: (S, F) without Q}, sample
    indices (S,)). G = J_e^-1 G_q J_e (module docstring); `delay` whole control periods
    between measurement and command (real-time latency) multiply G by z^-delay."""
    strat = config.strategy(strategy) if isinstance(strategy, str) else strategy
    learning = strat.learning
    if learning is None:
        raise ValueError('strategy %r has no learning law' % strat.name)
    robot = robot or OmprRobot(robot_model)
    T = float(control_period)
    f = frequency_grid(T) if frequencies is None else np.asarray(frequencies, float)
    z = np.exp(2j * np.pi * f * T)
    q = q_response(learning, T, f)
    L = learning.learning_gain * z ** learning.lead_steps
    D = (z - 1.0 / z) / (2.0 * T) if learning.velocity_feedforward else np.zeros_like(z)
    idx = sample_indices(reference.sample_count, samples or learning.convergence_samples)
    models = loop_model(robot_model, config, strat, reference, T, idx, robot=robot)
    constants = list(robot_model.servo[:N_LEGS])
    M, Dq, K = linearise_leg_dynamics(robot, reference.platform_position[idx],
                                      reference.velocity[idx, :N_LEGS],
                                      reference.acceleration[idx, :N_LEGS])
    stuck = np.diag([c.coulomb_friction / learning.friction_velocity for c in constants])
    Bv = _velocity_inputs(constants)
    ksv = strat.speed_feedforward_gain
    eye = np.eye(N_LEGS)
    j_e = np.asarray(robot.error_jacobian(reference.position[idx]) if
                     config.error_point == 'tool' else
                     robot.paper_error_jacobian(reference.position[idx], world=True))
    j_e = j_e.reshape(-1, 3, 3)
    delay_factor = z ** -int(delay) if delay else np.ones_like(z)
    with_q = {r: [] for r in _REGIMES}
    without_q = {r: [] for r in _REGIMES}
    for s, m in enumerate(models):
        if m.cross_coupling:
            Ac, Bc, Cc, Dc = m.gc_discrete
            nc = Ac.shape[0]
            if nc:
                Y = np.linalg.solve(z[:, None, None] * np.eye(nc) - Ac,
                                    np.broadcast_to(Bc, (z.size,) + Bc.shape))
                Gc = Cc @ Y + Dc
            else:
                Gc = np.broadcast_to(Dc, (z.size, 3, 3))
            loop = m.Mx @ Gc @ m.Ke
        else:
            loop = np.zeros((z.size, 3, 3))
        for regime in _REGIMES:
            if regime == 'sliding':
                A, B, C = m.A, m.B, m.C
            else:
                A, B, C = leg_plant(constants, M[s], Dq[s] + stuck, K[s])
            Phi, Gam = discretise(A, np.concatenate([B, Bv], axis=1), T)
            P = _response(Phi, Gam, C, z) * delay_factor[:, None, None]
            P_r, P_v = P[:, :, :N_LEGS], P[:, :, N_LEGS:]
            H = P_r @ loop
            G_q = np.linalg.solve(eye - H, P_r + ksv * D[:, None, None] * P_v - H)
            G = np.linalg.inv(j_e[s]) @ G_q @ j_e[s]
            sv = np.linalg.svd(eye - L[:, None, None] * G, compute_uv=False)[:, 0]
            without_q[regime].append(sv)
            with_q[regime].append(q * sv)
    return (f, {r: np.array(v) for r, v in with_q.items()},
            {r: np.array(v) for r, v in without_q.items()}, idx)


def check_convergence(robot_model, config, strategy, reference, control_period: float,
                      robot=None, delay: int = 0,
                      raise_error: bool = True) -> ConvergenceReport:
    """The ILC convergence condition from the model (module docstring):
    max over frequency of sigma_max(Q (I - L G)) < the learning law's convergence_bound,
    in the sliding and the stuck friction regime.

    Parameters
    ----------
    robot_model : RobotModel
    config : ControllerConfig
    strategy : str or StrategyConfig
        A strategy with a learning law (ff_ccc_ilc).
    reference : JointSamples
        The joint reference with its task reference.
    control_period : float
        T, s.
    robot : OmprRobot, optional
        Of robot_model (made when not given).
    delay : int
        Whole control periods between measurement and command (real-time latency).
    raise_error : bool
        Raise when the condition is violated (else only report).

    Returns
    -------
    ConvergenceReport
        Per regime the largest value, its frequency (Hz) and reference sample; the
        learning band (Hz) where I - L G alone reaches 1.

    Raises
    ------
    LearningConvergenceError
        With raise_error, naming the regime, the frequency, the value and the gains.
    """
    strat = config.strategy(strategy) if isinstance(strategy, str) else strategy
    learning = strat.learning
    f, with_q, without_q, idx = convergence_spectrum(
        robot_model, config, strat, reference, control_period, robot=robot, delay=delay)
    report = ConvergenceReport(bound=learning.convergence_bound, delay=int(delay))
    for regime, values in with_q.items():
        s, j = np.unravel_index(int(np.argmax(values)), values.shape)
        report.values[regime] = float(values[s, j])
        report.frequencies[regime] = float(f[j])
        report.samples[regime] = int(idx[s])
    raw = np.max([v.max(axis=0) for v in without_q.values()], axis=0)
    above = np.nonzero(raw >= 1.0)[0]
    if above.size:
        report.learning_band = float(f[above[0]])
        report.q_at_band = float(q_response(learning, control_period, [f[above[0]]])[0])
    regime = max(report.values, key=report.values.get)
    if raise_error and not report.values[regime] < learning.convergence_bound:
        raise LearningConvergenceError(
            'strategy %r: the learning law of %s (ilc: learning_gain %g, lead_steps %d, '
            'q_filter cutoff %g Hz order %d) violates the convergence condition '
            'max_w sigma_max(Q (I - L G)) < %g: %.4g at %.4g Hz with the legs %s '
            '(reference sample %d, t = %.3f s, control period %g s%s); lower '
            'ilc.learning_gain or ilc.q_filter.cutoff, or adjust ilc.lead_steps'
            % (strat.name, config.source, learning.learning_gain, learning.lead_steps,
               learning.q_cutoff, learning.q_order, learning.convergence_bound,
               report.values[regime], report.frequencies[regime], regime,
               report.samples[regime], float(reference.time[report.samples[regime]]),
               control_period, ', %d periods of delay' % delay if delay else ''),
            regime=regime, frequency=report.frequencies[regime],
            value=report.values[regime], sample_index=report.samples[regime])
    return report


# ------------------------------------------------------------------------------------------
# The learning controller
# ------------------------------------------------------------------------------------------

def _steps(t, period):
    return int(round(float(t) / period))


# columns of the per-step table
_U, _V, _DELTA, _EPS, _EPSW = slice(0, 5), slice(5, 10), slice(10, 13), slice(13, 16), \
    slice(16, 19)
_TABLE_WIDTH = 19


class IterativeLearning:
    """The learned correction of ContourController for one reference (module docstring).

    Pass windows come from the task reference's path_parameters (one window spanning the
    reference without them). Per control period: `row(k)` (the table row of step k: leg
    offsets u, K_sv du/dt, the tool offset delta and the contour error estimate's change)
    before the controller step, `record(k, e)` after it with the tool deviation D - A; the
    update runs inside record() when a pass's last period has been recorded. `history`
    holds one dict per pass (mm, for logs and reports).
    """

    def __init__(self, controller, learning, period: float):
        """controller: the ContourController (its reference and velocity gains); learning:
        the strategy's learning law (controller_config); period: T, s."""
        self.learning = learning
        self.period = float(period)
        self.controller = controller
        reference = controller.reference
        windows = pass_windows(reference.task.path_parameters if reference.task else None)
        if windows is None:
            windows = [(float(reference.time[0]), float(reference.time[-1]))]
        steps = [(_steps(a, period), _steps(b, period)) for a, b in windows]
        self.length = min(b - a for a, b in steps) + 1          # periods per pass
        self.windows = [(a, a + self.length - 1) for a, _ in steps]
        self.b, self.a = q_filter(learning, period)
        self.padlen = int(min(self.length - 1, max(3 * max(len(self.a), len(self.b)),
                                                   math.ceil(3.0 / (learning.q_cutoff
                                                                    * period)))))
        self.gains = np.asarray(controller.velocity_gains, float)[:3] \
            if learning.velocity_feedforward else np.zeros(3)
        self.blend_steps = int(round(learning.blend_time / period))
        self.reset()

    @property
    def passes(self):
        return len(self.windows)

    def reset(self):
        self.pass_index = 0                   # the pass being recorded
        self.errors = np.zeros((self.length, 3))
        self.seen = np.zeros(self.length, dtype=bool)
        self.applied = np.zeros((self.length, 3))   # delta applied over the current pass
        self.table_start = None               # first step of the table
        self.table = None                     # (m, _TABLE_WIDTH)
        self.history = []

    # -- per step ------------------------------------------------------------------------
    def row(self, k: int):
        """The table row (_TABLE_WIDTH,) of step k, or None (nothing learned yet). After
        the table's end (END_RELEASE_TIME after the last pass's end, where the offsets
        have been released to zero) its last row is held."""
        table = self.table
        if table is None:
            return None
        i = k - self.table_start
        if i < 0:
            return None
        if i >= table.shape[0]:
            return self._held
        return table[i]

    def record(self, k: int, error: np.ndarray) -> None:
        """The tool deviation D - A (3,) m, world, measured at step k; learns at a pass end."""
        j = self.pass_index
        if j >= len(self.windows):
            return
        start, end = self.windows[j]
        if start <= k <= end:
            self.errors[k - start] = error
            self.seen[k - start] = True
        if k >= end:
            self._end_of_pass(k)
            if self.pass_index < len(self.windows) and self.windows[self.pass_index][0] == k:
                self.errors[0] = error                       # closed path: shared sample
                self.seen[0] = True

    # -- at a pass end -------------------------------------------------------------------
    def _end_of_pass(self, k):
        j = self.pass_index
        coverage = float(self.seen.mean())
        errors = self.errors
        entry = {'pass': j + 1, 'coverage': coverage,
                 'error_max_mm': float(np.linalg.norm(errors[self.seen], axis=1).max() * 1e3)
                 if self.seen.any() else math.nan,
                 'error_rms_mm': float(np.sqrt(np.mean(np.sum(errors[self.seen] ** 2,
                                                               axis=1))) * 1e3)
                 if self.seen.any() else math.nan}
        self.pass_index = j + 1
        if j + 1 >= len(self.windows):
            entry['learned'] = False                         # the last pass: nothing after it
            self.history.append(entry)
            return
        learning = self.learning
        e = None
        if coverage >= learning.min_coverage:
            e = errors
            if not self.seen.all():                          # fill what was not seen
                i = np.arange(self.length)
                e = np.stack([np.interp(i, i[self.seen], errors[self.seen, a])
                              for a in range(3)], axis=1)
        if e is None:
            delta = self.applied.copy()                      # too little seen: keep delta_j
            entry['learned'] = False
        else:
            delta = self._update(self.applied, e)
            entry['learned'] = True
            entry['update_rms_mm'] = float(np.sqrt(np.mean(np.sum(
                (delta - self.applied) ** 2, axis=1))) * 1e3)
        entry['offset_max_mm'] = float(np.linalg.norm(delta, axis=1).max() * 1e3)
        self.history.append(entry)
        self._build_table(k, delta)
        self.errors[:] = 0.0
        self.seen[:] = False

    def _update(self, applied, e):
        """Q(delta_j + gamma z^lead e_j) over one pass (L1, L3): the error after the pass
        end is held at its last value for the lead, and the zero-phase filter runs over
        the pass with even padding (for a closed path too: the blend of _build_table
        joins the passes, L6)."""
        learning = self.learning
        lead = min(learning.lead_steps, self.length - 1)
        shifted = np.concatenate([e[lead:], np.repeat(e[-1:], lead, axis=0)])
        return scipy_signal().filtfilt(self.b, self.a, applied + learning.learning_gain * shifted,
                                  axis=0, padtype='even', padlen=self.padlen)

    def _build_table(self, k_now, delta):
        """The applied offset from the step after k_now to the end of the next pass: a
        blend from the last applied value to delta over the gap between the passes (open
        paths) or over blend_time into the next pass (closed paths), then delta; mapped to
        the legs with J_e along the reference."""
        j = self.pass_index                                    # the next pass
        start, end = self.windows[j]
        first = self.windows[j - 1][1]                         # row 0: the step already sent
        a = self.applied[-1].copy()
        cycle = np.empty((end - first + 1, 3))
        cycle[0] = a
        gap = start - first                                    # 0 for closed paths
        body = delta.copy()
        if gap > 1:
            s, _, _ = septic(np.arange(1, gap) / gap)
            cycle[1:gap] = a + s[:, None] * (delta[0] - a)
        elif gap == 0:
            nb = max(1, self.blend_steps)
            i = np.arange(min(nb, self.length))
            s, _, _ = septic(i / nb)
            body[i] = delta[i] + (1.0 - s)[:, None] * (a - delta[0])
        cycle[gap:] = body
        self.applied = cycle[gap:].copy()
        if j + 1 == len(self.windows):
            # after the last pass nothing follows that could learn from it: the offset
            # learned for the pass end (the stop's transient) is released to zero over
            # END_RELEASE_TIME instead of being held as a static offset at rest (L8)
            n = max(1, int(round(END_RELEASE_TIME / self.period)))
            s, _, _ = septic(np.arange(1, n + 1) / n)
            cycle = np.concatenate([cycle, (1.0 - s)[:, None] * cycle[-1]])
            end += n
        steps = np.arange(first, end + 1)
        legs, corrections = self._map(steps, cycle)
        velocity = np.gradient(legs, self.period, axis=0)
        table = np.zeros((steps.size, _TABLE_WIDTH))
        table[:, 0:3] = legs
        table[:, 5:8] = velocity * self.gains
        table[:, 10:19] = corrections
        skip = max(1, k_now + 1 - first)
        self.table = table[skip:]
        self.table_start = first + skip
        self._held = table[-1].copy()
        self._held[_V] = 0.0

    def _map(self, steps, delta):
        """Per step: the leg offsets J_e delta (m) and the output corrections: delta itself
        (tracking error, world) and the contour error estimate's change
        -(n n^T + b b^T) delta in the Frenet frame and the world (the estimators'
        linearisation at zero error, S3)."""
        c = self.controller
        values = _interpolate(c.samples, steps * self.period)
        s = c._layout
        frenet = values[:, s[0]:s[1]].reshape(-1, 3, 3)
        j_e = values[:, s[2]:s[3]].reshape(-1, 3, 3)
        legs = np.einsum('nij,nj->ni', j_e, delta)
        local = np.einsum('nji,nj->ni', frenet, delta)         # R_F^T delta
        eps = np.zeros_like(local)
        eps[:, 1:] = -local[:, 1:]
        world = np.einsum('nij,nj->ni', frenet, eps)
        return legs, np.concatenate([delta, eps, world], axis=1)


def _interpolate(reference, times):
    """LinearReference.evaluate at many times (same clamping)."""
    v = reference.values
    if reference.segments == 0:
        return np.repeat(v[:1], np.size(times), axis=0)
    x = (np.asarray(times, float) - reference.t0) / reference.h
    x = np.clip(x, 0.0, reference.segments)
    i = np.minimum(x.astype(int), reference.segments - 1)
    s = (x - i)[:, None]
    return v[i] + s * (v[i + 1] - v[i])
