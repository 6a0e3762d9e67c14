"""Margins of the stability analysis: classical SISO margins from a frequency response,
the compensation-gain sweep and the characteristic loci of the sampled cross-coupled loop
(a LoopModel of loop.py), and the Lyapunov equation of eq. (54). Pure numpy/scipy.

Units: frequencies in rad/s; margins as plain ratios (gain), degrees (phase) and seconds
(delay).
"""

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
from scipy import linalg, optimize

__all__ = ['STABLE_TOL', 'Margins', 'siso_margins', 'ss_response', 'LyapunovResult',
           'lyapunov', 'gain_sweep', 'loci_margins', 'json_number', 'complex_list',
           'scipy_signal']

STABLE_TOL = 1e-9           # spectral radius >= 1 - tol (or Re >= -tol * scale): not stable
_GAIN_SWEEP_MAX = 1e4       # largest compensation gain factor searched


def scipy_signal():
    """scipy.signal, imported on first use: it takes ~2 s to import (scipy.stats with it),
    and the controller node and prepare_run import this module (and ilc.py) without needing
    it (only the ILC law and the single-branch report use it)."""
    from scipy import signal
    return signal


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
        return {k: json_number(v) for k, v in self.__dict__.items()}


def json_number(value):
    """JSON-friendly float: inf/nan as strings."""
    value = float(value)
    if math.isfinite(value):
        return value
    return 'nan' if math.isnan(value) else ('inf' if value > 0 else '-inf')


def _wrap_deg(angle_deg):
    return (angle_deg + 180.0) % 360.0 - 180.0


def siso_margins(response, w_min: float, w_max: float, points: int = 3000) -> Margins:
    """Margins of a SISO loop from its frequency response on [w_min, w_max] rad/s.

    Gain crossovers |L| = 1 and phase crossovers arg L = -180 deg on a log grid, each
    refined with brentq.

    Parameters
    ----------
    response : callable
        w (array, rad/s) -> L(jw) (complex array), negative-feedback convention.
    w_min, w_max : float, rad/s
    points : int
        Grid points.

    Returns
    -------
    Margins
    """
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


def ss_response(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: float = 0.0,
                dt: Optional[float] = None):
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


def complex_list(values):
    return [[float(np.real(v)), float(np.imag(v))] for v in np.asarray(values).reshape(-1)]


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
        return {k: (json_number(v) if isinstance(v, float) else v)
                for k, v in self.__dict__.items()}


def lyapunov(A: np.ndarray, discrete: bool) -> LyapunovResult:
    """Solve eq. (54)'s first equation for a closed-loop matrix, Q = I.

    A^T P + P A = -Q (continuous) or A^T P A - P = -Q (discrete), in the balanced
    coordinates of scipy.linalg.matrix_balance (LyapunovResult).

    Parameters
    ----------
    A : (n, n) array
        The closed loop (1/s, or per sample when discrete).
    discrete : bool

    Returns
    -------
    LyapunovResult
    """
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


def _spectral_radius(A):
    return float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0


def gain_sweep(model):
    """(k_upper, k_lower): the compensation gain factors at which the sampled loop loses
    stability above and below the nominal 1 (eigenvalues on a log grid, then bisection);
    inf / 0 when it stays stable up to _GAIN_SWEEP_MAX / down to 1e-4."""
    Ao, Bo, Co = model.open_loop_discrete()
    BC = Bo @ Co

    def unstable(k):
        return _spectral_radius(Ao + k * BC) >= 1.0 - STABLE_TOL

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


def loci_margins(model, points=1500):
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
