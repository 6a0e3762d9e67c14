"""Eq. (1): world O-XYZ <-> fixed O1-X1Y1Z1, and small rotation helpers. Vectorised.

API (stable):
    fixed_to_world(p_fixed, frames) -> p_world      eq. (1): P = q1 + R_O_O1 P1
    world_to_fixed(p_world, frames) -> p_fixed      P1 = R_O_O1^T (P - q1)
    fixed_to_world_vector(v_fixed, frames), world_to_fixed_vector(v_world, frames)
        (directions, velocities, accelerations: rotation only)
    rot_x(a), rot_y(a), rot_z(a) -> (..., 3, 3)     elementary rotations, any shape of angles
    skew(v) -> (..., 3, 3)                          [v]x, so skew(a) @ b = a x b
    cross(a, b) -> (..., 3)                         a x b, broadcasting
`frames` is a RobotModel or its `frames` member. Points are (..., 3) arrays.
"""

import math

import numpy as np
from numpy.typing import ArrayLike


def _frames(frames):
    return getattr(frames, 'frames', frames)


def fixed_to_world(p_fixed: ArrayLike, frames) -> np.ndarray:
    """Eq. (1): a point in O1-X1Y1Z1 -> the world frame O-XYZ, P = q1 + R_O_O1 P1.

    Parameters
    ----------
    p_fixed : array_like, (..., 3)
        P1, m, fixed frame.
    frames : RobotModel or its `frames`
        q1 = fixed_platform_origin (m, world) and R_O_O1.

    Returns
    -------
    ndarray, (..., 3)
        P, m, world.
    """
    f = _frames(frames)
    return np.asarray(p_fixed, float) @ f.R_O_O1.T + f.fixed_platform_origin


def world_to_fixed(p_world: ArrayLike, frames) -> np.ndarray:
    """Inverse of eq. (1): a world point P (..., 3) m -> P1 = R_O_O1^T (P - q1) (..., 3) m
    in the fixed frame O1-X1Y1Z1 (`frames` as for fixed_to_world)."""
    f = _frames(frames)
    return (np.asarray(p_world, float) - f.fixed_platform_origin) @ f.R_O_O1


def fixed_to_world_vector(v_fixed: ArrayLike, frames) -> np.ndarray:
    """A free vector (direction, velocity, acceleration) (..., 3), fixed frame -> world:
    R_O_O1 v (rotation only, units kept)."""
    return np.asarray(v_fixed, float) @ _frames(frames).R_O_O1.T


def world_to_fixed_vector(v_world: ArrayLike, frames) -> np.ndarray:
    """A free vector (..., 3), world -> fixed frame: R_O_O1^T v (rotation only)."""
    return np.asarray(v_world, float) @ _frames(frames).R_O_O1


def _rot(angle, axis):
    angle = np.asarray(angle, float)
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(angle.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    out[..., axis, axis] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    return out


def rot_x(angle: ArrayLike) -> np.ndarray:
    """Rotation matrices (..., 3, 3) about x by `angle` (rad, any shape ...)."""
    return _rot(angle, 0)


def rot_y(angle: ArrayLike) -> np.ndarray:
    """Rotation matrices (..., 3, 3) about y by `angle` (rad, any shape ...)."""
    return _rot(angle, 1)


def rot_z(angle: ArrayLike) -> np.ndarray:
    """Rotation matrices (..., 3, 3) about z by `angle` (rad, any shape ...)."""
    return _rot(angle, 2)


_SKEW_BASIS = np.zeros((3, 9))
for _k in range(3):
    _e = np.eye(3)[_k]
    _SKEW_BASIS[_k] = np.array([[0.0, -_e[2], _e[1]], [_e[2], 0.0, -_e[0]],
                                [-_e[1], _e[0], 0.0]]).reshape(9)
_SKEW_BASIS.setflags(write=False)


def skew(v: ArrayLike) -> np.ndarray:
    """[v]x of (..., 3) vectors: skew(a) @ b == np.cross(a, b). Exact (entries +-v_k, 0)."""
    v = np.asarray(v, float)
    return (v @ _SKEW_BASIS).reshape(v.shape + (3,))


_P = np.array([1, 2, 0])
_Q = np.array([2, 0, 1])


def cross(a: ArrayLike, b: ArrayLike) -> np.ndarray:
    """a x b over the last axis of (..., 3) arrays, broadcasting (fast for any size)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    if a.size + b.size <= 96:
        return (skew(a) @ b[..., None])[..., 0]
    return a[..., _P] * b[..., _Q] - a[..., _Q] * b[..., _P]


def quaternion_from_matrix(R: ArrayLike) -> np.ndarray:
    """Unit quaternion (x, y, z, w), shape (4,), of a rotation matrix R (3, 3) (Shepperd's
    method), w >= 0. Used for every recorded pose (plant node, batch bags); plain floats
    (it runs per step)."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = np.asarray(R, dtype=float).tolist()
    t = m00 + m11 + m22
    if t > 0.0:
        s = 2.0 * math.sqrt(t + 1.0)
        w, x = 0.25 * s, (m21 - m12) / s
        y, z = (m02 - m20) / s, (m10 - m01) / s
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        w, x = (m21 - m12) / s, 0.25 * s
        y, z = (m01 + m10) / s, (m02 + m20) / s
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        w, x = (m02 - m20) / s, (m01 + m10) / s
        y, z = 0.25 * s, (m12 + m21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        w, x = (m10 - m01) / s, (m02 + m20) / s
        y, z = (m12 + m21) / s, 0.25 * s
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    q = np.array([x / norm, y / norm, z / norm, w / norm])
    return -q if q[3] < 0.0 else q
