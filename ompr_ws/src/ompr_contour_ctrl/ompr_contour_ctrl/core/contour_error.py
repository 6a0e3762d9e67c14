"""Contour error estimators, eqs. (29)-(35) and (39) (pure numpy / plain floats).

Notation (paper section 3): D the reference point of the ideal path with its Frenet frame
R_F = [t n b] and curvature radius rho; A the actual tool point; the tracking error
E_d = A - D (world frame); its Frenet components  E_F = (E_t, E_n, E_b) = R_F^T E_d
(eq. 33, T_W). Every estimator returns the contour error vector eps from the actual point A
to the nearest point of a model of the path (the correction the controller wants), in the
Frenet frame of D and in the world frame (eps_world = R_F eps_frenet, eq. 33/42):

- ``tangential``: the tangent line at D:  eps = (0, -E_n, -E_b).
- ``osculating_circle``: the osculating circle at D (centre D + rho n in the osculating
  plane), eq. (35):  eps = (0, 0, -E_b) + (rho / sqrt(E_t^2 + (E_n - rho)^2) - 1)
  (E_t, E_n - rho, 0)  =  K E_F + delta of eq. (39) with H = rho / sqrt(...) - 1.
  Written with the curvature kappa = 1 / rho so that it is exact and stable for any rho,
  rho = +inf giving exactly the tangential estimate:
      D = sqrt((kappa E_t)^2 + (kappa E_n - 1)^2),
      q = (2 E_n - kappa (E_t^2 + E_n^2)) / ((1 + D) D),
      H = kappa q,  H rho = q,   eps = (kappa q E_t, kappa q E_n - q, -E_b).
  At the centre of curvature (D = 0) every circle point is nearest; we return D itself.
- ``exact``: the nearest point of the exact path (Path.nearest), the reference.

The vectorised functions take (N, 3) arrays. `osculating_circle_1` and `tangential_1` are
the cheap single-sample versions for the 1 ms control loop (plain floats, no numpy).
"""

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
from numpy.typing import ArrayLike

ESTIMATORS = ('tangential', 'osculating_circle', 'exact')


@dataclass
class ContourErrorEstimate:
    """eps from the actual point to the path model: error_frenet (N, 3) in (t, n, b) of the
    reference sample, error_world (N, 3), magnitude (N,) |eps|, in_plane_magnitude (N,)
    |eps| in the surface tangent plane (A9; None without surface normals)."""

    estimator: str
    error_frenet: np.ndarray
    error_world: np.ndarray
    magnitude: np.ndarray
    in_plane_magnitude: Optional[np.ndarray] = None


def frenet_components(vectors, t, n, b):
    """R_F^T v (eq. 33, T_W): Frenet components (N, 3) of world vectors (N, 3)."""
    v = np.atleast_2d(vectors)
    return np.stack([np.sum(v * t, axis=-1), np.sum(v * n, axis=-1), np.sum(v * b, axis=-1)],
                    axis=-1)


def world_vectors(components, t, n, b):
    """R_F c (eq. 33/42): world vectors (N, 3) of Frenet components (N, 3)."""
    c = np.atleast_2d(components)
    return c[:, 0:1] * t + c[:, 1:2] * n + c[:, 2:3] * b


def curvature_of(curvature_radius):
    """kappa = 1 / rho with rho = +inf -> 0 (straight)."""
    rho = np.asarray(curvature_radius, dtype=float)
    with np.errstate(divide='ignore'):
        return np.where(np.isfinite(rho), 1.0 / rho, 0.0)


def tangential(error_frenet):
    """Tangent-line estimate in the Frenet frame: (0, -E_n, -E_b)."""
    e = np.atleast_2d(np.asarray(error_frenet, dtype=float))
    return np.stack([np.zeros(e.shape[0]), -e[:, 1], -e[:, 2]], axis=-1)


def osculating_gain(error_frenet, curvature_radius):
    """(H, H rho) of eq. (39) in the stable curvature form (finite for rho = inf).

    K = diag(H, H, -1), delta = (0, -H rho, 0), eps = K E_F + delta.
    """
    e = np.atleast_2d(np.asarray(error_frenet, dtype=float))
    kappa = curvature_of(curvature_radius)
    et, en = e[:, 0], e[:, 1]
    d = np.sqrt((kappa * et) ** 2 + (kappa * en - 1.0) ** 2)
    with np.errstate(divide='ignore', invalid='ignore'):
        q = (2.0 * en - kappa * (et * et + en * en)) / ((1.0 + d) * d)
    return kappa * q, q, d


def osculating_circle(error_frenet, curvature_radius):
    """Osculating-circle estimate eq. (35) / (39) in the Frenet frame, (N, 3)."""
    e = np.atleast_2d(np.asarray(error_frenet, dtype=float))
    h, h_rho, d = osculating_gain(e, curvature_radius)
    with np.errstate(invalid='ignore'):
        eps = np.stack([h * e[:, 0], h * e[:, 1] - h_rho, -e[:, 2]], axis=-1)  # eq. (39)
    centre = d == 0.0
    if np.any(centre):
        eps[centre] = -e[centre]          # A at the centre of curvature: take D itself
    return eps


def eq35_direct(error_frenet, curvature_radius):
    """Eq. (35) literally (for checks; loses precision for large rho, fails at inf)."""
    e = np.atleast_2d(np.asarray(error_frenet, dtype=float))
    rho = np.asarray(curvature_radius, dtype=float)
    et, en, eb = e[:, 0], e[:, 1], e[:, 2]
    factor = rho / np.sqrt(et ** 2 + (en - rho) ** 2) - 1.0
    return np.stack([factor * et, factor * (en - rho), -eb], axis=-1)


def _finish(estimator, eps_frenet, t, n, b, surface_normal):
    eps_world = world_vectors(eps_frenet, t, n, b)
    in_plane = None
    if surface_normal is not None:
        w = np.broadcast_to(surface_normal, eps_world.shape)
        in_plane = np.linalg.norm(eps_world - np.sum(eps_world * w, axis=-1, keepdims=True) * w,
                                  axis=-1)
    return ContourErrorEstimate(estimator, eps_frenet, eps_world,
                                np.linalg.norm(eps_world, axis=-1), in_plane)


def estimate(actual: ArrayLike, reference: ArrayLike, tangent: ArrayLike, normal: ArrayLike,
             binormal: ArrayLike, curvature_radius: ArrayLike,
             estimator: str = 'osculating_circle', path=None,
             reference_parameter: Optional[ArrayLike] = None, window: Optional[float] = None,
             surface_normal: Optional[ArrayLike] = None) -> ContourErrorEstimate:
    """Contour error of actual points against reference samples with their Frenet frames,
    world frame: E_F = R_F^T (A - D) (eq. 33), then the estimator's eps (eq. 35/39).

    Parameters
    ----------
    actual, reference : array_like, (N, 3)
        Actual tool points A and reference points D, m, world.
    tangent, normal, binormal : array_like, (N, 3)
        The reference's Frenet frame R_F = [t n b] (eqs. 30-32), world.
    curvature_radius : array_like, (N,)
        rho, m (inf on straight segments).
    estimator : {'osculating_circle', 'tangential', 'exact'}
        Eq. (35)/(39) on the osculating circle, the tangent line, or the nearest point of
        the exact path.
    path : trajectories.Path, optional
        Needed by 'exact'.
    reference_parameter : array_like, (N,), optional
        With `window` (m): the nearest point is searched within `window` of arc length of
        the reference's native parameter (else globally).
    surface_normal : array_like, (N, 3) or (3,), optional
        w: gives the in-plane magnitude (A9).

    Returns
    -------
    ContourErrorEstimate
        error_frenet, error_world (N, 3) m, magnitude (N,) m, in_plane_magnitude.
    """
    actual = np.atleast_2d(np.asarray(actual, dtype=float))
    reference = np.atleast_2d(np.asarray(reference, dtype=float))
    t, n, b = (np.atleast_2d(np.asarray(v, dtype=float)) for v in (tangent, normal, binormal))
    if estimator == 'exact':
        if path is None:
            raise ValueError("estimator 'exact' needs the exact path")
        if reference_parameter is not None and window is not None:
            near = path.nearest(actual, near=reference_parameter, window=window)
        else:
            near = path.nearest(actual)
        eps_frenet = frenet_components(near.vector, t, n, b)
        return _finish('exact', eps_frenet, t, n, b, surface_normal)
    error_frenet = frenet_components(actual - reference, t, n, b)        # eq. (33)
    if estimator == 'tangential':
        eps_frenet = tangential(error_frenet)
    elif estimator == 'osculating_circle':
        eps_frenet = osculating_circle(error_frenet, curvature_radius)
    else:
        raise ValueError('unknown estimator %r (known: %s)' % (estimator, ', '.join(ESTIMATORS)))
    return _finish(estimator, eps_frenet, t, n, b, surface_normal)


def estimate_samples(actual: ArrayLike, samples, estimator: str = 'osculating_circle',
                     path=None, window: Optional[float] = None) -> ContourErrorEstimate:
    """`estimate` against a TaskSamples reference: actual (N, 3) m, world, sample k against
    reference sample k; its surface normals give the in-plane magnitude."""
    u = None
    if estimator == 'exact' and window is not None and path is not None:
        u = path.nearest(samples.position).parameter
    return estimate(actual, samples.position, samples.tangent, samples.normal,
                    samples.binormal, samples.curvature_radius, estimator, path, u, window,
                    samples.surface_normal)


# -------------------------------------------------------------------------------------
# Single-sample versions (control loop): plain floats, no numpy calls
# -------------------------------------------------------------------------------------

def osculating_circle_1(e, t, n, b, rho):
    """Eq. (35)/(39) for one sample. e = A - D (world), t, n, b the Frenet vectors (any
    3-sequences of floats), rho the curvature radius (inf for straight).

    Returns (eps_frenet, eps_world) as tuples of 3 floats.
    """
    ex, ey, ez = e
    tx, ty, tz = t
    nx, ny, nz = n
    bx, by, bz = b
    et = ex * tx + ey * ty + ez * tz                # eq. (33): E_F = R_F^T E_d
    en = ex * nx + ey * ny + ez * nz
    eb = ex * bx + ey * by + ez * bz
    kappa = 1.0 / rho if rho != math.inf else 0.0
    ke = kappa * en - 1.0
    d = math.sqrt(kappa * kappa * et * et + ke * ke)
    if d == 0.0:
        ft, fn, fb = -et, -en, -eb
    else:
        q = (2.0 * en - kappa * (et * et + en * en)) / ((1.0 + d) * d)
        h = kappa * q
        ft, fn, fb = h * et, h * en - q, -eb         # eq. (39): K E_F + delta
    return ((ft, fn, fb),
            (ft * tx + fn * nx + fb * bx, ft * ty + fn * ny + fb * by, ft * tz + fn * nz + fb * bz))


def tangential_1(e, t, n, b):
    """Tangent-line estimate for one sample: eps_frenet = (0, -E_n, -E_b)."""
    ex, ey, ez = e
    nx, ny, nz = n
    bx, by, bz = b
    en = ex * nx + ey * ny + ez * nz
    eb = ex * bx + ey * by + ez * bz
    return ((0.0, -en, -eb),
            (-en * nx - eb * bx, -en * ny - eb * by, -en * nz - eb * bz))
