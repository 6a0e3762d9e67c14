"""The serial module (2-DOF wrist), eqs. (2)-(10), per docs/assumptions.md A4-A7 and K1.
Pure numpy, vectorised over a leading sample axis. Everything in the world frame O-XYZ.

API (stable):
    sw = SerialWrist(robot)
    sw.tool_posture(tangent, normal) -> R_d (N,3,3) = [u v w], v = w x u (eq. 4, A4)
    sw.tool_center(S, w) -> O4 = S - R_d q2 = S - tool_length w       (eq. 5, A7)
    sw.o3_closed_form(O4, w) -> O3: the point of the circle (centre O4, radius d2, plane
        normal to w) closest to O1
    sw.o3_search(O4, w, step=None) -> O3: the paper's numerical search (eqs. 7-8, A5)
    sw.head_angles(O3, O4, w) -> (psi, phi): eq. (10) signed and wrapped into the psi range,
        eq. (9) signed about x3 (A6, K1)
    sw.inverse(S, w, tangent=None, method='closed_form'|'search', step=None) -> WristSolution
    sw.forward(R_p, O3, psi, phi) -> WristPose(O4, S, w, R_4)  serial forward kinematics;
        R_p the platform rotation in world axes (R_O_O1 @ R_p_fixed), O3 in world
    SerialWristError(ValueError): singular / ill-posed input; .sample_index, .reason
The wrist (A6, K1): head 1 turns x3 = R_p Rz(psi) e_x about z2; head 2 tilts the arm
O3 -> O4 about x3 by phi from O3 -> O1; R_4 = R_p Rz(psi) Rx(phi - pi/2) has y4 along the
arm and z4 = w. So arm = R_4 e_y, w = R_4 e_z, x3 = arm x w.
"""

from dataclasses import dataclass
from typing import Optional

import numpy as np
from numpy.typing import ArrayLike

from .frames import rot_x, rot_z
from .parallel import u_joint_rotation

__all__ = ['SerialWrist', 'SerialWristError', 'WristSolution', 'WristPose']

_P = [1, 2, 0]
_Q = [2, 0, 1]
_EPS_LENGTH = 1e-9      # m: below this a projection is "zero" (parallel vectors)
_TWO_PI = 2.0 * np.pi


def _cross(a, b):
    return a[..., _P] * b[..., _Q] - a[..., _Q] * b[..., _P]


def _dot(a, b):
    return np.einsum('...i,...i->...', a, b)


class SerialWristError(ValueError):
    """Singular or ill-posed input of the serial inverse solution."""

    def __init__(self, reason, sample_index=None):
        self.reason = reason
        self.sample_index = sample_index
        where = '' if sample_index is None else 'sample %d: ' % sample_index
        super().__init__(where + reason)


@dataclass(frozen=True, eq=False)
class WristSolution:
    O4: np.ndarray          # (N, 3) world
    O3: np.ndarray          # (N, 3) world
    psi: np.ndarray         # (N,) rad, first head
    phi: np.ndarray         # (N,) rad, second head
    R_p: np.ndarray         # (N, 3, 3) platform rotation, world axes
    R_d: Optional[np.ndarray] = None   # (N, 3, 3) tool posture [u v w] when a tangent is given


@dataclass(frozen=True, eq=False)
class WristPose:
    O4: np.ndarray      # (N, 3) world
    S: np.ndarray       # (N, 3) world, tool point
    w: np.ndarray       # (N, 3) world, spindle axis = surface normal at S
    R_4: np.ndarray     # (N, 3, 3) spindle frame: y4 along the arm O3 -> O4, z4 = w


def _first_bad(mask):
    bad = np.flatnonzero(mask)
    return int(bad[0]) if bad.size else None


def _unit(v, what):
    n = np.linalg.norm(v, axis=-1)
    k = _first_bad(~(n > _EPS_LENGTH))
    if k is not None:
        raise SerialWristError('%s is zero or not finite' % what, k)
    return v / n[..., None]


class SerialWrist:
    """The 2-DOF wrist of a robot model (module docstring); world frame O-XYZ, metres,
    radians; every method takes one sample (3,) or N samples (N, 3).

    Parameters
    ----------
    robot : RobotModel
        d2 (O3 -> O4), tool_length (O4 -> S), search_step, O1 and R_O_O1, the head_psi range.
    """

    def __init__(self, robot):
        self.robot = robot
        self.d2 = float(robot.serial.d2)
        self.tool_length = float(robot.serial.tool_length)
        self.search_step = float(robot.serial.search_step)
        self.O1 = np.array(robot.frames.fixed_platform_origin, float)   # world
        self.R0 = np.array(robot.frames.R_O_O1, float)
        self.psi_min = float(robot.limits.head_psi[0])

    @staticmethod
    def _batch(a):
        a = np.asarray(a, float)
        return (a[None], True) if a.ndim == 1 else (a, False)

    # ------------------------------------------------------------------ eqs. (3)-(5)
    def tool_posture(self, tangent: ArrayLike, normal: ArrayLike) -> np.ndarray:
        """Eq. (4) with A4: R_d = [u v w], w the unit normal, u the unit tangent (projected
        into the plane normal to w), v = w x u.

        Parameters
        ----------
        tangent, normal : array_like, (3,) or (N, 3)
            Path tangent and surface normal w (any length), world.

        Returns
        -------
        ndarray, (3, 3) or (N, 3, 3)
            R_d, columns u, v, w in world.

        Raises
        ------
        SerialWristError
            A zero normal, or a tangent zero or parallel to w.
        """
        t, single = self._batch(tangent)
        w = _unit(self._batch(normal)[0], 'the surface normal w')
        t = t - w * _dot(t, w)[:, None]
        n = np.linalg.norm(t, axis=-1)
        k = _first_bad(~(n > _EPS_LENGTH))
        if k is not None:
            raise SerialWristError('the path tangent is zero or parallel to the surface normal '
                                   'w: the tool posture (eq. 4) is undefined', k)
        u = t / n[:, None]
        R = np.stack([u, _cross(w, u), w], axis=-1)
        return R[0] if single else R

    def tool_center(self, S: ArrayLike, w: ArrayLike) -> np.ndarray:
        """Eq. (5): O4 = S - R_d q2 with q2 = (0, 0, tool_length) (A7): the tool centre O4
        (m, world) of the tool point S (m, world) and the unit spindle axis w."""
        return np.asarray(S, float) - self.tool_length * np.asarray(w, float)

    # ------------------------------------------------------------------ O3 (eqs. 6-8)
    def _projection(self, O4, w):
        r = self.O1 - O4
        p = r - w * _dot(r, w)[:, None]
        n = np.linalg.norm(p, axis=-1)
        k = _first_bad(~(n > _EPS_LENGTH))
        if k is not None:
            raise SerialWristError('O4 - O1 is parallel to the spindle axis w: every point of '
                                   'the O3 circle is equally far from O1 (unreachable O3)', k)
        return p, n

    def o3_closed_form(self, O4: ArrayLike, w: ArrayLike) -> np.ndarray:
        """The circle point closest to O1: O3 = O4 + d2 unit(P_w (O1 - O4)), P_w = E - w w^T.

        O4 (m) and w, (3,) or (N, 3), world; returns O3 (m, world) of the same shape.
        Raises SerialWristError when O4 - O1 is parallel to w (every circle point is as
        far from O1)."""
        O4, single = self._batch(O4)
        w = _unit(self._batch(w)[0], 'the spindle axis w')
        p, n = self._projection(O4, w)
        O3 = O4 + (self.d2 / n)[:, None] * p
        return O3[0] if single else O3

    def circle_basis(self, w):
        """Eq. (7) as corrected by A5: lambda1 = unit(w x E1), lambda2 = w x lambda1, E1 the
        world axis least parallel to w."""
        w = np.asarray(w, float)
        E1 = np.eye(3)[np.argmin(np.abs(w), axis=-1)]
        lam1 = _unit(_cross(w, E1), 'w x E1')
        return lam1, _cross(w, lam1)

    def o3_search(self, O4: ArrayLike, w: ArrayLike, step: Optional[float] = None,
                  chunk_elements: int = 2_000_000) -> np.ndarray:
        """The paper's numerical search (eqs. 7-8, A5): the scattered circle points
        O4 + d2 (lambda1 cos k sigma + lambda2 sin k sigma), k sigma in [0, 2 pi), and the one
        nearest O1. The squared distance of every point is evaluated as
        |O4 - O1|^2 + d2^2 + 2 d2 (cos . lambda1 + sin . lambda2) . (O4 - O1), which is the
        same number without building the points.

        Parameters
        ----------
        O4, w : array_like, (3,) or (N, 3)
            Tool centre (m) and spindle axis, world.
        step : float, optional
            sigma, rad in (0, pi) (default the model's serial.search_step).
        chunk_elements : int
            Scores evaluated at once (memory bound of the search).

        Returns
        -------
        ndarray, (3,) or (N, 3)
            O3, m, world: the circle point nearest O1 among the scattered ones.
        """
        O4, single = self._batch(O4)
        w = _unit(self._batch(w)[0], 'the spindle axis w')
        self._projection(O4, w)                       # same singular cases as the closed form
        sigma = self.search_step if step is None else float(step)
        if not 0.0 < sigma < np.pi:
            raise ValueError('search step must lie in (0, pi), got %r' % sigma)
        angles = np.arange(0.0, _TWO_PI - 0.5 * sigma, sigma)
        cos, sin = np.cos(angles), np.sin(angles)
        lam1, lam2 = self.circle_basis(w)
        r = O4 - self.O1
        A = _dot(lam1, r)
        B = _dot(lam2, r)
        best = np.empty(O4.shape[0], dtype=np.intp)
        rows = max(1, int(chunk_elements // angles.size))
        for start in range(0, O4.shape[0], rows):
            stop = start + rows
            score = A[start:stop, None] * cos + B[start:stop, None] * sin
            best[start:stop] = np.argmin(score, axis=1)
        O3 = O4 + self.d2 * (lam1 * cos[best][:, None] + lam2 * sin[best][:, None])
        return O3[0] if single else O3

    # ------------------------------------------------------------------ angles (eqs. 9-10)
    def platform_rotation(self, O3):
        """The platform rotation (world axes) when O3 is on the UP chain axis (A3, K2)."""
        r3 = (np.asarray(O3, float) - self.O1) @ self.R0
        return self.R0 @ u_joint_rotation(r3)

    def head_angles(self, O3: ArrayLike, O4: ArrayLike, w: ArrayLike):
        """(psi, phi) of A6/K1. phi: eq. (9) signed about x3 = unit(arm x w); psi: eq. (10),
        the signed angle from x2 to x3 about z2, wrapped into [psi_min, psi_min + 2 pi).

        O3, O4 (m) and w, (3,) or (N, 3), world; returns psi, phi in rad (floats or (N,))."""
        O3, single = self._batch(O3)
        O4 = self._batch(O4)[0]
        w = _unit(self._batch(w)[0], 'the spindle axis w')
        R_p = self.platform_rotation(O3)
        psi, phi = self._angles(R_p, O3, O4, w)
        return (psi[0], phi[0]) if single else (psi, phi)

    def _angles(self, R_p, O3, O4, w):
        arm = _unit(O4 - O3, 'the arm O3 -> O4')
        x3 = _unit(_cross(arm, w), 'arm x w')
        d = _unit(self.O1 - O3, 'O3 -> O1')
        phi = np.arctan2(_dot(x3, _cross(d, arm)), _dot(d, arm))          # eq. (9), signed
        psi = np.arctan2(_dot(R_p[..., 1], x3), _dot(R_p[..., 0], x3))     # eq. (10), signed
        return self.wrap_psi(psi), phi

    def wrap_psi(self, psi):
        """psi into the head's range [psi_min, psi_min + 2 pi)."""
        return self.psi_min + np.mod(np.asarray(psi, float) - self.psi_min, _TWO_PI)

    # ------------------------------------------------------------------ whole inverse / forward
    def inverse(self, S: ArrayLike, w: ArrayLike, tangent: Optional[ArrayLike] = None,
                method: str = 'closed_form', step: Optional[float] = None) -> WristSolution:
        """Eqs. (2)-(10): O4, O3, the platform rotation it implies, psi and phi.

        Parameters
        ----------
        S, w : array_like, (3,) or (N, 3)
            Tool point (m) and surface normal, world.
        tangent : array_like, optional
            Path tangent: with it R_d (eq. 4) is computed too.
        method : {'closed_form', 'search'}
            How O3 is found (o3_closed_form, or o3_search with `step`).

        Returns
        -------
        WristSolution
            O4, O3 (m, world), psi, phi (rad), R_p (platform rotation, world axes), R_d.
        """
        S, single = self._batch(S)
        w = _unit(self._batch(w)[0], 'the surface normal w')
        R_d = None if tangent is None else self.tool_posture(self._batch(tangent)[0], w)
        O4 = self.tool_center(S, w)
        if method == 'closed_form':
            O3 = self.o3_closed_form(O4, w)
        elif method == 'search':
            O3 = self.o3_search(O4, w, step)
        else:
            raise ValueError("method must be 'closed_form' or 'search', got %r" % (method,))
        R_p = self.platform_rotation(O3)
        psi, phi = self._angles(R_p, O3, O4, w)
        o = (lambda a: a[0]) if single else (lambda a: a)
        return WristSolution(O4=o(O4), O3=o(O3), psi=o(psi), phi=o(phi), R_p=o(R_p),
                             R_d=None if R_d is None else o(R_d))

    def forward(self, R_p: ArrayLike, O3: ArrayLike, psi: ArrayLike, phi: ArrayLike) -> WristPose:
        """Serial forward kinematics: R_4 = R_p Rz(psi) Rx(phi - pi/2), O4 = O3 + d2 y4,
        w = z4, S = O4 + tool_length w (eq. 5).

        Parameters
        ----------
        R_p : array_like, (3, 3) or (N, 3, 3)
            Platform rotation in world axes (R_O_O1 @ R_p of the fixed frame).
        O3 : array_like, (3,) or (N, 3)
            m, world.
        psi, phi : float or array_like (N,)
            Head angles, rad.

        Returns
        -------
        WristPose
            O4, S (m, world), w, R_4 (world).
        """
        R_p = np.asarray(R_p, float)
        single = R_p.ndim == 2
        R_p = R_p[None] if single else R_p
        O3 = np.atleast_2d(np.asarray(O3, float))
        R4 = R_p @ rot_z(np.atleast_1d(psi)) @ rot_x(np.atleast_1d(phi) - 0.5 * np.pi)
        w = R4[..., 2]
        O4 = O3 + self.d2 * R4[..., 1]
        S = O4 + self.tool_length * w
        o = (lambda a: a[0]) if single else (lambda a: a)
        return WristPose(O4=o(O4), S=o(S), w=o(w), R_4=o(R4))
