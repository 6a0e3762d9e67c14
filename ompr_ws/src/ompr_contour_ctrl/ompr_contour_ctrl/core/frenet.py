"""Frenet frame t, n, b and curvature radius rho of a path (eqs. 29-33), pure numpy.

The frame is computed from the geometric derivatives C' = dC/du and C'' = d2C/du2 of the
path in any regular parameter u (arc length, angle, ...), never from the time derivatives,
so that it stays defined where the tool is at rest (start and stop of a smooth time
scaling):

    t = C' / |C'|                                              eq. (30)
    kappa = |C' x C''| / |C'|^3,  rho = 1 / kappa              eq. (31)
    n = (C'' - (C'' . t) t) / |C'' - (C'' . t) t|              eq. (31): n = rho dt/ds
    b = t x n                                                  eq. (32)

With analytic C', C'' (every path of `trajectories`) the frame is the closed form.

Straight samples (kappa < STRAIGHT_CURVATURE) have no principal normal: there
n = sigma * unit(w x t), a fixed unit vector perpendicular to t in the surface tangent
plane (w the surface normal of eq. 3), rho = +inf, and b = t x n (= sigma * w on a flat
mirror). The orientation sigma = +-1 is held from the last curved sample before (or the
first one after, if the path starts straight; +1 if there is none), so that n does not
flip-flop on straight pieces and near inflection points, where the true Frenet normal is
undefined: across an inflection n changes side once, where |kappa| crosses the threshold.
For the paper's paths (line, counter-clockwise arc and spiral in the plane Z = 1097 mm)
this gives b = +Z = w everywhere.

`rotation_matrices(t, n, b)` is R_F = [t n b] of eq. (33) (columns), R_F^-1 = R_F^T.
"""

from dataclasses import dataclass
from typing import Optional

import numpy as np
from numpy.typing import ArrayLike

STRAIGHT_CURVATURE = 1e-6
"""1/m. Below this curvature (rho above 1000 km) a sample counts as straight."""


@dataclass
class FrenetFrames:
    """Unit tangent, principal normal, binormal (N, 3), curvature (N,) 1/m, rho (N,) m."""

    tangent: np.ndarray
    normal: np.ndarray
    binormal: np.ndarray
    curvature: np.ndarray
    curvature_radius: np.ndarray

    @property
    def straight(self):
        return ~np.isfinite(self.curvature_radius)

    def rotation_matrices(self):
        return rotation_matrices(self.tangent, self.normal, self.binormal)


def _unit(v):
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(norm > 0.0, norm, 1.0)


def _cross(a, b):
    """Row-wise cross product of (N, 3) arrays (explicit: np.cross only on 3-vectors)."""
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
                     a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=-1)


def curvature(d1: ArrayLike, d2: ArrayLike) -> np.ndarray:
    """kappa = |C' x C''| / |C'|^3 (eq. 31) for derivatives in any regular parameter:
    d1 = C' (N, 3), d2 = C'' (N, 3) in m per unit of the parameter; returns kappa (N,) 1/m."""
    d1 = np.atleast_2d(np.asarray(d1, dtype=float))
    d2 = np.atleast_2d(np.asarray(d2, dtype=float))
    speed = np.linalg.norm(d1, axis=-1)
    return np.linalg.norm(_cross(d1, d2), axis=-1) / speed ** 3


def _straight_perpendicular(t, w):
    """unit(w x t): perpendicular to t in the surface tangent plane (falls back to any
    perpendicular if t is parallel to w, which a path on the surface never is)."""
    m = _cross(w, t)
    norm = np.linalg.norm(m, axis=-1)
    bad = norm < 1e-12
    if np.any(bad):
        helper = np.where(np.abs(t[bad, 0:1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        m[bad] = _cross(helper, t[bad])
        norm[bad] = np.linalg.norm(m[bad], axis=-1)
    return m / norm[:, None]


def _held_sign(sign, curved):
    """Forward-fill the orientation of curved samples into straight ones (then back-fill)."""
    count = sign.shape[0]
    if not np.any(curved):
        return np.ones(count)
    index = np.where(curved, np.arange(count), -1)
    last = np.maximum.accumulate(index)
    first = int(np.argmax(curved))
    last = np.where(last < 0, first, last)
    return sign[last]


def frenet_frames(d1: ArrayLike, d2: ArrayLike, surface_normal: Optional[ArrayLike] = None,
                  straight_curvature: float = STRAIGHT_CURVATURE) -> FrenetFrames:
    """Frenet frames (eqs. 30-32) from C' and C'' (N, 3) in any regular parameter.

    Parameters
    ----------
    d1, d2 : array_like, (N, 3)
        C' and C'' of the path, world, in path order (for the orientation hold).
    surface_normal : array_like, (N, 3) or (3,), optional
        w, defines the normal of straight samples: +-unit(w x t), the side held from the
        previous curved sample (default +Z, the flat mirror's w).
    straight_curvature : float
        kappa (1/m) below which a sample counts as straight.

    Returns
    -------
    FrenetFrames
        t, n, b (N, 3) world; curvature kappa (N,) 1/m (0 when straight); curvature_radius
        rho (N,) m (inf when straight).

    Raises
    ------
    ValueError
        The path is not regular (zero or non-finite |C'|).
    """
    d1 = np.atleast_2d(np.asarray(d1, dtype=float))
    d2 = np.atleast_2d(np.asarray(d2, dtype=float))
    count = d1.shape[0]
    if surface_normal is None:
        w = np.tile([0.0, 0.0, 1.0], (count, 1))
    else:
        w = np.broadcast_to(np.asarray(surface_normal, dtype=float), (count, 3))
    speed = np.linalg.norm(d1, axis=-1)
    if np.any(speed <= 0.0) or not np.all(np.isfinite(speed)):
        raise ValueError('the path is not regular (zero or non-finite speed dC/du)')
    t = d1 / speed[:, None]                                          # eq. (30)
    kappa = np.linalg.norm(_cross(d1, d2), axis=-1) / speed ** 3     # eq. (31)
    normal_part = d2 - np.sum(d2 * t, axis=-1, keepdims=True) * t
    curved = kappa >= straight_curvature
    m = _straight_perpendicular(t, w)
    n = np.empty_like(t)
    nc = _unit(normal_part[curved])                                  # eq. (31)
    tc = t[curved]
    nc = _unit(nc - np.sum(nc * tc, axis=-1, keepdims=True) * tc)    # re-orthogonalised
    n[curved] = nc
    side = np.sign(np.sum(n[curved] * m[curved], axis=-1))
    sign = np.ones(count)
    sign[curved] = np.where(side == 0.0, 1.0, side)
    held = _held_sign(sign, curved)
    n[~curved] = held[~curved, None] * m[~curved]
    b = _cross(t, n)                                                 # eq. (32)
    rho = np.full(count, np.inf)
    rho[curved] = 1.0 / kappa[curved]
    kappa = np.where(curved, kappa, 0.0)
    return FrenetFrames(t, n, b, kappa, rho)


def frenet_frames_numeric(points: ArrayLike, surface_normal: Optional[ArrayLike] = None,
                          straight_curvature: float = STRAIGHT_CURVATURE) -> FrenetFrames:
    """Frenet frames of a sampled curve (N >= 3 points in path order, any regular
    sampling) by second-order finite differences: for measured or recorded data that has
    no analytic derivatives. Accuracy O(h^2) in the sample spacing h."""
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] < 3:
        raise ValueError('points must be (N >= 3, 3), got %s' % (points.shape,))
    d1 = np.gradient(points, axis=0, edge_order=2)
    d2 = np.gradient(d1, axis=0, edge_order=2)
    return frenet_frames(d1, d2, surface_normal, straight_curvature)


def rotation_matrices(t: ArrayLike, n: ArrayLike, b: ArrayLike) -> np.ndarray:
    """R_F = [t n b] (eq. 33), (N, 3, 3) with the frame vectors as columns."""
    return np.stack([np.asarray(t), np.asarray(n), np.asarray(b)], axis=-1)


def check_frames(frames: FrenetFrames) -> float:
    """Largest deviation from orthonormal and right-handed ([t n b] in SO(3)): the largest
    |R_F^T R_F - E| entry and |det R_F - 1|, dimensionless."""
    r = frames.rotation_matrices()
    gram = np.einsum('nji,njk->nik', r, r) - np.eye(3)
    det = np.linalg.det(r) - 1.0
    return float(max(np.max(np.abs(gram)), np.max(np.abs(det))))


# Closed forms for checks and documentation -------------------------------------------

def archimedean_curvature(a: float, theta: ArrayLike) -> np.ndarray:
    """kappa of the Archimedean spiral r = a theta at polar angle theta (rad):
    kappa = (2 + theta^2) / (a (1 + theta^2)^(3/2))."""
    theta = np.asarray(theta, dtype=float)
    return (2.0 + theta ** 2) / (a * (1.0 + theta ** 2) ** 1.5)


def archimedean_length(a: float, theta: ArrayLike) -> np.ndarray:
    """Arc length of r = a theta from 0 to theta: a/2 (theta sqrt(1+theta^2) + asinh theta)."""
    theta = np.asarray(theta, dtype=float)
    return 0.5 * a * (theta * np.sqrt(1.0 + theta ** 2) + np.arcsinh(theta))
