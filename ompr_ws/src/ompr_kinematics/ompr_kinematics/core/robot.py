"""The whole 5-axis OMPR: serial wrist + 3UPS+UP parallel module (docs/architecture.md).

API (stable):
    robot = OmprRobot(robot_model=None)          None: load_robot() (the default YAML)
    robot.inverse_solution(task: TaskSamples, surface=None, method='closed_form',
                           check=True) -> JointSamples
        positions, velocities and accelerations of the 5 axes (AXIS_NAMES), exact (jets
        through eqs. 2-13 and 18), r2, L2, cond(J). Raises ReachabilityError.
    robot.check_reachable(joints: JointSamples) -> None (raises ReachabilityError)
    robot.forward(q, r2_guess=None) -> ToolPose      q (N,5) or (5,)
    robot.tool_velocity(q, qdot, r2_guess=None) -> ToolVelocity (world)
    robot.error_jacobian(q, r2_guess=None) -> J_e (N,3,3) or (3,3): dL = J_e dS, dS the tool
        point displacement in world with the heads held (eqs. 37, 43)
    robot.platform_error_jacobian(q, r2_guess=None, world=False) -> exact J (dL per dr2)
    robot.paper_error_jacobian(q, r2_guess=None, world=False) -> eq. (37)'s J literally
    robot.parallel (ParallelModule), robot.wrist (SerialWrist), robot.dynamics (ParallelDynamics)
    ReachabilityError(ValueError): .sample_index, .time, .position, .limit, .value, .bound
Single-sample calls without r2_guess warm-start the Newton iteration of the forward
kinematics from the previous single-sample solution (falling back to the home pose), and
run on plain floats (forward ~20 us, error_jacobian ~25 us, tool_velocity ~70 us).
"""

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
from numpy.typing import ArrayLike

from . import jets
from .frames import rot_x, rot_z, skew
from .dynamics import ParallelDynamics
from .parallel import ForwardKinematicsError, ParallelModule
from .robot_model import AXIS_NAMES, RobotModel, load_robot
from .samples import JointSamples, TaskSamples
from .serial_wrist import SerialWrist, SerialWristError
from .surface import make_surface

__all__ = ['OmprRobot', 'ReachabilityError', 'ToolPose', 'ToolVelocity']

_P = [1, 2, 0]
_Q = [2, 0, 1]


def _cross(a, b):
    return a[..., _P] * b[..., _Q] - a[..., _Q] * b[..., _P]


def _cross3(a, b):
    """a x b of two 3-vectors (no np.cross call overhead)."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _mv(A, x):
    return np.einsum('...ij,...j->...i', A, x)


class ReachabilityError(ValueError):
    """A task sample the robot cannot reach (or not safely: near a singularity)."""

    def __init__(self, sample_index, time, position, limit, value=None, bound=None,
                 detail=''):
        self.sample_index = int(sample_index)
        self.time = float(time)
        self.position = np.array(position, float)
        self.limit = str(limit)
        self.value = value
        self.bound = bound
        self.detail = detail
        text = 'sample %d (t = %.4f s, S = (%.4f, %.4f, %.4f) m world) rejected: %s' % (
            self.sample_index, self.time, *self.position, self.limit)
        if detail:
            text += ': ' + detail
        super().__init__(text)


@dataclass(frozen=True, eq=False)
class ToolPose:
    position: np.ndarray            # S (N, 3) world
    normal: np.ndarray              # w (N, 3) world, spindle axis
    spindle_rotation: np.ndarray    # R_4 (N, 3, 3) world: y4 along the arm O3 -> O4, z4 = w
    O3: np.ndarray                  # (N, 3) world
    O4: np.ndarray                  # (N, 3) world
    platform_position: np.ndarray   # r2 (N, 3) fixed frame
    platform_rotation: np.ndarray   # R_p (N, 3, 3) fixed frame
    up_length: np.ndarray           # L2 (N,)


@dataclass(frozen=True, eq=False)
class ToolVelocity:
    velocity: np.ndarray            # dS/dt (N, 3) world
    normal_rate: np.ndarray         # dw/dt (N, 3) world
    angular_velocity: np.ndarray    # of the spindle frame (N, 3) world
    platform_velocity: np.ndarray   # dr2/dt (N, 3) fixed frame


class OmprRobot:
    """The whole machine: inverse solution, forward kinematics and Jacobians.

    Parameters
    ----------
    robot_model : RobotModel, optional
        Geometry, limits and servo constants (default: load_robot(), the package's
        config/ompr_robot.yaml).
    """

    def __init__(self, robot_model: Optional[RobotModel] = None):
        self.model = robot_model if robot_model is not None else load_robot()
        self.parallel = ParallelModule(self.model)
        self.wrist = SerialWrist(self.model)
        self.dynamics = ParallelDynamics(self.model, self.parallel)
        self.R0 = np.array(self.model.frames.R_O_O1, float)
        self._R0T = self.R0.T.copy()
        self.q1 = np.array(self.model.frames.fixed_platform_origin, float)
        self.d1 = float(self.model.parallel.d1)
        self.d2 = float(self.model.serial.d2)
        self.tool_length = float(self.model.serial.tool_length)
        self._last_r2 = None

    axis_names = AXIS_NAMES

    # ------------------------------------------------------------------ inverse solution
    def _normal_jets(self, task, surface):
        S = task.position
        if surface is None and isinstance(task.path_parameters, dict) \
                and task.path_parameters.get('surface') is not None:
            surface = task.path_parameters['surface']
        if surface is not None:
            surface = make_surface(surface)
            w, wd, wdd = surface.normal_rates(S[:, 0], S[:, 1], task.velocity[:, 0],
                                              task.velocity[:, 1], task.acceleration[:, 0],
                                              task.acceleration[:, 1])
            given = np.asarray(task.surface_normal, float)
            dev = np.linalg.norm(w - given, axis=-1)
            bad = np.flatnonzero(~(dev <= 1e-6))
            if bad.size:
                k = int(bad[0])
                raise ReachabilityError(k, task.time[k], S[k], 'surface normal mismatch',
                                        detail='the task says w = %s, the surface %s gives %s'
                                        % (given[k], surface.describe(), w[k]))
            return jets.Jet(w, wd, wdd)
        w = np.asarray(task.surface_normal, float)
        w = w / np.linalg.norm(w, axis=-1, keepdims=True)
        if w.shape[0] < 3 or np.all(np.abs(w - w[0]) <= 1e-12):
            return jets.Jet(w)
        # no surface model: differentiate the sampled normals (second order)
        wd = np.gradient(w, task.time, axis=0, edge_order=2)
        wdd = np.gradient(wd, task.time, axis=0, edge_order=2)
        return jets.Jet(w, wd, wdd)

    def inverse_solution(self, task: TaskSamples, surface=None, method: str = 'closed_form',
                         check: bool = True) -> JointSamples:
        """Joint-space reference of the 5 axes for a task reference (eqs. 2-13, 18).

        Velocities and accelerations are propagated exactly from the task's velocity and
        acceleration and the surface normal's rates (`surface`, else the task's
        path_parameters['surface'], else a constant normal, else finite differences of the
        sampled normals). `method='search'` takes O3 from the paper's numerical search for
        the positions; the search gives no rates, so those of O3 come from the closed form
        (and the rest of the chain is differentiated at the searched pose). With `check` every
        sample is checked against the limits (ReachabilityError names the first bad one).

        Parameters
        ----------
        task : TaskSamples
            Tool point S (m), its velocity and acceleration, the Frenet frame and the
            surface normal w, world frame, N samples.
        surface : dict or surface object, optional
            The surface model giving w and its rates (ompr_kinematics.core.surface).
        method : {'closed_form', 'search'}
            How O3 is found (eq. 6 closed form, or eqs. 7-8's numerical search).
        check : bool
            Check every sample against the limits (check_reachable).

        Returns
        -------
        JointSamples
            position, velocity, acceleration (N, 5) in AXIS_NAMES order (legs m, m/s,
            m/s^2; heads rad, rad/s, rad/s^2), platform_position r2 (N, 3) m (fixed frame),
            up_length L2 (N,) m, jacobian_condition cond(J) (N,), task.

        Raises
        ------
        ReachabilityError
            A sample O3 cannot be found for, or beyond a limit (check).
        """
        S = np.asarray(task.position, float)
        n = S.shape[0]
        time = np.asarray(task.time, float)
        try:
            Sj = jets.Jet(S, task.velocity, task.acceleration)
            wj = self._normal_jets(task, surface)
            self.wrist.tool_posture(task.tangent, wj.v)          # eq. (4): validates u, w
            O4 = Sj - wj.scale(self.tool_length)                  # eq. (5)
            r = jets.Jet(self.q1 - O4.v, -O4.d, -O4.dd)           # O1 - O4
            p = r - jets.mul(jets.dot(wj, r), wj)                 # projection normal to w
            self.wrist._projection(O4.v, wj.v)                    # raises when singular
        except SerialWristError as error:
            k = error.sample_index or 0
            raise ReachabilityError(k, time[k], S[k], 'unreachable O3', detail=error.reason) \
                from None
        nj, _ = jets.unit(p)
        O3 = O4 + nj.scale(self.d2)                              # closed-form O3
        if method == 'search':
            O3 = jets.Jet(self.wrist.o3_search(O4.v, wj.v), O3.d, O3.dd)
        elif method != 'closed_form':
            raise ValueError("method must be 'closed_form' or 'search', got %r" % (method,))
        # fixed frame: r3 = R0^T (O3 - q1); O1, O2, O3 collinear (A3): r2 = (|r3| - d1) e_L
        r3 = jets.Jet(O3.v - self.q1, O3.d, O3.dd).rotate(self.R0.T)
        eL, rho = jets.unit(r3)
        r2 = jets.mul(rho - self.d1, eL)
        # legs, eq. (12) and (18)
        pm = self.parallel
        g = pm._geo(r2.v)
        k = pm._rates(g, r2.d)
        legs = g.l
        legs_d = _mv(g.J, r2.d)
        legs_dd = _mv(g.J, r2.dd) + _mv(k['J_dot'], r2.d)
        # heads, eqs. (9)-(10) signed (A6, K1), in the fixed frame
        ey, ez = eL[..., 1], eL[..., 2]
        y2, _ = jets.unit(jets.stack([ey.scale(0.0), ez, -ey]))   # U joint: y2 = Rx(a) e_y
        x2 = jets.cross(y2, eL)
        arm = jets.Jet(O4.v - O3.v, O4.d - O3.d, O4.dd - O3.dd).rotate(self.R0.T)
        arm, _ = jets.unit(arm)
        wf = wj.rotate(self.R0.T)
        x3 = jets.cross(arm, wf)
        d = -eL
        phi = jets.atan2(jets.dot(x3, jets.cross(d, arm)), jets.dot(d, arm))
        psi = jets.atan2(jets.dot(y2, x3), jets.dot(x2, x3))
        psi = jets.Jet(self.wrist.wrap_psi(psi.v), psi.d, psi.dd)
        position = np.column_stack([legs, psi.v, phi.v])
        velocity = np.column_stack([legs_d, psi.d, phi.d])
        acceleration = np.column_stack([legs_dd, psi.dd, phi.dd])
        cond = np.linalg.cond(g.J) if n else np.zeros(0)
        joints = JointSamples(time=time.copy(), position=position, velocity=velocity,
                              acceleration=acceleration, platform_position=r2.v,
                              up_length=g.L, jacobian_condition=cond, task=task)
        if check:
            self.check_reachable(joints)
        return joints

    def check_reachable(self, joints: JointSamples) -> None:
        """Raise ReachabilityError for the first sample beyond a limit (strokes, UP length,
        head ranges, cond(J), non-finite values).

        Parameters
        ----------
        joints : JointSamples
            The joint reference (its task gives the tool point named in the error).
        """
        lim = self.model.limits
        q = joints.position
        checks = [('non-finite joint value', ~np.all(np.isfinite(q), axis=1), None, None, '')]
        for i, name in enumerate(AXIS_NAMES[:3]):
            lo, hi = lim.leg_length[i]
            checks.append(('leg %s stroke' % name, (q[:, i] < lo) | (q[:, i] > hi), q[:, i],
                           (lo, hi), 'm'))
        lo, hi = lim.up_length
        L2 = joints.up_length
        checks.append(('UP chain length L2', (L2 < lo) | (L2 > hi), L2, (lo, hi), 'm'))
        for j, name in ((3, 'head_psi'), (4, 'head_phi')):
            lo, hi = getattr(lim, name)
            checks.append(('%s range' % name, (q[:, j] < lo) | (q[:, j] > hi), q[:, j],
                           (lo, hi), 'rad'))
        cmax = lim.max_jacobian_condition
        c = joints.jacobian_condition
        checks.append(('cond(J) above max_jacobian_condition (near a singularity)',
                       ~(c <= cmax), c, (1.0, cmax), ''))
        first = None
        for limit, mask, values, bound, unit in checks:
            bad = np.flatnonzero(mask)
            if bad.size and (first is None or bad[0] < first[0]):
                first = (int(bad[0]), limit, values, bound, unit)
        if first is None:
            return
        k, limit, values, bound, unit = first
        task = joints.task
        position = task.position[k] if task is not None else np.full(3, np.nan)
        detail = ''
        value = None
        if values is not None:
            value = float(values[k])
            detail = '%.6g %s outside [%.6g, %.6g] %s' % (value, unit, bound[0], bound[1], unit)
        raise ReachabilityError(k, joints.time[k], position, limit, value, bound, detail)

    # ------------------------------------------------------------------ forward
    def _split(self, q):
        q = np.asarray(q, float)
        single = q.ndim == 1
        return (q[None] if single else q), single

    def _platform(self, legs, r2_guess, single):
        """r2 (N, 3) by the parallel forward kinematics; single samples warm-start from the
        previous single-sample solution when no guess is given."""
        if single:
            if r2_guess is None and self._last_r2 is not None:
                try:
                    r2 = self.parallel.forward(legs[0], self._last_r2)
                except ForwardKinematicsError:           # stale warm start: from home
                    r2 = self.parallel.forward(legs[0])
            else:
                r2 = self.parallel.forward(legs[0], r2_guess)
            self._last_r2 = r2
            return r2[None]
        return self.parallel.forward(legs, r2_guess)

    def forward(self, q: ArrayLike, r2_guess: Optional[ArrayLike] = None) -> ToolPose:
        """Tool pose from the 5 axis positions: parallel forward kinematics (Newton, eqs.
        11-13), then the serial forward kinematics (eqs. 2-5).

        Parameters
        ----------
        q : array_like, (5,) or (N, 5)
            Axis positions in AXIS_NAMES order: leg lengths (m), head_psi, head_phi (rad).
        r2_guess : array_like, (3,) or (N, 3), optional
            Start of the Newton iteration, O2 in the fixed frame (m); default the previous
            single-sample solution, else the home pose.

        Returns
        -------
        ToolPose
            S, w, R_4, O3, O4 in world; r2, R_p in the fixed frame; L2 (m). Arrays with a
            leading N axis, or none for a single q.

        Raises
        ------
        ForwardKinematicsError
            The Newton iteration did not converge.
        """
        q, single = self._split(q)
        if single:
            return self._single(q[0], None, r2_guess)[0]
        r2 = self._platform(q[:, :3], r2_guess, single)
        g = self.parallel._geo(r2, with_jacobian=False)
        r3 = r2 + self.d1 * g.e
        O3 = r3 @ self.R0.T + self.q1
        pose = self.wrist.forward(self.R0 @ g.R, O3, q[:, 3], q[:, 4])
        o = (lambda a: a[0]) if single else (lambda a: a)
        return ToolPose(position=o(pose.S), normal=o(pose.w), spindle_rotation=o(pose.R_4),
                        O3=o(O3), O4=o(pose.O4), platform_position=o(r2),
                        platform_rotation=o(g.R), up_length=o(g.L))

    def tool_velocity(self, q: ArrayLike, qdot: ArrayLike,
                      r2_guess: Optional[ArrayLike] = None) -> ToolVelocity:
        """dS/dt, dw/dt and the spindle angular velocity (world) from axis rates: r2dot =
        J^-1 Ldot (eq. 18), then the serial chain's rates.

        Parameters
        ----------
        q, qdot : array_like, (5,) or (N, 5)
            Axis positions (m, rad) and rates (m/s, rad/s), AXIS_NAMES order.
        r2_guess : array_like, optional
            As for forward.

        Returns
        -------
        ToolVelocity
            velocity dS/dt (m/s), normal_rate dw/dt (1/s), angular_velocity of the spindle
            frame (rad/s), all world; platform_velocity dr2/dt (m/s, fixed frame).
        """
        q, single = self._split(q)
        qd = np.asarray(qdot, float)
        if single and qd.ndim == 1:
            return self._single(q[0], qd, r2_guess)[1]
        qd = qd[None] if qd.ndim == 1 else qd
        r2 = self._platform(q[:, :3], r2_guess, single)
        pm = self.parallel
        g = pm._geo(r2)
        v = np.linalg.solve(g.J, qd[:, :3, None])[:, :, 0]
        omega_p = _mv(g.W, v)
        e_dot = (v - g.e * np.einsum('ni,ni->n', g.e, v)[:, None]) / g.L[:, None]
        r3_dot = v + self.d1 * e_dot
        Rz = rot_z(q[:, 3])
        z2 = g.R[..., 2]
        x3 = (g.R @ Rz)[..., 0]
        omega4 = omega_p + qd[:, 3:4] * z2 + qd[:, 4:5] * x3
        r3 = r2 + self.d1 * g.e
        pose = self.wrist.forward(self.R0 @ g.R, r3 @ self.R0.T + self.q1, q[:, 3], q[:, 4])
        S_rel = (pose.S - (r3 @ self.R0.T + self.q1)) @ self.R0          # fixed frame
        w_f = pose.w @ self.R0
        S_dot = (r3_dot + _cross(omega4, S_rel)) @ self.R0.T
        w_dot = _cross(omega4, w_f) @ self.R0.T
        o = (lambda a: a[0]) if single else (lambda a: a)
        return ToolVelocity(velocity=o(S_dot), normal_rate=o(w_dot),
                            angular_velocity=o(omega4 @ self.R0.T), platform_velocity=o(v))

    def _single(self, q, qdot, r2_guess):
        """(ToolPose, ToolVelocity or None) of one sample: the same formulas as the batch
        path with the 3x3 algebra on plain floats / small arrays (the 1 ms loop's path)."""
        r2 = self._platform(q[None, :3], r2_guess, True)[0]
        _, J, R, W, L = self.parallel._scalar_legs_jacobian(*r2.tolist(), full=True)
        R = np.array(R)
        psi, phi = float(q[3]), float(q[4])
        c, s = math.cos(psi), math.sin(psi)
        ct, st = math.sin(phi), -math.cos(phi)           # cos, sin of phi - pi/2
        H = np.array([[c, -s * ct, s * st], [s, c * ct, -c * st], [0.0, st, ct]])
        HR = R @ H                                         # R_p Rz(psi) Rx(phi - pi/2), fixed
        e = R[:, 2]
        r3 = r2 + self.d1 * e
        O3 = self.R0 @ r3 + self.q1
        R4 = self.R0 @ HR
        w = R4[:, 2]
        O4 = O3 + self.d2 * R4[:, 1]
        pose = ToolPose(position=O4 + self.tool_length * w, normal=w, spindle_rotation=R4,
                        O3=O3, O4=O4, platform_position=r2, platform_rotation=R,
                        up_length=np.float64(L))
        if qdot is None:
            return pose, None
        v = self.parallel._solve3(J, (float(qdot[0]), float(qdot[1]), float(qdot[2])))
        v = np.array(v)
        omega4 = np.array(W) @ v + float(qdot[3]) * e + float(qdot[4]) * HR[:, 0]
        r3_dot = v + (self.d1 / L) * (v - e * (e @ v))
        S_rel = self.d2 * HR[:, 1] + self.tool_length * HR[:, 2]
        velocity = ToolVelocity(
            velocity=self.R0 @ (r3_dot + _cross3(omega4, S_rel)),
            normal_rate=self.R0 @ _cross3(omega4, HR[:, 2]),
            angular_velocity=self.R0 @ omega4, platform_velocity=v)
        return pose, velocity

    # ------------------------------------------------------------------ error Jacobians
    def _tool_jacobian(self, q, r2_guess, single):
        """(g, J_S): dS_fixed = J_S dr2 with the heads held."""
        r2 = self._platform(q[:, :3], r2_guess, single)
        g = self.parallel._geo(r2)
        H = g.R @ rot_z(q[:, 3]) @ rot_x(q[:, 4] - 0.5 * np.pi)
        h = self.d2 * H[..., 1] + self.tool_length * H[..., 2]        # S - O3, fixed frame
        Pe = np.eye(3) - g.e[:, :, None] * g.e[:, None, :]
        J_S = np.eye(3) + (self.d1 / g.L)[:, None, None] * Pe - skew(h) @ g.W
        return g, J_S

    def error_jacobian(self, q: ArrayLike, r2_guess: Optional[ArrayLike] = None) -> np.ndarray:
        """J_e: leg length change per tool point displacement (world), heads held:
        dL = J J_S^-1 R0^T dS (the exact version of eq. 37's J_e, used by eqs. 37, 43).

        Parameters
        ----------
        q : array_like, (5,) or (N, 5)
            Axis positions (m, rad), AXIS_NAMES order.
        r2_guess : array_like, optional
            As for forward.

        Returns
        -------
        ndarray, (3, 3) or (N, 3, 3)
            J_e (m of leg per m of tool displacement, dimensionless).
        """
        q, single = self._split(q)
        if single:
            return self._error_jacobian_single(q[0], r2_guess)
        g, J_S = self._tool_jacobian(q, r2_guess, single)
        Je = np.linalg.solve(J_S.transpose(0, 2, 1), g.J.transpose(0, 2, 1)).transpose(0, 2, 1)
        return Je @ self.R0.T

    def _error_jacobian_single(self, q, r2_guess):
        """error_jacobian for one sample, in plain floats (the controller's 1 ms path)."""
        r2 = self._platform(q[None, :3], r2_guess, True)[0]
        _, J, R, W, L = self.parallel._scalar_legs_jacobian(*r2.tolist(), full=True)
        psi, phi = float(q[3]), float(q[4])
        c, s = math.cos(psi), math.sin(psi)
        cp, sp = math.cos(phi), math.sin(phi)
        # S - O3 = R_p Rz(psi) Rx(phi - pi/2) (0, d2, tool); Rx(phi - pi/2) (0, a, b) =
        # (0, a sin(phi) + b cos(phi), -a cos(phi) + b sin(phi))
        hy = self.d2 * sp + self.tool_length * cp
        hz = -self.d2 * cp + self.tool_length * sp
        hh = (-s * hy, c * hy, hz)
        h = [R[i][0] * hh[0] + R[i][1] * hh[1] + R[i][2] * hh[2] for i in range(3)]
        e = (R[0][2], R[1][2], R[2][2])
        k = self.d1 / L
        # J_S = E + k (E - e e^T) - [h]x W
        hx = ((0.0, -h[2], h[1]), (h[2], 0.0, -h[0]), (-h[1], h[0], 0.0))
        JS = [[(1.0 + k if i == j else 0.0) - k * e[i] * e[j]
               - (hx[i][0] * W[0][j] + hx[i][1] * W[1][j] + hx[i][2] * W[2][j])
               for j in range(3)] for i in range(3)]
        (a, b, cc), (d, ee, g), (hh0, ii, jj) = JS
        co = ((ee * jj - g * ii, cc * ii - b * jj, b * g - cc * ee),
              (g * hh0 - d * jj, a * jj - cc * hh0, cc * d - a * g),
              (d * ii - ee * hh0, b * hh0 - a * ii, a * ee - b * d))       # adjugate of J_S
        det = a * co[0][0] + b * co[1][0] + cc * co[2][0]
        JSi = [[co[i][j] / det for j in range(3)] for i in range(3)]
        JJ = [[J[i][0] * JSi[0][j] + J[i][1] * JSi[1][j] + J[i][2] * JSi[2][j]
               for j in range(3)] for i in range(3)]
        return np.array(JJ) @ self._R0T

    def platform_error_jacobian(self, q: ArrayLike, r2_guess: Optional[ArrayLike] = None,
                                world: bool = False) -> np.ndarray:
        """The exact J of the platform (eq. 18): dL per displacement of O2, (3, 3) or
        (N, 3, 3); O2 in the fixed frame, or in world with `world`."""
        q, single = self._split(q)
        r2 = self._platform(q[:, :3], r2_guess, single)
        J = self.parallel._geo(r2).J
        J = J @ self.R0.T if world else J
        return J[0] if single else J

    def paper_error_jacobian(self, q: ArrayLike, r2_guess: Optional[ArrayLike] = None,
                             world: bool = False) -> np.ndarray:
        """Eq. (37)'s matrix literally: rows e_i^T - (e_i . e_L) r_ui^T / L2 (O2 displacement
        in the fixed frame, or world); ignores the U joint's twist (K3)."""
        q, single = self._split(q)
        r2 = self._platform(q[:, :3], r2_guess, single)
        J = self.parallel.paper_jacobian(r2)
        J = J @ self.R0.T if world else J
        return J[0] if single else J
