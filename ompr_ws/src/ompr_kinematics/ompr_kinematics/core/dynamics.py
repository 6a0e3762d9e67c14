"""Rigid-body dynamics of the 3UPS+UP module, eqs. (25)-(27). Pure numpy, vectorised over a
leading sample axis (N, 3) or a single (3,) sample.

API (stable):
    dyn = ParallelDynamics(robot, parallel=None)
    dyn.task_space_terms(r2, r2dot) -> (M, C, G)      M r2ddot + C r2dot + G = J^T tau
    dyn.leg_space_terms(r2, r2dot) -> (M_q, C_q, G_q)  eq. (25): tau = M_q Lddot + C_q Ldot + G_q
        M_q = J^-T M J^-1, C_q = J^-T (C - M J^-1 Jdot) J^-1 (the d/dt(J^-1) term), G_q = J^-T G
    dyn.split(M_q, C_q, Ldot=None, Lddot=None) -> LegSpaceSplit           eqs. (26)-(27)
    dyn.inverse_dynamics(r2, r2dot, r2ddot) -> tau (N, 3) leg forces, N (+ pushes along e_i)
    dyn.forward_dynamics(r2, r2dot, tau) -> (r2ddot, Lddot)
    dyn.static_leg_forces(r2) -> G_q (the forces that hold the module still against gravity)
    dyn.kinetic_energy(r2, r2dot), dyn.potential_energy(r2) -> (N,) J
Task coordinates r2 are O2 in the fixed frame O1-X1Y1Z1; gravity comes from the YAML (world)
rotated into the fixed frame. Bodies (ParallelModule.BODY_NAMES): the moving body (platform +
wrist + spindle + tool, rigid with the platform), the UP outer tube (turns with the U joint
at O1), and per leg the cylinder (about U_i) and the rod (sliding, com l_bi from u_i).
Friction is not part of this model (the servo plant adds it).
"""

from dataclasses import dataclass
from typing import Optional

import numpy as np
from numpy.typing import ArrayLike

from .frames import cross, skew, world_to_fixed_vector
from .parallel import ParallelModule

__all__ = ['ParallelDynamics', 'LegSpaceSplit']

_I3 = np.eye(3)


@dataclass(frozen=True, eq=False)
class LegSpaceSplit:
    """Eq. (26): own-joint (diagonal) and coupling (off-diagonal) parts of M_q and C_q and,
    when Ldot and Lddot are given, the forces M_qf = M_qc Lddot, C_qf = C_qc Ldot and the
    coupling force F_o = M_qo Lddot + C_qo Ldot (eq. 27: tau = M_qf + C_qf + G_q + F_o)."""
    M_own: np.ndarray
    M_coupling: np.ndarray
    C_own: np.ndarray
    C_coupling: np.ndarray
    inertia_force: Optional[np.ndarray] = None
    coriolis_force: Optional[np.ndarray] = None
    coupling_force: Optional[np.ndarray] = None


def _mv(A, x):
    return (A @ x[..., None])[..., 0]


class ParallelDynamics:
    """Rigid-body dynamics of the 3UPS+UP module (eqs. 25-27; module docstring).

    Parameters
    ----------
    robot : RobotModel
        Inertia (masses, centres of mass, inertia tensors, gravity in world) and geometry.
    parallel : ParallelModule, optional
        The kinematics to share (default: a new ParallelModule(robot)).

    Every method takes one sample (3,) or N samples (N, 3) of r2 = O2 in the fixed frame
    O1-X1Y1Z1 (m) and of its rates (m/s, m/s^2), and returns arrays without / with the
    leading N axis.
    """

    def __init__(self, robot, parallel: Optional[ParallelModule] = None):
        self.robot = robot
        self.parallel = parallel if parallel is not None else ParallelModule(robot)
        inertia = robot.inertia
        self.gravity_fixed = world_to_fixed_vector(inertia.gravity, robot)
        tube, cyl, rod = inertia.up_outer_tube, inertia.leg_cylinder, inertia.leg_rod
        self.masses = np.array([inertia.moving_body.mass, tube.mass] + [cyl.mass] * 3
                               + [rod.mass] * 3)
        self._I_body = np.array(inertia.moving_body.inertia, float)
        # axisymmetric bodies: I = It (E - a a^T) + Ia a a^T = It E + (Ia - It) a a^T
        self._It = np.array([tube.inertia_transverse] + [cyl.inertia_transverse] * 3
                            + [rod.inertia_transverse] * 3)
        self._dI = np.array([tube.inertia_axial - tube.inertia_transverse]
                            + [cyl.inertia_axial - cyl.inertia_transverse] * 3
                            + [rod.inertia_axial - rod.inertia_transverse] * 3)
        self._mg = self.masses[:, None] * self.gravity_fixed      # (8, 3)
        self._mg_flat = self._mg.reshape(24)
        self._m_b = self.masses[:, None, None]
        self._dI_b = self._dI[:, None, None]
        self._It_b = self._It[:, None, None] * np.eye(3)
        # constants of the regrouped sum in _task
        self._com_body = np.array(inertia.moving_body.com, float)
        self._d_tube = float(tube.com_distance)
        self._base = np.zeros((5, 3, 3))
        self._base[[0, 2, 3, 4]] = np.eye(3)          # the tube's com turns about O1
        self._K_rigid = np.array([inertia.moving_body.mass, tube.mass])[:, None, None] * np.eye(3)
        self._m_cyl, self._m_rod = float(cyl.mass), float(rod.mass)
        self._c_cyl, self._l_rod = float(cyl.com_distance), float(rod.com_distance_from_top)
        self._It_leg = float(cyl.inertia_transverse + rod.inertia_transverse)

    # ------------------------------------------------------------------ internals
    def _inertias(self, g):
        """Inertia tensors about the coms, fixed frame (N, 8, 3, 3)."""
        n = g.r.shape[0]
        I = np.empty((n, 8, 3, 3))
        I[:, 0] = g.R @ self._I_body @ g.R.transpose(0, 2, 1)
        axes = np.concatenate([g.e[:, None, :], g.E, g.E], axis=1)   # (N, 7, 3)
        I[:, 1:] = self._dI_b * (axes[..., :, None] * axes[..., None, :]) + self._It_b
        return I

    def _task(self, r, v):
        """Task-space M, C, G by virtual power over the 8 bodies, summed in closed form.

        The generic sum is  M = sum Jv^T m Jv + Jw^T I Jw,
        C = sum Jv^T m Jv_dot + Jw^T (I Jw_dot + [w]x I Jw),  G = -sum Jv^T m g
        (ParallelModule.body_jacobians). Here it is regrouped by the points whose velocity
        the bodies follow: s_dot_p = Js_p r2dot for p = the moving body's com, the UP tube's
        com (turning about O1) and u_1..u_3. With a_i = c / l_i, b_i = 1 - l_b / l_i, a leg's
        cylinder + rod contribute  Js^T K Js  (K = m_r e e^T + kappa P, P = E - e e^T,
        kappa = m_c a^2 + m_r b^2 + (I_tc + I_tr) / l^2) to M and Js^T (B Js + K Js_dot) to C,
        B = (m_c a a_dot + m_r b b_dot - I_t l_dot / l^3) P
            + (m_r (1 - b) b - m_c a^2 - I_t / l^2) edot e^T + m_r (1 - b) e edot^T;
        the platform and the tube share omega = W r2dot. Identical to the generic sum
        (tests/unit/test_dynamics.py compares them)."""
        pm = self.parallel
        g = pm._geo(r)
        k = pm._rates(g, v)
        n = r.shape[0]
        W, W_dot, omega = g.W, k['W_dot'], k['omega']
        e = g.e
        pts = np.empty((n, 5, 3))
        pts[:, 0] = g.R @ self._com_body
        pts[:, 1] = self._d_tube * e
        pts[:, 2:] = g.ru
        S = skew(pts)
        Js = self._base - S @ W[:, None]
        Js_dot = -(skew(cross(omega[:, None, :], pts)) @ W[:, None] + S @ W_dot[:, None])
        E, E_dot, l_dot = g.E, k['E_dot'], k['l_dot']
        EE = E[..., :, None] * E[..., None, :]
        P = _I3 - EE
        il = 1.0 / g.l
        a = self._c_cyl * il
        a_dot = -a * l_dot * il
        b = 1.0 - self._l_rod * il
        b_dot = self._l_rod * l_dot * il * il
        mc, mr, It = self._m_cyl, self._m_rod, self._It_leg
        K = np.empty((n, 5, 3, 3))
        K[:, :2] = self._K_rigid
        K[:, 2:] = mr * EE + (mc * a * a + mr * b * b + It * il * il)[..., None, None] * P
        B = np.empty((n, 3, 3, 3))
        B[:] = ((mc * a * a_dot + mr * b * b_dot - It * l_dot * il ** 3)[..., None, None] * P
                + (mr * (1.0 - b) * b - mc * a * a - It * il * il)[..., None, None]
                * (E_dot[..., :, None] * E[..., None, :])
                + (mr * (1.0 - b))[..., None, None] * (E[..., :, None] * E_dot[..., None, :]))
        Ip = (g.R @ self._I_body @ g.R.transpose(0, 2, 1) + self._It_b[0]
              + self._dI[0] * (e[:, :, None] * e[:, None, :]))
        JsT = Js.transpose(0, 1, 3, 2)
        WT = W.transpose(0, 2, 1)
        IpW = Ip @ W
        M = (JsT @ (K @ Js)).sum(axis=1) + WT @ IpW
        KJsd = K @ Js_dot
        KJsd[:, 2:] += B @ Js[:, 2:]
        C = (JsT @ KJsd).sum(axis=1) + WT @ (Ip @ W_dot + skew(omega) @ IpW)
        f = np.empty((n, 5, 3))
        f[:, :2] = self._mg[:2]
        f[:, 2:] = _mv(mc * a[..., None, None] * P + mr * (EE + b[..., None, None] * P),
                       self.gravity_fixed)
        G = -_mv(JsT, f).sum(axis=1)
        return g, k, M, C, G

    def _task_generic(self, r, v):
        """The generic body-by-body sum (reference implementation for the tests)."""
        pm = self.parallel
        g = pm._geo(r)
        Jv, Jw, Jvd, Jwd, k = pm._bodies(g, v)
        n = r.shape[0]
        I = self._inertias(g)
        IJw = I @ Jw
        omega = _mv(Jw, v[:, None, :])                                 # (N, 8, 3)
        # stack the bodies: rows (8 x 3) of [Jv; Jw] against [m Jv; I Jw]
        left = np.concatenate([Jv, Jw], axis=1).reshape(n, 48, 3).transpose(0, 2, 1)
        mJv = self._m_b * Jv
        M = left @ np.concatenate([mJv, IJw], axis=1).reshape(n, 48, 3)
        C = left @ np.concatenate([self._m_b * Jvd, I @ Jwd + skew(omega) @ IJw],
                                  axis=1).reshape(n, 48, 3)
        G = -(Jv.reshape(n, 24, 3).transpose(0, 2, 1) @ self._mg_flat)
        return g, k, M, C, G

    @staticmethod
    def _batch(a):
        a = np.asarray(a, float)
        return (a[None], True) if a.ndim == 1 else (a, False)

    @staticmethod
    def _out(a, single):
        return a[0] if single else a

    # ------------------------------------------------------------------ public
    def task_space_terms(self, r2: ArrayLike, r2dot: ArrayLike):
        """(M, C, G) in task space: M r2ddot + C r2dot + G = J^T tau (virtual power), at r2
        (m) moving at r2dot (m/s): inertia M (kg) and Coriolis/centrifugal C (kg/s), (3, 3)
        or (N, 3, 3), and the generalised gravity force G (N), (3,) or (N, 3)."""
        r, single = self._batch(r2)
        v, _ = self._batch(r2dot)
        _, _, M, C, G = self._task(r, v)
        return self._out(M, single), self._out(C, single), self._out(G, single)

    def leg_space_terms(self, r2: ArrayLike, r2dot: ArrayLike):
        """Eq. (25): (M_q, C_q, G_q) with tau = M_q Lddot + C_q Ldot + G_q exactly:
        M_q = J^-T M J^-1, C_q = J^-T (C - M J^-1 Jdot) J^-1, G_q = J^-T G.

        Parameters
        ----------
        r2, r2dot : array_like, (3,) or (N, 3)
            O2 (m) and its velocity (m/s), fixed frame.

        Returns
        -------
        M_q, C_q : ndarray, (3, 3) or (N, 3, 3)
            Leg-space inertia (kg) and Coriolis (kg/s) matrices.
        G_q : ndarray, (3,) or (N, 3)
            Leg forces that balance gravity, N.
        """
        r, single = self._batch(r2)
        v, _ = self._batch(r2dot)
        g, k, M, C, G = self._task(r, v)
        Jinv = np.linalg.inv(g.J)
        JinvT = Jinv.transpose(0, 2, 1)
        MJinv = M @ Jinv
        M_q = JinvT @ MJinv
        # d/dt(J^-1) = -J^-1 Jdot J^-1
        C_q = JinvT @ (C @ Jinv - MJinv @ (k['J_dot'] @ Jinv))
        G_q = _mv(JinvT, G)
        return self._out(M_q, single), self._out(C_q, single), self._out(G_q, single)

    @staticmethod
    def split(M_q: ArrayLike, C_q: ArrayLike, Ldot: Optional[ArrayLike] = None,
              Lddot: Optional[ArrayLike] = None) -> LegSpaceSplit:
        """Eq. (26): diagonal (own joint) and off-diagonal (coupling) parts.

        Parameters
        ----------
        M_q, C_q : array_like, (..., 3, 3)
            Of leg_space_terms.
        Ldot, Lddot : array_like, (..., 3), optional
            Leg velocities (m/s) and accelerations (m/s^2): with both, the forces of eq. 27.

        Returns
        -------
        LegSpaceSplit
            M_own, M_coupling, C_own, C_coupling; with Ldot and Lddot also inertia_force,
            coriolis_force, coupling_force (N).
        """
        M_q = np.asarray(M_q, float)
        C_q = np.asarray(C_q, float)
        eye = np.eye(3, dtype=bool)
        M_own = np.where(eye, M_q, 0.0)
        C_own = np.where(eye, C_q, 0.0)
        M_co = M_q - M_own
        C_co = C_q - C_own
        if Ldot is None or Lddot is None:
            return LegSpaceSplit(M_own, M_co, C_own, C_co)
        Ldot = np.asarray(Ldot, float)
        Lddot = np.asarray(Lddot, float)
        return LegSpaceSplit(M_own, M_co, C_own, C_co,
                             inertia_force=_mv(M_own, Lddot), coriolis_force=_mv(C_own, Ldot),
                             coupling_force=_mv(M_co, Lddot) + _mv(C_co, Ldot))

    def inverse_dynamics(self, r2: ArrayLike, r2dot: ArrayLike, r2ddot: ArrayLike) -> np.ndarray:
        """Leg forces tau (N) to follow r2(t): J^T tau = M r2ddot + C r2dot + G.

        Parameters
        ----------
        r2, r2dot : array_like, (3,) or (N, 3)
            O2 (m) and its velocity (m/s), fixed frame.
        r2ddot : array_like, (3,) or (N, 3)
            d^2 r2/dt^2, m/s^2 (fixed frame).

        Returns
        -------
        ndarray, (3,) or (N, 3)
            tau, N, positive pushing the platform out along e_i.
        """
        r, single = self._batch(r2)
        v, _ = self._batch(r2dot)
        a, _ = self._batch(r2ddot)
        g, _, M, C, G = self._task(r, v)
        rhs = _mv(M, a) + _mv(C, v) + G
        return self._out(np.linalg.solve(g.J.transpose(0, 2, 1), rhs[:, :, None])[:, :, 0],
                         single)

    def forward_dynamics(self, r2: ArrayLike, r2dot: ArrayLike, tau: ArrayLike):
        """(r2ddot, Lddot) under leg forces tau: M r2ddot = J^T tau - C r2dot - G, Lddot =
        J r2ddot + Jdot r2dot.

        Parameters
        ----------
        r2, r2dot : array_like, (3,) or (N, 3)
            O2 (m) and its velocity (m/s), fixed frame.
        tau : array_like, (3,) or (N, 3)
            Leg forces, N.

        Returns
        -------
        r2ddot : ndarray, (3,) or (N, 3)
            m/s^2, fixed frame.
        Lddot : ndarray, (3,) or (N, 3)
            Leg accelerations, m/s^2.
        """
        r, single = self._batch(r2)
        v, _ = self._batch(r2dot)
        t, _ = self._batch(tau)
        g, k, M, C, G = self._task(r, v)
        rhs = _mv(g.J.transpose(0, 2, 1), t) - _mv(C, v) - G
        a = np.linalg.solve(M, rhs[:, :, None])[:, :, 0]
        Lddot = _mv(g.J, a) + _mv(k['J_dot'], v)
        return self._out(a, single), self._out(Lddot, single)

    def static_leg_forces(self, r2: ArrayLike) -> np.ndarray:
        """G_q = J^-T G: the leg forces holding the module at rest (+ = pushing out)."""
        r, single = self._batch(r2)
        pm = self.parallel
        g = pm._geo(r)
        Jv, _, _, _, _ = pm._bodies(g)
        G = -(Jv.reshape(Jv.shape[0], 24, 3).transpose(0, 2, 1) @ self._mg_flat)
        return self._out(np.linalg.solve(g.J.transpose(0, 2, 1), G[:, :, None])[:, :, 0],
                         single)

    def kinetic_energy(self, r2: ArrayLike, r2dot: ArrayLike) -> np.ndarray:
        """Kinetic energy of the module's bodies, J: () or (N,)."""
        r, single = self._batch(r2)
        v, _ = self._batch(r2dot)
        pm = self.parallel
        g = pm._geo(r)
        Jv, Jw, _, _, _ = pm._bodies(g)
        vc = _mv(Jv, v[:, None, :])
        w = _mv(Jw, v[:, None, :])
        I = self._inertias(g)
        T = 0.5 * (np.einsum('b,nbi,nbi->n', self.masses, vc, vc)
                   + np.einsum('nbi,nbij,nbj->n', w, I, w))
        return self._out(T, single)

    def potential_energy(self, r2: ArrayLike) -> np.ndarray:
        """Gravitational potential energy of the module's bodies, J (zero at O1): () or (N,)."""
        r, single = self._batch(r2)
        p = self.parallel._com_positions(self.parallel._geo(r, with_jacobian=False))
        return self._out(-np.einsum('nbi,bi->n', p, self._mg), single)
