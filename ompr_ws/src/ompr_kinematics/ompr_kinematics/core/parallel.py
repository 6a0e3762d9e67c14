"""The 3UPS+UP parallel module, eqs. (11)-(24), with r2 (O2 in the fixed frame) as task
coordinates. Pure numpy; every function takes a leading sample axis (N, 3) or one (3,).

API (stable):
    pm = ParallelModule(robot)
    pm.inverse(r2) -> ParallelPose(legs (N,3), up_length (N,), e_L (N,3), R_p (N,3,3),
                                   leg_directions (N,3,3) rows e_i, hinge_vectors (N,3,3)
                                   rows r_ui = R_p u_i, platform_angles (N,2) alpha, beta)
    pm.leg_lengths(r2) -> (N,3)                                   eq. (12)
    pm.forward(legs, r2_guess=None, tol=1e-12, max_iterations=30, step_tol=1e-7) -> r2  Newton;
        raises ForwardKinematicsError(iterations, residual)
    pm.task_state(legs, legs_dot, r2_guess=None) -> (r2, r2dot)
    pm.jacobian(r2) -> J (N,3,3)           Ldot = J r2dot, exact for the U joint (eq. 18, K3)
    pm.paper_jacobian(r2) -> J of eq. (18)/(37) literally (no twist of the U joint)
    pm.jacobian_dot(r2, r2dot) -> dJ/dt (N,3,3)
    pm.platform_rotation(r2) -> R_p = Rx(alpha) Ry(beta) (N,3,3), z2 = e_L
    u_joint_rotation(axis) -> the same R_p from any vector along e_L (module function)
    pm.platform_angular_velocity(r2, r2dot), pm.platform_angular_acceleration(r2, r2dot, r2ddot)
    pm.paper_platform_angular_velocity(r2, r2dot)                 eq. (15), for comparison
    pm.leg_velocities(r2, r2dot), pm.leg_accelerations(r2, r2dot, r2ddot)   eq. (18)
    pm.leg_angular_velocities(r2, r2dot) (N,3,3), pm.leg_angular_accelerations(...)  (19)-(20)
    pm.body_jacobians(r2, r2dot=None) -> BodyJacobians (Jv, Jw, Jv_dot, Jw_dot: (N,8,3,3))
    pm.com_positions(r2) (N,8,3); pm.com_velocities(r2, r2dot) -> (v (N,8,3), omega (N,8,3));
    pm.com_accelerations(r2, r2dot, r2ddot) -> (a (N,8,3), omega_dot (N,8,3))   (21)-(24)
    BODY_NAMES: moving_body, up_outer_tube, cylinder1..3, rod1..3
All vectors in the fixed frame O1-X1Y1Z1. Unbatched (3,) input gives unbatched output.
"""

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
from numpy.typing import ArrayLike

from .frames import cross, skew

__all__ = ['ParallelModule', 'ParallelPose', 'BodyJacobians', 'ForwardKinematicsError',
           'BODY_NAMES', 'u_joint_rotation']

BODY_NAMES = ('moving_body', 'up_outer_tube', 'cylinder1', 'cylinder2', 'cylinder3',
              'rod1', 'rod2', 'rod3')

_I3 = np.eye(3)


def _mv(A, x):
    """Matrix (..., 3, 3) times vector (..., 3)."""
    return (A @ x[..., None])[..., 0]


def u_joint_rotation(axis):
    """R_p = Rx(alpha) Ry(beta) of the UP chain's U joint at O1 whose z axis is along
    `axis` (N, 3) or (3,), any length (fixed frame). Columns x2, y2, z2 = unit(axis)."""
    a = np.asarray(axis, float)
    x, y, z = a[..., 0], a[..., 1], a[..., 2]
    rho = np.sqrt(y * y + z * z)
    L = np.sqrt(rho * rho + x * x)
    zero = np.zeros_like(x)
    x2 = np.stack([rho / L, -x * y / (rho * L), -x * z / (rho * L)], axis=-1)
    y2 = np.stack([zero, z / rho, -y / rho], axis=-1)
    return np.stack([x2, y2, a / L[..., None]], axis=-1)


class ForwardKinematicsError(RuntimeError):
    """Newton iteration of the forward kinematics did not converge."""

    def __init__(self, iterations, residual, legs):
        self.iterations = int(iterations)
        self.residual = float(residual)
        self.legs = np.array(legs, float)
        super().__init__(
            'parallel forward kinematics did not converge after %d Newton iterations: '
            'leg length residual %.3e m (legs %s m)' % (
                self.iterations, self.residual,
                np.array2string(self.legs.reshape(-1, 3)[:3], precision=6)))


@dataclass(frozen=True, eq=False)
class ParallelPose:
    legs: np.ndarray             # (N, 3) l_i, m (eq. 12)
    up_length: np.ndarray        # (N,) L2, m (eq. 13)
    e_L: np.ndarray              # (N, 3) unit UP chain direction = z2
    R_p: np.ndarray              # (N, 3, 3) platform rotation, fixed frame
    leg_directions: np.ndarray   # (N, 3, 3) rows e_i
    hinge_vectors: np.ndarray    # (N, 3, 3) rows r_ui = R_p u_i
    platform_angles: np.ndarray  # (N, 2) U joint angles alpha (about X1), beta (about y')


@dataclass(frozen=True, eq=False)
class BodyJacobians:
    """v_com[b] = Jv[b] r2dot, omega[b] = Jw[b] r2dot (fixed frame); *_dot their rates."""
    Jv: np.ndarray
    Jw: np.ndarray
    Jv_dot: np.ndarray
    Jw_dot: np.ndarray
    names: tuple = BODY_NAMES


class _Geo:
    """Position-level quantities of N samples (internal)."""
    __slots__ = ('r', 'x', 'y', 'z', 'q', 'rho', 'L', 'e', 'y2', 'R', 'ru', 's', 'l', 'E',
                 'ga', 'gb', 'W', 'c', 'J')


class ParallelModule:
    """Kinematics of the 3UPS+UP module. The platform turns with the UP chain's U joint at
    O1: first about X1 by alpha, then about the rotated y by beta: R_p = Rx(alpha) Ry(beta),
    so z2 = e_L (K2).

    Task coordinates r2: O2 in the fixed frame O1-X1Y1Z1 (m); every method takes one
    sample (3,) or N samples (N, 3) and returns arrays without / with the leading N axis.

    Parameters
    ----------
    robot : RobotModel
        parallel.fixed_hinges U_i, platform_hinges u_i (m), d1, and the leg limits (the
        home pose, start of forward's Newton iteration).
    """

    body_names = BODY_NAMES

    def __init__(self, robot):
        self.robot = robot
        geo = robot.parallel
        self.U = np.array(geo.fixed_hinges, float)          # (3, 3) rows U_i, fixed frame
        self.u = np.array(geo.platform_hinges, float)       # (3, 3) rows u_i, platform frame
        self.d1 = float(geo.d1)
        self._hinge_pairs = tuple((tuple(map(float, u)), tuple(map(float, U)))
                                  for u, U in zip(self.u, self.U))
        legs = robot.limits.leg_length
        self._home_legs = legs.mean(axis=1)
        radial = np.linalg.norm(self.U[:, :2] - self.u[:, :2], axis=1).mean()
        height = np.sqrt(max(self._home_legs.mean() ** 2 - radial ** 2, 1e-6))
        self.home_r2 = np.array([0.0, 0.0, height])

    # ------------------------------------------------------------------ internals
    @staticmethod
    def _batch(a):
        a = np.asarray(a, float)
        return (a[None], True) if a.ndim == 1 else (a, False)

    def _geo(self, r, with_jacobian=True):
        g = _Geo()
        g.r = r
        n = r.shape[0]
        x, y, z = r[:, 0], r[:, 1], r[:, 2]
        q = y * y + z * z
        rho = np.sqrt(q)
        L = np.sqrt(q + x * x)
        g.x, g.y, g.z, g.q, g.rho, g.L = x, y, z, q, rho, L
        inv_L = 1.0 / L
        e = r * inv_L[:, None]
        # R_p = Rx(alpha) Ry(beta): cos(alpha) = z/rho, sin(alpha) = -y/rho,
        # sin(beta) = x/L, cos(beta) = rho/L; columns x2, y2, z2 = e_L.
        R = np.empty((n, 3, 3))
        k = x * inv_L / rho
        R[:, 0, 0] = rho * inv_L
        R[:, 1, 0] = -y * k
        R[:, 2, 0] = -z * k
        R[:, 0, 1] = 0.0
        R[:, 1, 1] = z / rho
        R[:, 2, 1] = -y / rho
        R[:, :, 2] = e
        ru = self.u @ R.transpose(0, 2, 1)                     # rows R_p u_i
        s = r[:, None, :] + ru - self.U                        # eq. (11): l_i e_i
        l = np.sqrt((s * s).sum(-1))                           # eq. (12)
        E = s / l[:, :, None]
        g.e, g.y2, g.R, g.ru, g.s, g.l, g.E = e, R[:, :, 1], R, ru, s, l, E
        if with_jacobian:
            # omega = W r2dot = alpha_dot X1 + beta_dot y2, with the gradients of
            # alpha = atan2(-y, z) and beta = atan2(x, rho).
            ga = np.empty((n, 3))
            ga[:, 0] = 0.0
            ga[:, 1] = -z / q
            ga[:, 2] = y / q
            gb = np.empty((n, 3))
            gb[:, 0] = q
            gb[:, 1] = -x * y
            gb[:, 2] = -x * z
            gb *= (inv_L * inv_L / rho)[:, None]
            W = R[:, :, 1, None] * gb[:, None, :]
            W[:, 0, :] += ga
            c = cross(ru, E)                                   # r_ui x e_i
            g.ga, g.gb, g.W, g.c = ga, gb, W, c
            g.J = E + c @ W                                    # exact eq. (18)
        return g

    def _rates(self, g, v):
        """Velocity-level quantities (dict) for velocities v (N, 3)."""
        x, y, z, q, rho, L = g.x, g.y, g.z, g.q, g.rho, g.L
        n = x.shape[0]
        vx, vy, vz = v[:, 0], v[:, 1], v[:, 2]
        omega = _mv(g.W, v)                                    # platform angular velocity
        adot = (g.ga * v).sum(-1)
        yvy_zvz = y * vy + z * vz
        qdot = 2.0 * yvy_zvz
        ga_dot = np.empty((n, 3))
        ga_dot[:, 0] = 0.0
        ga_dot[:, 1] = -vz
        ga_dot[:, 2] = vy
        ga_dot -= g.ga * qdot[:, None]
        ga_dot /= q[:, None]
        # gb = nb / D with nb = (q, -x y, -x z), D = L^2 rho
        D = L * L * rho
        Ddot_D = 2.0 * (g.r * v).sum(-1) / (L * L) + yvy_zvz / q
        gb_dot = np.empty((n, 3))
        gb_dot[:, 0] = qdot
        gb_dot[:, 1] = -(vx * y + x * vy)
        gb_dot[:, 2] = -(vx * z + x * vz)
        gb_dot /= D[:, None]
        gb_dot -= g.gb * Ddot_D[:, None]
        y2_dot = np.empty((n, 3))                              # alpha_dot (0, y, z) / rho
        y2_dot[:, 0] = 0.0
        y2_dot[:, 1:] = g.r[:, 1:] * (adot / rho)[:, None]
        W_dot = y2_dot[:, :, None] * g.gb[:, None, :] + g.y2[:, :, None] * gb_dot[:, None, :]
        W_dot[:, 0, :] += ga_dot
        ru_dot = cross(omega[:, None, :], g.ru)
        s_dot = v[:, None, :] + ru_dot
        l_dot = (g.E * s_dot).sum(-1)
        E_dot = (s_dot - g.E * l_dot[:, :, None]) / g.l[:, :, None]
        c_dot = cross(ru_dot, g.E) + cross(g.ru, E_dot)
        J_dot = E_dot + c_dot @ g.W + g.c @ W_dot
        return dict(omega=omega, W_dot=W_dot, ru_dot=ru_dot, s_dot=s_dot, l_dot=l_dot,
                    E_dot=E_dot, J_dot=J_dot)

    def _scalar_legs_jacobian(self, x, y, z, full=False):
        """One sample in plain floats (the 1 ms loop's hot path): leg lengths (3 floats) and
        the exact J (3 rows of 3 floats); with `full` also R_p and W (rows) and L2.
        Same formulas as _geo; the tests compare them."""
        q = y * y + z * z
        rho = math.sqrt(q)
        L = math.sqrt(q + x * x)
        iL = 1.0 / L
        irho = 1.0 / rho
        k = x * iL * irho
        # R_p columns x2 = (rho/L, -x y/(rho L), -x z/(rho L)), y2 = (0, z, -y)/rho, e_L
        r00, r10, r20 = rho * iL, -y * k, -z * k
        r11, r21 = z * irho, -y * irho
        r02, r12, r22 = x * iL, y * iL, z * iL
        iq = 1.0 / q
        ga1, ga2 = -z * iq, y * iq
        kb = iL * iL * irho
        gb0, gb1, gb2 = q * kb, -x * y * kb, -x * z * kb
        legs = []
        rows = []
        for (ux, uy, uz), (Ux, Uy, Uz) in self._hinge_pairs:
            rx = r00 * ux + r02 * uz
            ry = r10 * ux + r11 * uy + r12 * uz
            rz = r20 * ux + r21 * uy + r22 * uz
            sx, sy, sz = x + rx - Ux, y + ry - Uy, z + rz - Uz
            l = math.sqrt(sx * sx + sy * sy + sz * sz)
            il = 1.0 / l
            ex, ey, ez = sx * il, sy * il, sz * il
            c0 = ry * ez - rz * ey
            c1 = rz * ex - rx * ez
            c2 = rx * ey - ry * ex
            # J_i = e_i + c_i W, W rows: (0, ga1, ga2), r11 gb, r21 gb
            m = c1 * r11 + c2 * r21
            legs.append(l)
            rows.append((ex + m * gb0, ey + c0 * ga1 + m * gb1, ez + c0 * ga2 + m * gb2))
        if full:
            R = ((r00, 0.0, r02), (r10, r11, r12), (r20, r21, r22))
            W = ((0.0, ga1, ga2), (r11 * gb0, r11 * gb1, r11 * gb2),
                 (r21 * gb0, r21 * gb1, r21 * gb2))
            return legs, rows, R, W, L
        return legs, rows

    @staticmethod
    def _solve3(rows, f):
        """Solve J dx = f for one 3x3 system (Cramer's rule on floats)."""
        (a, b, c), (d, e, g), (h, i, j) = rows
        A = e * j - g * i
        B = g * h - d * j
        C = d * i - e * h
        det = a * A + b * B + c * C
        f0, f1, f2 = f
        x0 = (f0 * A + f1 * (c * i - b * j) + f2 * (b * g - c * e)) / det
        x1 = (f0 * B + f1 * (a * j - c * h) + f2 * (c * d - a * g)) / det
        x2 = (f0 * C + f1 * (b * h - a * i) + f2 * (a * e - b * d)) / det
        return x0, x1, x2

    def _forward_scalar(self, legs, guess, tol, max_iterations, step_tol):
        x, y, z = (float(c) for c in guess)
        t0, t1, t2 = (float(c) for c in legs)
        residual = math.inf
        for iteration in range(1, max_iterations + 1):
            (l0, l1, l2), rows = self._scalar_legs_jacobian(x, y, z)
            f = (l0 - t0, l1 - t1, l2 - t2)
            residual = max(abs(f[0]), abs(f[1]), abs(f[2]))
            if residual <= tol:
                return np.array([x, y, z])
            if not residual < 1.0:
                break
            d0, d1, d2 = self._solve3(rows, f)
            x, y, z = x - d0, y - d1, z - d2
            if max(abs(d0), abs(d1), abs(d2)) <= step_tol:
                return np.array([x, y, z])
        raise ForwardKinematicsError(iteration, residual, legs)

    @staticmethod
    def _out(a, single):
        return a[0] if single else a

    # ------------------------------------------------------------------ position level
    def inverse(self, r2: ArrayLike) -> ParallelPose:
        """Eqs. (11)-(13): leg lengths, L2, e_L, the platform rotation and leg directions.

        Parameters
        ----------
        r2 : array_like, (3,) or (N, 3)
            O2 in the fixed frame, m.

        Returns
        -------
        ParallelPose
            legs l_i (m), up_length L2 (m), e_L, R_p, leg_directions e_i, hinge_vectors
            r_ui (m), platform_angles (alpha, beta) rad; fixed frame.
        """
        r, single = self._batch(r2)
        g = self._geo(r, with_jacobian=False)
        alpha = np.arctan2(-g.y, g.z)
        beta = np.arctan2(g.x, g.rho)
        o = lambda a: self._out(a, single)  # noqa: E731
        return ParallelPose(legs=o(g.l), up_length=o(g.L), e_L=o(g.e), R_p=o(g.R),
                            leg_directions=o(g.E), hinge_vectors=o(g.ru),
                            platform_angles=o(np.stack([alpha, beta], axis=-1)))

    def leg_lengths(self, r2: ArrayLike) -> np.ndarray:
        """Eq. (12): leg lengths l_i (m), (3,) or (N, 3), at r2 (m, fixed frame)."""
        r, single = self._batch(r2)
        return self._out(self._geo(r, with_jacobian=False).l, single)

    def platform_rotation(self, r2: ArrayLike) -> np.ndarray:
        """R_p = Rx(alpha) Ry(beta) (fixed frame), (3, 3) or (N, 3, 3), at r2 (m)."""
        r, single = self._batch(r2)
        return self._out(self._geo(r, with_jacobian=False).R, single)

    def forward(self, legs: ArrayLike, r2_guess: Optional[ArrayLike] = None, tol: float = 1e-12,
                max_iterations: int = 30, step_tol: float = 1e-7) -> np.ndarray:
        """r2 from leg lengths by Newton iteration on eq. (12) with the exact J.

        `r2_guess` (a warm start, e.g. the previous sample) defaults to the home pose.
        Converged when every leg residual is below `tol` (m), or right after a Newton step
        no larger than `step_tol` (m): quadratic convergence then leaves an error of the
        order of step_tol^2 / l (1e-14 m), so no further evaluation is spent on it.
        Raises ForwardKinematicsError(iterations, residual) otherwise.

        Parameters
        ----------
        legs : array_like, (3,) or (N, 3)
            Leg lengths, m.
        r2_guess : array_like, (3,) or (N, 3), optional
            Start of the iteration, m, fixed frame (default home_r2).
        tol, step_tol : float
            Leg residual and Newton step at convergence, m.
        max_iterations : int
            Newton steps at most.

        Returns
        -------
        ndarray, (3,) or (N, 3)
            r2, m, fixed frame.
        """
        target, single = self._batch(legs)
        if single:
            guess = self.home_r2 if r2_guess is None else np.asarray(r2_guess, float)
            if guess.shape == (3,):
                return self._forward_scalar(target[0], guess, tol, max_iterations, step_tol)
        if r2_guess is None:
            r = np.broadcast_to(self.home_r2, target.shape).copy()
        else:
            r = np.array(np.broadcast_to(np.asarray(r2_guess, float), target.shape))
        residual = np.inf
        for iteration in range(1, max_iterations + 1):
            g = self._geo(r)
            f = g.l - target
            residual = float(np.abs(f).max()) if f.size else 0.0
            if residual <= tol:
                return self._out(r, single)
            if not residual < 1.0:          # diverged, or NaN: outside the workspace
                break
            step = np.linalg.solve(g.J, f[:, :, None])[:, :, 0]
            r = r - step
            if float(np.abs(step).max()) <= step_tol:
                return self._out(r, single)
        raise ForwardKinematicsError(iteration, residual, target)

    def task_state(self, legs: ArrayLike, legs_dot: ArrayLike,
                   r2_guess: Optional[ArrayLike] = None):
        """(r2, r2dot) from leg lengths (m) and rates (m/s): forward kinematics, then
        r2dot = J^-1 Ldot (eq. 18); m and m/s, fixed frame."""
        r2 = self.forward(legs, r2_guess)
        r, single = self._batch(r2)
        ld, _ = self._batch(legs_dot)
        J = self._geo(r).J
        return self._out(r, single), self._out(np.linalg.solve(J, ld[:, :, None])[:, :, 0],
                                               single)

    # ------------------------------------------------------------------ Jacobians
    def jacobian(self, r2: ArrayLike) -> np.ndarray:
        """Exact J (eq. 18): Ldot = J r2dot, rows e_i^T + (r_ui x e_i)^T W.

        r2 (3,) or (N, 3), m, fixed frame; returns J (3, 3) or (N, 3, 3), dimensionless
        (m of leg per m of O2 displacement)."""
        r2 = np.asarray(r2, float)
        if r2.shape == (3,):
            return np.array(self._scalar_legs_jacobian(*r2.tolist())[1])
        r, single = self._batch(r2)
        return self._out(self._geo(r).J, single)

    def paper_jacobian(self, r2: ArrayLike) -> np.ndarray:
        """J as written in eqs. (18) and (37): rows e_i^T - (e_i . e_L) r_ui^T / L2, which
        assumes the platform does not spin about e_L (eq. 15)."""
        r, single = self._batch(r2)
        g = self._geo(r, with_jacobian=False)
        k = _mv(g.E, g.e) / g.L[:, None]
        return self._out(g.E - k[:, :, None] * g.ru, single)

    def jacobian_dot(self, r2: ArrayLike, r2dot: ArrayLike) -> np.ndarray:
        """dJ/dt (1/s), (3, 3) or (N, 3, 3), at r2 (m) moving at r2dot (m/s), fixed frame:
        Lddot = J r2ddot + Jdot r2dot."""
        r, single = self._batch(r2)
        v, _ = self._batch(r2dot)
        return self._out(self._rates(self._geo(r), v)['J_dot'], single)

    # ------------------------------------------------------------------ rates
    def platform_angular_velocity(self, r2, r2dot):
        """Exact angular velocity of the platform (the U joint at O1), fixed frame."""
        r, single = self._batch(r2)
        v, _ = self._batch(r2dot)
        return self._out(_mv(self._geo(r).W, v), single)

    def paper_platform_angular_velocity(self, r2, r2dot):
        """Eq. (15): e_L x r2dot / L2 (no component about e_L)."""
        r, single = self._batch(r2)
        v, _ = self._batch(r2dot)
        L = np.linalg.norm(r, axis=-1)
        return self._out(cross(r / L[:, None], v) / L[:, None], single)

    def platform_angular_acceleration(self, r2, r2dot, r2ddot):
        r, single = self._batch(r2)
        v, _ = self._batch(r2dot)
        a, _ = self._batch(r2ddot)
        g = self._geo(r)
        k = self._rates(g, v)
        return self._out(_mv(g.W, a)
                         + _mv(k['W_dot'], v), single)

    def leg_velocities(self, r2, r2dot):
        r, single = self._batch(r2)
        v, _ = self._batch(r2dot)
        return self._out(_mv(self._geo(r).J, v), single)

    def leg_accelerations(self, r2, r2dot, r2ddot):
        """Eq. (18): Lddot = J r2ddot + Jdot r2dot."""
        r, single = self._batch(r2)
        v, _ = self._batch(r2dot)
        a, _ = self._batch(r2ddot)
        g = self._geo(r)
        k = self._rates(g, v)
        return self._out(_mv(g.J, a)
                         + _mv(k['J_dot'], v), single)

    def leg_angular_velocities(self, r2, r2dot):
        """Eq. (19): omega_i = e_i x edot_i (rows i), fixed frame."""
        r, single = self._batch(r2)
        v, _ = self._batch(r2dot)
        g = self._geo(r)
        k = self._rates(g, v)
        return self._out(cross(g.E, k['E_dot']), single)

    def leg_angular_accelerations(self, r2, r2dot, r2ddot):
        """Eq. (20): d/dt(e_i x edot_i) = e_i x eddot_i (rows i)."""
        r, single = self._batch(r2)
        v, _ = self._batch(r2dot)
        a, _ = self._batch(r2ddot)
        g = self._geo(r)
        k = self._rates(g, v)
        omega = k['omega']
        omega_dot = _mv(g.W, a) + _mv(k['W_dot'], v)
        s_ddot = (a[:, None, :] + cross(omega_dot[:, None, :], g.ru)
                  + cross(omega[:, None, :], k['ru_dot']))
        l_ddot = (np.einsum('nij,nij->ni', g.E, s_ddot)
                  + np.einsum('nij,nij->ni', k['E_dot'], k['s_dot']))
        E_ddot = (s_ddot - g.E * l_ddot[:, :, None]
                  - 2.0 * k['E_dot'] * k['l_dot'][:, :, None]) / g.l[:, :, None]
        return self._out(cross(g.E, E_ddot), single)

    # ------------------------------------------------------------------ bodies
    def _bodies(self, g, v=None):
        """Jv, Jw (N, 8, 3, 3) and, with v, their time derivatives (eqs. 21-24 generalised).

        Moving body: p = r2 + R_p c. UP outer tube: p = d_t e_L, turning with the U joint
        (the platform's rotation). Leg i: the velocity of u_i is J_s r2dot with
        J_s = E - [r_ui]x W; cylinder p = U_i + c e_i, rod p = U_i + (l_i - l_b) e_i, both
        turning with omega_i = e_i x edot_i (eq. 19)."""
        inertia = self.robot.inertia
        n = g.r.shape[0]
        W = g.W
        Jv = np.empty((n, 8, 3, 3))
        Jw = np.empty((n, 8, 3, 3))
        pts = np.empty((n, 4, 3))
        pts[:, 0] = g.R @ inertia.moving_body.com
        pts[:, 1:] = g.ru
        Js = _I3 - skew(pts) @ W[:, None]                      # (N, 4, 3, 3)
        Jv[:, 0] = Js[:, 0]
        Jw[:, 0] = W
        Jw[:, 1] = W
        dt = inertia.up_outer_tube.com_distance
        Pe = _I3 - g.e[:, :, None] * g.e[:, None, :]
        Jv[:, 1] = (dt / g.L)[:, None, None] * Pe
        Jsl = Js[:, 1:]
        EE = g.E[..., :, None] * g.E[..., None, :]
        Pl = _I3 - EE
        inv_l = (1.0 / g.l)[..., None, None]
        cc = inertia.leg_cylinder.com_distance
        lb = inertia.leg_rod.com_distance_from_top
        A = np.empty((n, 6, 3, 3))
        A[:, :3] = cc * inv_l * Pl
        A[:, 3:] = EE + (1.0 - lb * inv_l) * Pl
        Ew = skew(g.E) * inv_l
        Js6 = np.concatenate([Jsl, Jsl], axis=1)
        Jv[:, 2:] = A @ Js6
        Jw[:, 2:5] = Ew @ Jsl
        Jw[:, 5:] = Jw[:, 2:5]
        if v is None:
            return Jv, Jw, None, None, None
        k = self._rates(g, v)
        omega, W_dot = k['omega'], k['W_dot']
        Jv_dot = np.empty_like(Jv)
        Jw_dot = np.empty_like(Jw)
        pts_dot = cross(omega[:, None, :], pts)
        Js_dot = -(skew(pts_dot) @ W[:, None] + skew(pts) @ W_dot[:, None])
        Jv_dot[:, 0] = Js_dot[:, 0]
        Jw_dot[:, 0] = W_dot
        Jw_dot[:, 1] = W_dot
        e_dot = _mv(Pe, v) / g.L[:, None]
        L_dot = (g.e * v).sum(-1)
        Jv_dot[:, 1] = (-dt / g.L ** 2)[:, None, None] * (
            L_dot[:, None, None] * Pe + g.L[:, None, None] * (
                e_dot[:, :, None] * g.e[:, None, :] + g.e[:, :, None] * e_dot[:, None, :]))
        E_dot, l_dot = k['E_dot'], k['l_dot']
        EEdot = E_dot[..., :, None] * g.E[..., None, :] + g.E[..., :, None] * E_dot[..., None, :]
        ratio_dot = l_dot[..., None, None] * inv_l * inv_l      # d/dt(-1/l) = ldot / l^2
        A_dot = np.empty_like(A)
        A_dot[:, :3] = -cc * (ratio_dot * Pl + inv_l * EEdot)
        A_dot[:, 3:] = lb * (ratio_dot * Pl + inv_l * EEdot)
        Ew_dot = (skew(E_dot) - skew(g.E) * (l_dot[..., None, None] * inv_l)) * inv_l
        Jsl_dot = Js_dot[:, 1:]
        Jv_dot[:, 2:] = A_dot @ Js6 + A @ np.concatenate([Jsl_dot, Jsl_dot], axis=1)
        Jw_dot[:, 2:5] = Ew_dot @ Jsl + Ew @ Jsl_dot
        Jw_dot[:, 5:] = Jw_dot[:, 2:5]
        return Jv, Jw, Jv_dot, Jw_dot, k

    def body_jacobians(self, r2, r2dot=None) -> BodyJacobians:
        r, single = self._batch(r2)
        if r2dot is None:
            Jv, Jw, Jvd, Jwd, _ = self._bodies(self._geo(r))
        else:
            v, _ = self._batch(r2dot)
            Jv, Jw, Jvd, Jwd, _ = self._bodies(self._geo(r), v)
        o = lambda a: None if a is None else self._out(a, single)  # noqa: E731
        return BodyJacobians(o(Jv), o(Jw), o(Jvd), o(Jwd))

    def _com_positions(self, g):
        inertia = self.robot.inertia
        p = np.empty((g.r.shape[0], 8, 3))
        p[:, 0] = g.r + g.R @ inertia.moving_body.com
        p[:, 1] = inertia.up_outer_tube.com_distance * g.e
        p[:, 2:5] = self.U + inertia.leg_cylinder.com_distance * g.E
        p[:, 5:8] = self.U + (g.l - inertia.leg_rod.com_distance_from_top)[:, :, None] * g.E
        return p

    def com_positions(self, r2):
        """Centres of mass of the 8 bodies (BODY_NAMES), fixed frame, (N, 8, 3)."""
        r, single = self._batch(r2)
        return self._out(self._com_positions(self._geo(r, with_jacobian=False)), single)

    def com_velocities(self, r2, r2dot):
        """(v_com (N,8,3), omega (N,8,3)): eqs. (21)-(22) for every body."""
        r, single = self._batch(r2)
        v, _ = self._batch(r2dot)
        Jv, Jw, _, _, _ = self._bodies(self._geo(r))
        return (self._out(Jv @ v[:, None, :, None], single)[..., 0],
                self._out(Jw @ v[:, None, :, None], single)[..., 0])

    def com_accelerations(self, r2, r2dot, r2ddot):
        """(a_com (N,8,3), omega_dot (N,8,3)): eqs. (23)-(24) for every body."""
        r, single = self._batch(r2)
        v, _ = self._batch(r2dot)
        a, _ = self._batch(r2ddot)
        Jv, Jw, Jvd, Jwd, _ = self._bodies(self._geo(r), v)
        acc = (Jv @ a[:, None, :, None] + Jvd @ v[:, None, :, None])[..., 0]
        alpha = (Jw @ a[:, None, :, None] + Jwd @ v[:, None, :, None])[..., 0]
        return self._out(acc, single), self._out(alpha, single)
