"""Single-sample fast paths of the kinematics and dynamics (the 1 ms loop's hot calls).

The vectorised numpy implementations (parallel.py, dynamics.py, robot.py) are the
documented reference; these kernels compute the same formulas for one sample on scalars
and preallocated arrays, compiled by numba when it is installed (jit.py), and the tests
(tests/unit/test_fast_paths.py) hold them to the reference (1e-12 relative) on random
states across the workspace.

API (stable):
    fk = FastKinematics(robot_model)     packs the model's constants, compiles/loads the
                                         kernels and runs each once (no JIT in the loop)
    fk.forward(legs, r2_guess=None, tol=1e-12, max_iterations=30, step_tol=1e-7,
               out=None, jacobian_out=None) -> r2 (3,)
        ParallelModule.forward for one sample (same Newton iteration, same floats: bitwise
        equal to its single-sample path), with J at the solution into `jacobian_out`.
        Raises ForwardKinematicsError.
    fk.jacobian(r2, out=None) -> J (3, 3)                      eq. (18), exact (K3)
    fk.leg_space_terms(r2, r2dot, out=None) -> (M_q, C_q, G_q)  eq. (25), geometry once
    fk.tool_state(q, qdot, r2, out=None) -> ToolState(position S, normal w,
        rotation R_4, velocity Sdot, normal_rate wdot, angular_velocity), world frame,
        from the platform position r2 already solved for q[:3] (no second Newton solve)
    fk.params: the packed constants (float64) the kernels read (layout: P_* below)
Kernels (module functions, for callers that fuse them into their own loop):
    geometry(par, x, y, z, g), forward_kinematics(par, legs, x, y, z, tol, max_iterations,
    step_tol, r2, J, g), leg_space_kernel(par, r2, r2dot, Mq, Cq, Gq, J, Jinv, work),
    tool_kernel(par, q, qdot, r2, g, S, w, R4, Sdot, wdot, omega),
    forward_tool_kernel(...) (the plant's end of period: forward kinematics, J, J^-1 and
    the tool state in one call), dynamics_kernel(...) (the plant's start of period),
    inv3_kernel(m, out) (3x3 inverse by cofactors; inv3(m, out) runs its formula as plain
    Python for the numpy paths).
All vectors in the fixed frame O1 unless a name says world.
"""

import math
from dataclasses import dataclass

import numpy as np

from .frames import world_to_fixed_vector
from .jit import HAVE_JIT, kernel, python_function
from .parallel import ForwardKinematicsError

__all__ = ['FastKinematics', 'ToolState', 'HAVE_JIT', 'geometry', 'forward_kinematics',
           'leg_space_kernel', 'tool_kernel', 'forward_tool_kernel', 'dynamics_kernel',
           'inv3', 'inv3_kernel', 'GEOMETRY_SIZE', 'WORK_SIZE', 'PAR_SIZE']

# ---------------------------------------------------------------- packed constants (par)
P_U = 0            # fixed hinges U_i, rows (9)
P_u = 9            # platform hinges u_i, rows (9)
P_D1 = 18          # d1
P_M_BODY = 19      # moving body mass
P_M_TUBE = 20      # UP outer tube mass
P_M_CYL = 21
P_M_ROD = 22
P_C_CYL = 23       # cylinder com distance from U_i
P_L_ROD = 24       # rod com distance back from u_i
P_IT_LEG = 25      # transverse inertia of cylinder + rod
P_D_TUBE = 26      # tube com distance from O1
P_IT_TUBE = 27     # tube transverse inertia
P_DI_TUBE = 28     # tube axial - transverse inertia
P_G = 29           # gravity, fixed frame (3)
P_COM = 32         # moving body com, platform frame (3)
P_IBODY = 35       # moving body inertia about its com, platform axes (9)
P_R0 = 44          # R_O_O1 (9), world <- fixed
P_Q1 = 53          # O1 in world (3)
P_D2 = 56
P_TOOL = 57
PAR_SIZE = 58

# ---------------------------------------------------------------- geometry work layout (g)
G_R = 0            # R_p (3x3)
G_RU = 9           # rows r_ui = R_p u_i
G_E = 18           # rows e_i
G_L = 27           # l_i (3)
G_J = 30           # J (3x3)
G_W = 39           # W (3x3): omega = W r2dot
G_C = 48           # rows c_i = r_ui x e_i
G_GA = 57          # grad alpha (3)
G_GB = 60          # grad beta (3)
G_L2 = 63          # L2 = |r2|
G_RHO = 64
G_Q = 65           # y^2 + z^2
G_X = 66           # r2 (3)
GEOMETRY_SIZE = 72

# ---------------------------------------------------------------- dynamics work layout
W_GEO = 0
W_OMEGA = 72       # (3)
W_WD = 75          # W_dot (3x3)
W_EDOT = 84        # rows edot_i
W_LDOT = 93        # (3)
W_JD = 96          # J_dot (3x3)
W_M = 105          # task-space M (3x3)
W_C = 114
W_G = 123          # (3)
W_JS = 126         # Js of one point (3x3)
W_JSD = 135
W_KJS = 144
W_KJSD = 153
W_IP = 162         # (3x3)
W_T1 = 171
W_T2 = 180
W_T3 = 189
WORK_SIZE = 200


# ---------------------------------------------------------------- small helpers
@kernel
def _mat(a, offset):
    return a[offset:offset + 9].reshape((3, 3))


@kernel
def _matmul(A, B, out):
    """out = A @ B (3x3; out must not alias A or B)."""
    for i in range(3):
        a0, a1, a2 = A[i, 0], A[i, 1], A[i, 2]
        for j in range(3):
            out[i, j] = a0 * B[0, j] + a1 * B[1, j] + a2 * B[2, j]


@kernel
def _matmul_tn(A, B, out):
    """out = A^T @ B (3x3)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = A[0, i] * B[0, j] + A[1, i] * B[1, j] + A[2, i] * B[2, j]


@kernel
def _add_matmul_tn(A, B, out):
    """out += A^T @ B (3x3)."""
    for i in range(3):
        for j in range(3):
            out[i, j] += A[0, i] * B[0, j] + A[1, i] * B[1, j] + A[2, i] * B[2, j]


@kernel
def _inv3_entries(a, b, c, d, e, f, g, h, i, out):
    """The inverse of [[a, b, c], [d, e, f], [g, h, i]] into out by cofactors (cheaper than
    numpy.linalg for one); False (out unchanged) when singular or not finite."""
    A, B, C = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * A + b * B + c * C
    if det == 0.0 or not math.isfinite(det):
        return False
    r = 1.0 / det
    out[0, 0], out[0, 1], out[0, 2] = A * r, (c * h - b * i) * r, (b * f - c * e) * r
    out[1, 0], out[1, 1], out[1, 2] = B * r, (a * i - c * g) * r, (c * d - a * f) * r
    out[2, 0], out[2, 1], out[2, 2] = C * r, (b * g - a * h) * r, (a * e - b * d) * r
    return True


@kernel
def inv3_kernel(m, out):
    """The inverse of the 3x3 matrix m into out (cofactors); False when singular."""
    return _inv3_entries(m[0, 0], m[0, 1], m[0, 2], m[1, 0], m[1, 1], m[1, 2], m[2, 0],
                         m[2, 1], m[2, 2], out)


def inv3(m, out):
    """inv3_kernel for the numpy paths: the same formula as plain Python on Python floats
    (the same results whether or not numba is installed). Raises LinAlgError when m is
    singular or not finite; returns out."""
    if not _inv3_python(*m.ravel().tolist(), out):
        raise np.linalg.LinAlgError('singular 3x3 matrix')
    return out


_inv3_python = python_function(_inv3_entries)


@kernel
def _solve3(J, f0, f1, f2):
    """J dx = f by Cramer's rule (ParallelModule._solve3, same floats)."""
    a, b, c = J[0, 0], J[0, 1], J[0, 2]
    d, e, g = J[1, 0], J[1, 1], J[1, 2]
    h, i, j = J[2, 0], J[2, 1], J[2, 2]
    A = e * j - g * i
    B = g * h - d * j
    C = d * i - e * h
    det = a * A + b * B + c * C
    x0 = (f0 * A + f1 * (c * i - b * j) + f2 * (b * g - c * e)) / det
    x1 = (f0 * B + f1 * (a * j - c * h) + f2 * (c * d - a * g)) / det
    x2 = (f0 * C + f1 * (b * h - a * i) + f2 * (a * e - b * d)) / det
    return x0, x1, x2


# ---------------------------------------------------------------- position level
@kernel
def geometry(par, x, y, z, g):
    """Eqs. (11)-(13), (18) at r2 = (x, y, z): R_p, r_ui, e_i, l_i, W and the exact J into
    the work array g (layout G_*). The floats of ParallelModule._scalar_legs_jacobian."""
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
    R = _mat(g, G_R)
    R[0, 0], R[0, 1], R[0, 2] = r00, 0.0, r02
    R[1, 0], R[1, 1], R[1, 2] = r10, r11, r12
    R[2, 0], R[2, 1], R[2, 2] = r20, r21, r22
    W = _mat(g, G_W)
    W[0, 0], W[0, 1], W[0, 2] = 0.0, ga1, ga2
    W[1, 0], W[1, 1], W[1, 2] = r11 * gb0, r11 * gb1, r11 * gb2
    W[2, 0], W[2, 1], W[2, 2] = r21 * gb0, r21 * gb1, r21 * gb2
    g[G_GA], g[G_GA + 1], g[G_GA + 2] = 0.0, ga1, ga2
    g[G_GB], g[G_GB + 1], g[G_GB + 2] = gb0, gb1, gb2
    g[G_L2] = L
    g[G_RHO] = rho
    g[G_Q] = q
    g[G_X], g[G_X + 1], g[G_X + 2] = x, y, z
    RU = _mat(g, G_RU)
    E = _mat(g, G_E)
    J = _mat(g, G_J)
    Cm = _mat(g, G_C)
    for i in range(3):
        ux, uy, uz = par[P_u + 3 * i], par[P_u + 3 * i + 1], par[P_u + 3 * i + 2]
        Ux, Uy, Uz = par[P_U + 3 * i], par[P_U + 3 * i + 1], par[P_U + 3 * i + 2]
        rx = r00 * ux + r02 * uz
        ry = r10 * ux + r11 * uy + r12 * uz
        rz = r20 * ux + r21 * uy + r22 * uz
        sx, sy, sz = x + rx - Ux, y + ry - Uy, z + rz - Uz          # eq. (11)
        l = math.sqrt(sx * sx + sy * sy + sz * sz)                  # eq. (12)
        il = 1.0 / l
        ex, ey, ez = sx * il, sy * il, sz * il
        c0 = ry * ez - rz * ey
        c1 = rz * ex - rx * ez
        c2 = rx * ey - ry * ex
        m = c1 * r11 + c2 * r21
        RU[i, 0], RU[i, 1], RU[i, 2] = rx, ry, rz
        E[i, 0], E[i, 1], E[i, 2] = ex, ey, ez
        Cm[i, 0], Cm[i, 1], Cm[i, 2] = c0, c1, c2
        g[G_L + i] = l
        # J_i = e_i + c_i W (eq. 18 exact, K3)
        J[i, 0], J[i, 1], J[i, 2] = ex + m * gb0, ey + c0 * ga1 + m * gb1, \
            ez + c0 * ga2 + m * gb2


@kernel
def forward_kinematics(par, legs, x, y, z, tol, max_iterations, step_tol, r2, J, g):
    """Newton on eq. (12) from the guess r2 = (x, y, z) (ParallelModule._forward_scalar,
    same floats). Writes r2 and J at r2 (and the geometry there into g). Returns
    (iterations, residual); iterations is negative when it did not converge (diverged,
    NaN or too many)."""
    t0, t1, t2 = legs[0], legs[1], legs[2]
    residual = math.inf
    iteration = 0
    for iteration in range(1, max_iterations + 1):
        geometry(par, x, y, z, g)
        f0 = g[G_L] - t0
        f1 = g[G_L + 1] - t1
        f2 = g[G_L + 2] - t2
        residual = abs(f0)                      # max() of the three, Python's semantics
        if abs(f1) > residual:
            residual = abs(f1)
        if abs(f2) > residual:
            residual = abs(f2)
        if residual <= tol:
            r2[0], r2[1], r2[2] = x, y, z
            J[:, :] = _mat(g, G_J)
            return iteration, residual
        if not residual < 1.0:
            break
        d0, d1, d2 = _solve3(_mat(g, G_J), f0, f1, f2)
        x, y, z = x - d0, y - d1, z - d2
        step = abs(d0)
        if abs(d1) > step:
            step = abs(d1)
        if abs(d2) > step:
            step = abs(d2)
        if step <= step_tol:
            r2[0], r2[1], r2[2] = x, y, z
            geometry(par, x, y, z, g)
            J[:, :] = _mat(g, G_J)
            return iteration, residual
    return -iteration, residual


# ---------------------------------------------------------------- velocity level, dynamics
@kernel
def _rates(par, v, w):
    """ParallelModule._rates for one sample: omega, W_dot, e_i dot, l_i dot, J_dot."""
    g = w[W_GEO:W_GEO + GEOMETRY_SIZE]
    x, y, z = g[G_X], g[G_X + 1], g[G_X + 2]
    q, rho, L = g[G_Q], g[G_RHO], g[G_L2]
    vx, vy, vz = v[0], v[1], v[2]
    W = _mat(g, G_W)
    ga1, ga2 = g[G_GA + 1], g[G_GA + 2]
    gb0, gb1, gb2 = g[G_GB], g[G_GB + 1], g[G_GB + 2]
    om = w[W_OMEGA:W_OMEGA + 3]
    for i in range(3):
        om[i] = W[i, 0] * vx + W[i, 1] * vy + W[i, 2] * vz       # platform angular velocity
    adot = ga1 * vy + ga2 * vz
    yvy_zvz = y * vy + z * vz
    qdot = 2.0 * yvy_zvz
    gad1 = (-vz - ga1 * qdot) / q
    gad2 = (vy - ga2 * qdot) / q
    D = L * L * rho
    Ddot_D = 2.0 * (x * vx + y * vy + z * vz) / (L * L) + yvy_zvz / q
    gbd0 = qdot / D - gb0 * Ddot_D
    gbd1 = -(vx * y + x * vy) / D - gb1 * Ddot_D
    gbd2 = -(vx * z + x * vz) / D - gb2 * Ddot_D
    R = _mat(g, G_R)
    y21, y22 = R[1, 1], R[2, 1]                                 # y2 = (0, z, -y) / rho
    yd1, yd2 = y * (adot / rho), z * (adot / rho)               # y2_dot
    Wd = _mat(w, W_WD)
    Wd[0, 0], Wd[0, 1], Wd[0, 2] = 0.0, gad1, gad2
    Wd[1, 0] = yd1 * gb0 + y21 * gbd0
    Wd[1, 1] = yd1 * gb1 + y21 * gbd1
    Wd[1, 2] = yd1 * gb2 + y21 * gbd2
    Wd[2, 0] = yd2 * gb0 + y22 * gbd0
    Wd[2, 1] = yd2 * gb1 + y22 * gbd1
    Wd[2, 2] = yd2 * gb2 + y22 * gbd2
    RU = _mat(g, G_RU)
    E = _mat(g, G_E)
    Cm = _mat(g, G_C)
    Ed = _mat(w, W_EDOT)
    Jd = _mat(w, W_JD)
    o0, o1, o2 = om[0], om[1], om[2]
    for i in range(3):
        rx, ry, rz = RU[i, 0], RU[i, 1], RU[i, 2]
        ex, ey, ez = E[i, 0], E[i, 1], E[i, 2]
        rdx = o1 * rz - o2 * ry                                 # r_ui dot = omega x r_ui
        rdy = o2 * rx - o0 * rz
        rdz = o0 * ry - o1 * rx
        sdx, sdy, sdz = vx + rdx, vy + rdy, vz + rdz
        ld = ex * sdx + ey * sdy + ez * sdz
        il = 1.0 / g[G_L + i]
        edx, edy, edz = (sdx - ex * ld) * il, (sdy - ey * ld) * il, (sdz - ez * ld) * il
        Ed[i, 0], Ed[i, 1], Ed[i, 2] = edx, edy, edz
        w[W_LDOT + i] = ld
        cd0 = (rdy * ez - rdz * ey) + (ry * edz - rz * edy)     # c_dot
        cd1 = (rdz * ex - rdx * ez) + (rz * edx - rx * edz)
        cd2 = (rdx * ey - rdy * ex) + (rx * edy - ry * edx)
        c0, c1, c2 = Cm[i, 0], Cm[i, 1], Cm[i, 2]
        for j in range(3):                                      # J_dot = E_dot + c_dot W + c W_dot
            Jd[i, j] = (Ed[i, j] + (cd0 * W[0, j] + cd1 * W[1, j] + cd2 * W[2, j])
                        + (c0 * Wd[0, j] + c1 * Wd[1, j] + c2 * Wd[2, j]))


@kernel
def _point_jacobians(W, Wd, om, ax, ay, az, base, Js, Jsd):
    """Js = base I - [a]x W and its rate -([omega x a]x W + [a]x W_dot) of a point a of the
    platform (or of the tube, which turns with it)."""
    adx = om[1] * az - om[2] * ay
    ady = om[2] * ax - om[0] * az
    adz = om[0] * ay - om[1] * ax
    for j in range(3):
        w0, w1, w2 = W[0, j], W[1, j], W[2, j]
        d0, d1, d2 = Wd[0, j], Wd[1, j], Wd[2, j]
        Js[0, j] = -(ay * w2 - az * w1)
        Js[1, j] = -(az * w0 - ax * w2)
        Js[2, j] = -(ax * w1 - ay * w0)
        Jsd[0, j] = -((ady * w2 - adz * w1) + (ay * d2 - az * d1))
        Jsd[1, j] = -((adz * w0 - adx * w2) + (az * d0 - ax * d2))
        Jsd[2, j] = -((adx * w1 - ady * w0) + (ax * d1 - ay * d0))
    Js[0, 0] += base
    Js[1, 1] += base
    Js[2, 2] += base


@kernel
def _task_terms(par, w):
    """ParallelDynamics._task for one sample (geometry and rates already in w): the
    task-space M, C, G summed over the five points the eight bodies follow."""
    g = w[W_GEO:W_GEO + GEOMETRY_SIZE]
    W = _mat(g, G_W)
    Wd = _mat(w, W_WD)
    om = w[W_OMEGA:W_OMEGA + 3]
    R = _mat(g, G_R)
    RU = _mat(g, G_RU)
    E = _mat(g, G_E)
    Ed = _mat(w, W_EDOT)
    M = _mat(w, W_M)
    C = _mat(w, W_C)
    G = w[W_G:W_G + 3]
    Js = _mat(w, W_JS)
    Jsd = _mat(w, W_JSD)
    KJs = _mat(w, W_KJS)
    KJsd = _mat(w, W_KJSD)
    M[:, :] = 0.0
    C[:, :] = 0.0
    G[:] = 0.0
    gx, gy, gz = par[P_G], par[P_G + 1], par[P_G + 2]
    mc, mr, It = par[P_M_CYL], par[P_M_ROD], par[P_IT_LEG]
    for p in range(5):
        if p == 0:                                   # moving body com: R_p c
            cx, cy, cz = par[P_COM], par[P_COM + 1], par[P_COM + 2]
            ax = R[0, 0] * cx + R[0, 1] * cy + R[0, 2] * cz
            ay = R[1, 0] * cx + R[1, 1] * cy + R[1, 2] * cz
            az = R[2, 0] * cx + R[2, 1] * cy + R[2, 2] * cz
            base = 1.0
        elif p == 1:                                 # tube com d_t e_L, turning about O1
            dt = par[P_D_TUBE]
            ax, ay, az = dt * R[0, 2], dt * R[1, 2], dt * R[2, 2]
            base = 0.0
        else:                                        # u_i
            i = p - 2
            ax, ay, az = RU[i, 0], RU[i, 1], RU[i, 2]
            base = 1.0
        _point_jacobians(W, Wd, om, ax, ay, az, base, Js, Jsd)
        if p < 2:
            m = par[P_M_BODY] if p == 0 else par[P_M_TUBE]
            for r in range(3):
                for j in range(3):
                    KJs[r, j] = m * Js[r, j]
                    KJsd[r, j] = m * Jsd[r, j]
            fx, fy, fz = m * gx, m * gy, m * gz
        else:
            # leg i: K = m_r e e^T + kappa P, B = b1 P + b2 edot e^T + b3 e edot^T (_task)
            i = p - 2
            ex, ey, ez = E[i, 0], E[i, 1], E[i, 2]
            edx, edy, edz = Ed[i, 0], Ed[i, 1], Ed[i, 2]
            il = 1.0 / g[G_L + i]
            ld = w[W_LDOT + i]
            a = par[P_C_CYL] * il
            a_dot = -a * ld * il
            b = 1.0 - par[P_L_ROD] * il
            b_dot = par[P_L_ROD] * ld * il * il
            kappa = mc * a * a + mr * b * b + It * il * il
            b1 = mc * a * a_dot + mr * b * b_dot - It * ld * il * il * il
            b2 = mr * (1.0 - b) * b - mc * a * a - It * il * il
            b3 = mr * (1.0 - b)
            for j in range(3):
                s0, s1, s2 = Js[0, j], Js[1, j], Js[2, j]
                es = ex * s0 + ey * s1 + ez * s2
                eds = edx * s0 + edy * s1 + edz * s2
                k = (mr - kappa) * es
                KJs[0, j] = kappa * s0 + k * ex
                KJs[1, j] = kappa * s1 + k * ey
                KJs[2, j] = kappa * s2 + k * ez
                t0, t1, t2 = Jsd[0, j], Jsd[1, j], Jsd[2, j]
                et = ex * t0 + ey * t1 + ez * t2
                k = (mr - kappa) * et
                KJsd[0, j] = (kappa * t0 + k * ex) + (b1 * (s0 - ex * es) + b2 * edx * es
                                                      + b3 * ex * eds)
                KJsd[1, j] = (kappa * t1 + k * ey) + (b1 * (s1 - ey * es) + b2 * edy * es
                                                      + b3 * ey * eds)
                KJsd[2, j] = (kappa * t2 + k * ez) + (b1 * (s2 - ez * es) + b2 * edz * es
                                                      + b3 * ez * eds)
            eg = ex * gx + ey * gy + ez * gz
            fx = mc * a * (gx - ex * eg) + mr * (ex * eg + b * (gx - ex * eg))
            fy = mc * a * (gy - ey * eg) + mr * (ey * eg + b * (gy - ey * eg))
            fz = mc * a * (gz - ez * eg) + mr * (ez * eg + b * (gz - ez * eg))
        _add_matmul_tn(Js, KJs, M)
        _add_matmul_tn(Js, KJsd, C)
        for j in range(3):
            G[j] -= Js[0, j] * fx + Js[1, j] * fy + Js[2, j] * fz
    # platform + tube rotation: Ip = R I_b R^T + It E + dI e e^T, omega = W r2dot
    Ip = _mat(w, W_IP)
    T1 = _mat(w, W_T1)
    T2 = _mat(w, W_T2)
    Ib = _mat(par, P_IBODY)
    _matmul(R, Ib, T1)
    for i in range(3):
        for j in range(3):
            Ip[i, j] = (T1[i, 0] * R[j, 0] + T1[i, 1] * R[j, 1] + T1[i, 2] * R[j, 2]) \
                + par[P_DI_TUBE] * R[i, 2] * R[j, 2]
        Ip[i, i] += par[P_IT_TUBE]
    _matmul(Ip, W, T1)                                      # Ip W
    _add_matmul_tn(W, T1, M)
    _matmul(Ip, Wd, T2)                                     # Ip W_dot + [omega]x Ip W
    o0, o1, o2 = om[0], om[1], om[2]
    for j in range(3):
        p0, p1, p2 = T1[0, j], T1[1, j], T1[2, j]
        T2[0, j] += o1 * p2 - o2 * p1
        T2[1, j] += o2 * p0 - o0 * p2
        T2[2, j] += o0 * p1 - o1 * p0
    _add_matmul_tn(W, T2, C)


@kernel
def leg_space_kernel(par, r2, r2dot, Mq, Cq, Gq, J, Jinv, w):
    """Eq. (25) for one sample: M_q = J^-T M J^-1, C_q = J^-T (C - M J^-1 Jdot) J^-1,
    G_q = J^-T G (ParallelDynamics.leg_space_terms), the geometry computed once. Also
    writes J and J^-1. Returns False when J is singular."""
    geometry(par, r2[0], r2[1], r2[2], w[W_GEO:W_GEO + GEOMETRY_SIZE])
    J[:, :] = _mat(w, W_GEO + G_J)
    if not inv3_kernel(J, Jinv):
        return False
    _rates(par, r2dot, w)
    _task_terms(par, w)
    _leg_space(w, Jinv, Mq, Cq, Gq)
    return True


@kernel
def _leg_space(w, Jinv, Mq, Cq, Gq):
    M = _mat(w, W_M)
    C = _mat(w, W_C)
    G = w[W_G:W_G + 3]
    Jd = _mat(w, W_JD)
    T1 = _mat(w, W_T1)
    T2 = _mat(w, W_T2)
    T3 = _mat(w, W_T3)
    _matmul(M, Jinv, T1)                 # M J^-1
    _matmul_tn(Jinv, T1, Mq)
    _matmul(Jd, Jinv, T2)                # Jdot J^-1
    _matmul(T1, T2, T3)                  # M J^-1 Jdot J^-1
    _matmul(C, Jinv, T2)                 # C J^-1
    for i in range(3):
        for j in range(3):
            T2[i, j] -= T3[i, j]
    _matmul_tn(Jinv, T2, Cq)
    for i in range(3):
        Gq[i] = Jinv[0, i] * G[0] + Jinv[1, i] * G[1] + Jinv[2, i] * G[2]


@kernel
def dynamics_kernel(par, r2, legs_v, Jinv, r2dot, Mq, Cq, Gq, w):
    """The servo plant's start of period: r2dot = J^-1 Ldot with the caller's J^-1 (of the
    current r2), then M_q, C_q, G_q at (r2, r2dot)."""
    for i in range(3):
        r2dot[i] = Jinv[i, 0] * legs_v[0] + Jinv[i, 1] * legs_v[1] + Jinv[i, 2] * legs_v[2]
    geometry(par, r2[0], r2[1], r2[2], w[W_GEO:W_GEO + GEOMETRY_SIZE])
    _rates(par, r2dot, w)
    _task_terms(par, w)
    _leg_space(w, Jinv, Mq, Cq, Gq)
    return True


# ---------------------------------------------------------------- the whole machine
@kernel
def tool_kernel(par, q, qdot, r2, g, S, wv, R4, Sdot, wdot, omega):
    """OmprRobot.forward + tool_velocity for one sample at the platform position r2 (already
    solved for the legs q[:3]; the geometry at r2 must be in g): tool point S, spindle axis
    w, spindle rotation R_4 = R0 R_p Rz(psi) Rx(phi - pi/2), Sdot, wdot and the spindle's
    angular velocity, world frame. Returns False when J is singular."""
    R = _mat(g, G_R)
    W = _mat(g, G_W)
    J = _mat(g, G_J)
    R0 = _mat(par, P_R0)
    L = g[G_L2]
    d1, d2, tool = par[P_D1], par[P_D2], par[P_TOOL]
    psi, phi = q[3], q[4]
    c, s = math.cos(psi), math.sin(psi)
    ct, st = math.sin(phi), -math.cos(phi)           # cos, sin of phi - pi/2
    h00, h01, h02 = c, -s * ct, s * st
    h10, h11, h12 = s, c * ct, -c * st
    h20, h21, h22 = 0.0, st, ct
    # HR = R_p H (fixed frame): columns x4, y4 (arm), z4 = w
    hr = R4                                          # R4 holds HR until the end
    for i in range(3):
        r0, r1, r2_ = R[i, 0], R[i, 1], R[i, 2]
        hr[i, 0] = r0 * h00 + r1 * h10 + r2_ * h20
        hr[i, 1] = r0 * h01 + r1 * h11 + r2_ * h21
        hr[i, 2] = r0 * h02 + r1 * h12 + r2_ * h22
    e0, e1, e2 = R[0, 2], R[1, 2], R[2, 2]
    x3_0, x3_1, x3_2 = hr[0, 0], hr[1, 0], hr[2, 0]
    y4_0, y4_1, y4_2 = hr[0, 1], hr[1, 1], hr[2, 1]
    z4_0, z4_1, z4_2 = hr[0, 2], hr[1, 2], hr[2, 2]
    # S - O1 in the fixed frame: r3 + d2 y4 + tool z4, r3 = r2 + d1 e_L
    p0 = r2[0] + d1 * e0 + d2 * y4_0 + tool * z4_0
    p1 = r2[1] + d1 * e1 + d2 * y4_1 + tool * z4_1
    p2 = r2[2] + d1 * e2 + d2 * y4_2 + tool * z4_2
    # rates
    v0, v1, v2 = _solve3(J, qdot[0], qdot[1], qdot[2])
    ev = e0 * v0 + e1 * v1 + e2 * v2
    k = d1 / L
    o0 = W[0, 0] * v0 + W[0, 1] * v1 + W[0, 2] * v2 + qdot[3] * e0 + qdot[4] * x3_0
    o1 = W[1, 0] * v0 + W[1, 1] * v1 + W[1, 2] * v2 + qdot[3] * e1 + qdot[4] * x3_1
    o2 = W[2, 0] * v0 + W[2, 1] * v1 + W[2, 2] * v2 + qdot[3] * e2 + qdot[4] * x3_2
    rd0 = v0 + k * (v0 - e0 * ev)
    rd1 = v1 + k * (v1 - e1 * ev)
    rd2 = v2 + k * (v2 - e2 * ev)
    s0 = d2 * y4_0 + tool * z4_0                      # S - O3
    s1 = d2 * y4_1 + tool * z4_1
    s2 = d2 * y4_2 + tool * z4_2
    sd0 = rd0 + (o1 * s2 - o2 * s1)
    sd1 = rd1 + (o2 * s0 - o0 * s2)
    sd2 = rd2 + (o0 * s1 - o1 * s0)
    wd0 = o1 * z4_2 - o2 * z4_1
    wd1 = o2 * z4_0 - o0 * z4_2
    wd2 = o0 * z4_1 - o1 * z4_0
    for i in range(3):
        a0, a1, a2 = R0[i, 0], R0[i, 1], R0[i, 2]
        S[i] = a0 * p0 + a1 * p1 + a2 * p2 + par[P_Q1 + i]
        Sdot[i] = a0 * sd0 + a1 * sd1 + a2 * sd2
        wdot[i] = a0 * wd0 + a1 * wd1 + a2 * wd2
        omega[i] = a0 * o0 + a1 * o1 + a2 * o2
    for j in range(3):                               # R4 = R0 HR, column by column
        h0, h1, h2 = hr[0, j], hr[1, j], hr[2, j]
        c0 = R0[0, 0] * h0 + R0[0, 1] * h1 + R0[0, 2] * h2
        c1 = R0[1, 0] * h0 + R0[1, 1] * h1 + R0[1, 2] * h2
        c2 = R0[2, 0] * h0 + R0[2, 1] * h1 + R0[2, 2] * h2
        R4[0, j], R4[1, j], R4[2, j] = c0, c1, c2
    for i in range(3):
        wv[i] = R4[i, 2]
    return math.isfinite(v0 + v1 + v2)


@kernel
def forward_tool_kernel(par, q, qdot, r2, r2dot, dt, tol, max_iterations, step_tol,
                        with_tool, J, Jinv, g, S, wv, R4, Sdot, wdot, omega):
    """The servo plant's end of period: r2 by Newton on the legs q[:3] from the guess
    r2 + dt r2dot (first-order warm start), J and J^-1 there and, with `with_tool`, the
    true tool state (tool_kernel) at (q, qdot). Returns (status, iterations, residual):
    status 0 ok, 1 forward kinematics did not converge, 2 J singular."""
    gx = r2[0] + dt * r2dot[0]
    gy = r2[1] + dt * r2dot[1]
    gz = r2[2] + dt * r2dot[2]
    iterations, residual = forward_kinematics(par, q[:3], gx, gy, gz, tol, max_iterations,
                                              step_tol, r2, J, g)
    if iterations < 0:
        return 1, -iterations, residual
    if not inv3_kernel(J, Jinv):
        return 2, iterations, residual
    if with_tool:
        tool_kernel(par, q, qdot, r2, g, S, wv, R4, Sdot, wdot, omega)
    return 0, iterations, residual


# ---------------------------------------------------------------- the Python facade
@dataclass(frozen=True, eq=False)
class ToolState:
    """The true tool state of one sample, world frame (OmprRobot.forward/tool_velocity)."""
    position: np.ndarray            # S (3,)
    normal: np.ndarray              # w (3,)
    rotation: np.ndarray            # R_4 (3, 3): x4, y4 along the arm, z4 = w
    velocity: np.ndarray            # dS/dt (3,)
    normal_rate: np.ndarray         # dw/dt (3,)
    angular_velocity: np.ndarray    # of the spindle frame (3,)


def pack_parameters(robot):
    """The model's constants in the layout the kernels read (float64, PAR_SIZE)."""
    par = np.zeros(PAR_SIZE)
    geo = robot.parallel
    inertia = robot.inertia
    tube, cyl, rod = inertia.up_outer_tube, inertia.leg_cylinder, inertia.leg_rod
    par[P_U:P_U + 9] = np.asarray(geo.fixed_hinges, float).reshape(9)
    par[P_u:P_u + 9] = np.asarray(geo.platform_hinges, float).reshape(9)
    par[P_D1] = float(geo.d1)
    par[P_M_BODY] = float(inertia.moving_body.mass)
    par[P_M_TUBE] = float(tube.mass)
    par[P_M_CYL] = float(cyl.mass)
    par[P_M_ROD] = float(rod.mass)
    par[P_C_CYL] = float(cyl.com_distance)
    par[P_L_ROD] = float(rod.com_distance_from_top)
    par[P_IT_LEG] = float(cyl.inertia_transverse + rod.inertia_transverse)
    par[P_D_TUBE] = float(tube.com_distance)
    par[P_IT_TUBE] = float(tube.inertia_transverse)
    par[P_DI_TUBE] = float(tube.inertia_axial - tube.inertia_transverse)
    par[P_G:P_G + 3] = world_to_fixed_vector(inertia.gravity, robot)
    par[P_COM:P_COM + 3] = np.asarray(inertia.moving_body.com, float)
    par[P_IBODY:P_IBODY + 9] = np.asarray(inertia.moving_body.inertia, float).reshape(9)
    par[P_R0:P_R0 + 9] = np.asarray(robot.frames.R_O_O1, float).reshape(9)
    par[P_Q1:P_Q1 + 3] = np.asarray(robot.frames.fixed_platform_origin, float)
    par[P_D2] = float(robot.serial.d2)
    par[P_TOOL] = float(robot.serial.tool_length)
    return par


class FastKinematics:
    """Single-sample kinematics and dynamics of one robot model (see the module doc)."""

    def __init__(self, robot, warm_up=True):
        from .parallel import ParallelModule
        self.robot = robot
        self.params = pack_parameters(robot)
        self.home_r2 = np.array(ParallelModule(robot).home_r2, float)
        self._g = np.zeros(GEOMETRY_SIZE)
        self._w = np.zeros(WORK_SIZE)
        self._J = np.zeros((3, 3))
        self._Jinv = np.zeros((3, 3))
        self._scratch = np.zeros(3)
        if warm_up:
            self.warm_up()

    def warm_up(self):
        """Compile (or load from the cache) and run every kernel once."""
        legs = self.robot.limits.leg_length.mean(axis=1)
        r2 = self.forward(legs)
        self.leg_space_terms(r2, np.zeros(3))
        q = np.concatenate([legs, [math.pi, 2.0]])
        self.tool_state(q, np.zeros(5), r2)
        forward_tool_kernel(self.params, q, np.zeros(5), r2.copy(), np.zeros(3), 1e-3,
                            1e-12, 30, 1e-7, True, np.zeros((3, 3)), np.zeros((3, 3)),
                            np.zeros(GEOMETRY_SIZE), np.zeros(3), np.zeros(3),
                            np.zeros((3, 3)), np.zeros(3), np.zeros(3), np.zeros(3))
        dynamics_kernel(self.params, r2, np.zeros(3), np.eye(3), np.zeros(3),
                        np.zeros((3, 3)), np.zeros((3, 3)), np.zeros(3),
                        np.zeros(WORK_SIZE))

    def forward(self, legs, r2_guess=None, tol=1e-12, max_iterations=30, step_tol=1e-7,
                out=None, jacobian_out=None):
        legs = np.asarray(legs, float)
        guess = self.home_r2 if r2_guess is None else np.asarray(r2_guess, float)
        r2 = np.empty(3) if out is None else out
        J = self._J if jacobian_out is None else jacobian_out
        iterations, residual = forward_kinematics(
            self.params, legs, float(guess[0]), float(guess[1]), float(guess[2]), float(tol),
            int(max_iterations), float(step_tol), r2, J, self._g)
        if iterations < 0:
            raise ForwardKinematicsError(-iterations, residual, legs)
        return r2

    def jacobian(self, r2, out=None):
        r2 = np.asarray(r2, float)
        geometry(self.params, float(r2[0]), float(r2[1]), float(r2[2]), self._g)
        J = np.empty((3, 3)) if out is None else out
        J[:] = self._g[G_J:G_J + 9].reshape(3, 3)
        return J

    def leg_space_terms(self, r2, r2dot, out=None):
        """(M_q, C_q, G_q) of eq. (25) at one sample; `out` = three arrays to fill."""
        if out is None:
            out = (np.empty((3, 3)), np.empty((3, 3)), np.empty(3))
        Mq, Cq, Gq = out
        ok = leg_space_kernel(self.params, np.asarray(r2, float), np.asarray(r2dot, float),
                              Mq, Cq, Gq, self._J, self._Jinv, self._w)
        if not ok:
            raise np.linalg.LinAlgError('singular Jacobian at r2 = %s' % (r2,))
        return Mq, Cq, Gq

    def tool_state(self, q, qdot, r2, out=None) -> ToolState:
        """The tool state at the axis positions q (5,) and rates qdot (5,), with r2 the
        platform position that q[:3] gives (ParallelModule.forward)."""
        r2 = np.asarray(r2, float)
        q = np.asarray(q, float)
        qdot = np.asarray(qdot, float)
        if out is None:
            out = ToolState(np.empty(3), np.empty(3), np.empty((3, 3)), np.empty(3),
                            np.empty(3), np.empty(3))
        geometry(self.params, float(r2[0]), float(r2[1]), float(r2[2]), self._g)
        tool_kernel(self.params, q, qdot, r2, self._g, out.position, out.normal,
                    out.rotation, out.velocity, out.normal_rate, out.angular_velocity)
        return out
