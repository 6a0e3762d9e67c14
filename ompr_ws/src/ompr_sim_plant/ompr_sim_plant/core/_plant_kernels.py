"""The compiled step of ServoPlant (plant.py; plant_fast.py drives it): the command into
the drives, the load-force map of the coupled leg dynamics, the state at the period end,
and the whole period fused into one call (`period_kernel`). Each kernel's docstring names
the numpy method of ServoPlant it must equal (tests/unit/test_fast_paths_plant.py and
test_fast_paths_fused.py hold them together).

The plant's work arrays the kernels share live in one arena (arena.py), layout `PLANT`
(`PLANT_ARRAYS` gives the shapes); a kernel takes it as `plant` and `plant_header`,
the servo bank's arenas as in _servo_kernels.py.

Kernels that call kernels of other modules (the arena access and the bank period of
_servo_kernels, inv3_kernel, dynamics_kernel and forward_tool_kernel of
ompr_kinematics.core.fast) are made by a factory closing over `_STAMP`, the hash of those
modules' sources: numba hashes a kernel's closure values into its cache key, so an edit
there compiles them again (numba's cache itself only checks the time stamp of this file;
jit.py).
"""

import math
from collections import namedtuple

from ompr_kinematics.core import fast as _fast
from ompr_kinematics.core.fast import dynamics_kernel, forward_tool_kernel, inv3_kernel
from ompr_kinematics.core.jit import kernel, source_stamp

from . import _servo_kernels
from . import plant_io
from ._servo_kernels import INTS, WORK, arena_matrix, arena_vector, bank_period
from .plant_io import N_AXES

__all__ = ['PLANT', 'PLANT_NAMES', 'PLANT_ARRAYS', 'command_kernel', 'load_map_kernel',
           'output_kernel', 'measure_kernel', 'period_kernel', 'PREVIOUS_SIZE', 'P_OK', 'P_FORWARD', 'P_JACOBIAN', 'P_COMMAND',
           'P_LOAD_MAP', 'P_FOLD']

_STAMP = source_stamp(_fast, _servo_kernels, plant_io)

# The plant's work arrays (ServoPlant binds them as attributes, see plant.py), then the
# constants of the current bank (set by ServoPlant._build_bank).
PLANT_ARRAYS = (('r2', (3,)), ('r2dot', (3,)), ('J', (3, 3)), ('Jinv', (3, 3)),
                ('Mraw', (3, 3)), ('Craw', (3, 3)), ('Graw', (3,)), ('Mq', (3, 3)),
                ('Cq', (3, 3)), ('Gq', (3,)), ('Mtot', (3, 3)), ('Minv', (3, 3)),
                ('dM', (3, 3)), ('A', (3, 3)), ('IA', (3, 3)), ('hconst', (3,)),
                ('dist', (N_AXES,)), ('fc', (N_AXES,)), ('vdot', (N_AXES,)), ('Rd', (3,)),
                ('Dd', (3,)), ('b', (N_AXES,)), ('kf', (N_AXES,)), ('coulomb', (N_AXES,)),
                ('fv', (N_AXES,)), ('refl_damping', (N_AXES,)), ('refl_inertia', (N_AXES,)),
                ('axis_mass', (N_AXES,)), ('cmd', (4, N_AXES)), ('par', (_fast.PAR_SIZE,)),
                ('geometry', (_fast.GEOMETRY_SIZE,)), ('dynamics_work', (_fast.WORK_SIZE,)),
                ('wdot', (3,)), ('compliance', (N_AXES,)), ('calibration', (N_AXES,)),
                ('quantum', (N_AXES,)), ('previous', (N_AXES + 12,)))
PREVIOUS_SIZE = N_AXES + 12     # measured positions, tool position, tool rotation (row major)
PLANT_NAMES = tuple(name for name, _ in PLANT_ARRAYS)
PLANT = namedtuple('PlantArrays', PLANT_NAMES)(*range(len(PLANT_NAMES)))


# Return codes of period_kernel: what stopped it, in the order of the period's work.
P_OK = 0
P_FORWARD = 1       # forward kinematics did not converge (after the bank period)
P_JACOBIAN = 2      # J singular at the new r2 (after the bank period)
P_COMMAND = 3       # a command value is not finite (nothing changed)
P_LOAD_MAP = 4      # M_q + R singular (before the bank period)
P_FOLD = 5          # I - P G1 singular in the bank's fold (nothing stepped)


@kernel
def command_kernel(position, compensation, v_ff, torque_ff, cmd, hold, kf, q, r, bank_v_ff,
                   bank_i_ff, sat, sat_before):
    """The command into the drives' inputs (ServoPlant.step): r = position + compensation,
    v_ff, i_ff = torque_ff / (eta n K_T); while holding r = q and no feedforward. Returns
    False, changing nothing, when a value is not finite. Also notes the saturation counts."""
    n = q.shape[0]
    if not hold:
        for a in range(n):
            cmd[0, a] = position[a]
            cmd[1, a] = compensation[a]
            cmd[2, a] = v_ff[a]
            cmd[3, a] = torque_ff[a]
        for i in range(4):
            for a in range(n):
                if not math.isfinite(cmd[i, a]):
                    return False
        for a in range(n):
            r[a] = cmd[0, a] + cmd[1, a]
            bank_v_ff[a] = cmd[2, a]
            bank_i_ff[a] = cmd[3, a] / kf[a]
    else:
        for a in range(n):
            r[a] = q[a]
            bank_v_ff[a] = 0.0
            bank_i_ff[a] = 0.0
    for a in range(n):
        sat_before[a] = sat[a]
    return True


def _make_load_map(stamp):
    @kernel
    def load_map(plant, plant_header, scale, full, legs_v, Pcc, p0, Q):
        """ServoPlant._dynamics after M_q, C_q, G_q (unscaled, in Mraw, Craw, Graw): the
        mass scale, then the coupled load-force map F_ext = P x + p0 + Q f straight into
        the bank's arrays. full False (a period that reuses the dynamics): only
        r2dot = J^-1 Ldot, hconst and p0. Returns False when M_q + R is singular."""
        if len(stamp) == 0:                  # never: uses the cell (the cache key)
            return False
        Mq = arena_matrix(plant, plant_header, PLANT.Mq)
        Cq = arena_matrix(plant, plant_header, PLANT.Cq)
        Gq = arena_vector(plant, plant_header, PLANT.Gq)
        hconst = arena_vector(plant, plant_header, PLANT.hconst)
        dist = arena_vector(plant, plant_header, PLANT.dist)
        IA = arena_matrix(plant, plant_header, PLANT.IA)
        if full:
            Mraw = arena_matrix(plant, plant_header, PLANT.Mraw)
            Craw = arena_matrix(plant, plant_header, PLANT.Craw)
            Graw = arena_vector(plant, plant_header, PLANT.Graw)
            Mtot = arena_matrix(plant, plant_header, PLANT.Mtot)
            Minv = arena_matrix(plant, plant_header, PLANT.Minv)
            dM = arena_matrix(plant, plant_header, PLANT.dM)
            A = arena_matrix(plant, plant_header, PLANT.A)
            Rd = arena_vector(plant, plant_header, PLANT.Rd)
            Dd = arena_vector(plant, plant_header, PLANT.Dd)
            b = arena_vector(plant, plant_header, PLANT.b)
            kf = arena_vector(plant, plant_header, PLANT.kf)
            for i in range(3):
                for j in range(3):
                    Mq[i, j] = Mraw[i, j] * scale
                    Cq[i, j] = Craw[i, j] * scale
                    Mtot[i, j] = Mq[i, j] + (Rd[i] if i == j else 0.0)
                    dM[i, j] = Mq[i, j] - (Dd[i] if i == j else 0.0)
                Gq[i] = Graw[i] * scale
            if not inv3_kernel(Mtot, Minv):
                return False
            for i in range(3):
                for j in range(3):
                    A[i, j] = dM[i, 0] * Minv[0, j] + dM[i, 1] * Minv[1, j] + \
                        dM[i, 2] * Minv[2, j]
            for i in range(3):
                for j in range(3):
                    IA[i, j] = (1.0 if i == j else 0.0) - A[i, j]
            # F_ext(legs) = (I - A) C v - A b v + A kf i + (I - A) hconst + (I - A) fc
            for i in range(3):
                for j in range(3):
                    Pcc[i, j] = (IA[i, 0] * Cq[0, j] + IA[i, 1] * Cq[1, j]
                                 + IA[i, 2] * Cq[2, j]) - A[i, j] * b[j]
                    Pcc[i, 3 + j] = A[i, j] * kf[j]
                    Q[i, j] = IA[i, j]
        else:
            Jinv = arena_matrix(plant, plant_header, PLANT.Jinv)
            r2dot = arena_vector(plant, plant_header, PLANT.r2dot)
            for i in range(3):
                r2dot[i] = Jinv[i, 0] * legs_v[0] + Jinv[i, 1] * legs_v[1] + \
                    Jinv[i, 2] * legs_v[2]
        for i in range(3):
            hconst[i] = Gq[i] + dist[i]
        for i in range(3):
            p0[i] = IA[i, 0] * hconst[0] + IA[i, 1] * hconst[1] + IA[i, 2] * hconst[2]
        for a in range(3, p0.shape[0]):
            p0[a] = dist[a]
        return True

    return load_map


load_map_kernel = _make_load_map(_STAMP)


def _make_output(stamp):
    @kernel
    def output(plant, plant_header, xq, xv, xi, sat, sat_before, position, velocity,
               true_position, true_velocity, effort, current, saturated, platform_position,
               platform_velocity, load_position):
        """ServoPlant._output without the measurement and the tool pose: the state at the
        end of the period from the bank's positions, velocities and currents, and the axes
        after the transmission's deflection (P17)."""
        if len(stamp) == 0:                  # never: uses the cell (the cache key)
            return
        n = xq.shape[0]
        coulomb = arena_vector(plant, plant_header, PLANT.coulomb)
        fv = arena_vector(plant, plant_header, PLANT.fv)
        fc = arena_vector(plant, plant_header, PLANT.fc)
        kf = arena_vector(plant, plant_header, PLANT.kf)
        b = arena_vector(plant, plant_header, PLANT.b)
        vdot = arena_vector(plant, plant_header, PLANT.vdot)
        Cq = arena_matrix(plant, plant_header, PLANT.Cq)
        hconst = arena_vector(plant, plant_header, PLANT.hconst)
        Minv = arena_matrix(plant, plant_header, PLANT.Minv)
        dist = arena_vector(plant, plant_header, PLANT.dist)
        mass = arena_vector(plant, plant_header, PLANT.axis_mass)
        rdamp = arena_vector(plant, plant_header, PLANT.refl_damping)
        rinert = arena_vector(plant, plant_header, PLANT.refl_inertia)
        for a in range(n):
            q, v, cur = xq[a], xv[a], xi[a]
            fc[a] = math.tanh(v / fv[a]) * coulomb[a]
            vdot[a] = kf[a] * cur - b[a] * v
            true_position[a] = q
            true_velocity[a] = v
            current[a] = cur
            position[a] = q
            velocity[a] = v
            saturated[a] = sat[a] > sat_before[a]
        # effort now: axis accelerations from the coupled dynamics (terms of this period)
        v0, v1, v2 = xv[0], xv[1], xv[2]
        y0 = vdot[0] - ((Cq[0, 0] * v0 + Cq[0, 1] * v1 + Cq[0, 2] * v2) + hconst[0] + fc[0])
        y1 = vdot[1] - ((Cq[1, 0] * v0 + Cq[1, 1] * v1 + Cq[1, 2] * v2) + hconst[1] + fc[1])
        y2 = vdot[2] - ((Cq[2, 0] * v0 + Cq[2, 1] * v1 + Cq[2, 2] * v2) + hconst[2] + fc[2])
        for i in range(3):
            vdot[i] = Minv[i, 0] * y0 + Minv[i, 1] * y1 + Minv[i, 2] * y2
        for a in range(3, n):
            vdot[a] = (vdot[a] - (fc[a] + dist[a])) / mass[a]
        compliance = arena_vector(plant, plant_header, PLANT.compliance)
        calibration = arena_vector(plant, plant_header, PLANT.calibration)
        for a in range(n):
            effort[a] = (kf[a] * xi[a] - rdamp[a] * xv[a]) - rinert[a] * vdot[a]
            load_position[a] = xq[a] - compliance[a] * (effort[a] - calibration[a])
        r2 = arena_vector(plant, plant_header, PLANT.r2)
        Jinv = arena_matrix(plant, plant_header, PLANT.Jinv)
        for i in range(3):
            platform_position[i] = r2[i]
            platform_velocity[i] = Jinv[i, 0] * v0 + Jinv[i, 1] * v1 + Jinv[i, 2] * v2

    return output


output_kernel = _make_output(_STAMP)


@kernel
def _row_dot(rotation, i, flat, start):
    """rotation[i] . flat[start:start + 3]."""
    return rotation[i, 0] * flat[start] + rotation[i, 1] * flat[start + 1] + \
        rotation[i, 2] * flat[start + 2]


@kernel
def measure_kernel(previous, quantum, dt, start, with_tool, true_position, true_velocity,
                   position, velocity, tool_position, tool_rotation, tool_velocity,
                   tool_angular_velocity):
    """ServoPlant._period_means: what the encoders and the tool's pose give over the period
    that ends now (P19). Position: the drive's position, rounded to the encoder count
    (quantum 0: exact); velocity: (position - previous position) / dt; tool velocity:
    (S - S_previous) / dt; tool angular velocity: the rotation vector of R R_previous^T
    over dt (world frame; exact for a constant rate). `start` (a reset): no previous
    sample, the velocities stay the instantaneous ones. `previous` (PREVIOUS_SIZE) keeps
    this sample for the next period."""
    n = position.shape[0]
    for a in range(n):
        p = true_position[a]
        if quantum[a] > 0.0:
            p = math.floor(p / quantum[a] + 0.5) * quantum[a]
        if start:
            velocity[a] = true_velocity[a]
        else:
            velocity[a] = (p - previous[a]) / dt
        position[a] = p
        previous[a] = p
    if not with_tool:
        return
    if not start:
        for i in range(3):
            tool_velocity[i] = (tool_position[i] - previous[n + i]) / dt
        base = n + 3                  # R_previous, row major: R_previous[j, k] at base + 3 j + k
        # D = R R_previous^T: D[i, j] = row i of R . row j of R_previous
        wx = 0.5 * (_row_dot(tool_rotation, 2, previous, base + 3)
                    - _row_dot(tool_rotation, 1, previous, base + 6))
        wy = 0.5 * (_row_dot(tool_rotation, 0, previous, base + 6)
                    - _row_dot(tool_rotation, 2, previous, base))
        wz = 0.5 * (_row_dot(tool_rotation, 1, previous, base)
                    - _row_dot(tool_rotation, 0, previous, base + 3))
        sine = math.sqrt(wx * wx + wy * wy + wz * wz)
        cosine = 0.5 * (_row_dot(tool_rotation, 0, previous, base)
                        + _row_dot(tool_rotation, 1, previous, base + 3)
                        + _row_dot(tool_rotation, 2, previous, base + 6) - 1.0)
        factor = math.atan2(sine, cosine) / sine if sine > 1e-300 else 1.0
        tool_angular_velocity[0] = wx * factor / dt
        tool_angular_velocity[1] = wy * factor / dt
        tool_angular_velocity[2] = wz * factor / dt
    for i in range(3):
        previous[n + i] = tool_position[i]
        for j in range(3):
            previous[n + 3 + 3 * i + j] = tool_rotation[i, j]


def _make_period(stamp):
    @kernel
    def period(plant, plant_header, consts, consts_header, work, work_header, ints,
               ints_header, position, compensation, v_ff, torque_ff, sat_before, hold, full,
               steps, scale, dt, with_tool, any_mode, s_position, s_velocity,
               s_true_position, s_true_velocity, s_effort, s_current, s_saturated,
               s_platform_position, s_platform_velocity, s_tool_position, s_tool_axis,
               s_tool_rotation, s_tool_velocity, s_tool_angular_velocity, s_load_position):
        """ServoPlant._step_fast for dynamics_update 'period' and a rigid transmission in
        one call: command_kernel, the dynamics (full) or the reuse of the last ones,
        load_map_kernel, bank_period, forward_tool_kernel, output_kernel and
        measure_kernel on the same arrays in the same order.
        Returns (status P_*, any_mode, iterations, residual)."""
        if len(stamp) == 0:                  # never: uses the cell (the cache key)
            return P_COMMAND, any_mode, 0, 0.0
        n = N_AXES
        q = arena_vector(work, work_header, WORK.q)
        v = arena_vector(work, work_header, WORK.v)
        cur = arena_vector(work, work_header, WORK.i)
        sat = arena_vector(ints, ints_header, INTS.saturation_count)
        if position.shape[0] != n or compensation.shape[0] != n or v_ff.shape[0] != n or \
                torque_ff.shape[0] != n:
            return P_COMMAND, any_mode, 0, 0.0
        if not command_kernel(position, compensation, v_ff, torque_ff,
                              arena_matrix(plant, plant_header, PLANT.cmd), hold,
                              arena_vector(plant, plant_header, PLANT.kf), q,
                              arena_vector(work, work_header, WORK.r),
                              arena_vector(work, work_header, WORK.v_ff),
                              arena_vector(work, work_header, WORK.i_ff), sat, sat_before):
            return P_COMMAND, any_mode, 0, 0.0
        par = arena_vector(plant, plant_header, PLANT.par)
        r2 = arena_vector(plant, plant_header, PLANT.r2)
        r2dot = arena_vector(plant, plant_header, PLANT.r2dot)
        Jinv = arena_matrix(plant, plant_header, PLANT.Jinv)
        if full:
            dynamics_kernel(par, r2, v, Jinv, r2dot,
                            arena_matrix(plant, plant_header, PLANT.Mraw),
                            arena_matrix(plant, plant_header, PLANT.Craw),
                            arena_vector(plant, plant_header, PLANT.Graw),
                            arena_vector(plant, plant_header, PLANT.dynamics_work))
        if not load_map_kernel(plant, plant_header, scale, full, v,
                               arena_matrix(work, work_header, WORK.Pcc),
                               arena_vector(work, work_header, WORK.p0),
                               arena_matrix(work, work_header, WORK.Q)):
            return P_LOAD_MAP, any_mode, 0, 0.0
        ok, any_mode = bank_period(consts, consts_header, work, work_header, ints,
                                   ints_header, 1 if hold else 0, 1 if full else 2, steps,
                                   any_mode)
        if not ok:
            return P_FOLD, any_mode, 0, 0.0
        status, iterations, residual = forward_tool_kernel(
            par, q, v, r2, r2dot, dt, 1e-12, 30, 1e-7, with_tool,
            arena_matrix(plant, plant_header, PLANT.J), Jinv,
            arena_vector(plant, plant_header, PLANT.geometry), s_tool_position, s_tool_axis,
            s_tool_rotation, s_tool_velocity, arena_vector(plant, plant_header, PLANT.wdot),
            s_tool_angular_velocity)
        if status != 0:
            return P_FORWARD if status == 1 else P_JACOBIAN, any_mode, iterations, residual
        output_kernel(plant, plant_header, q, v, cur, sat, sat_before, s_position, s_velocity,
                      s_true_position, s_true_velocity, s_effort, s_current, s_saturated,
                      s_platform_position, s_platform_velocity, s_load_position)
        measure_kernel(arena_vector(plant, plant_header, PLANT.previous),
                       arena_vector(plant, plant_header, PLANT.quantum), dt, False, with_tool,
                       s_true_position, s_true_velocity, s_position, s_velocity,
                       s_tool_position, s_tool_rotation, s_tool_velocity,
                       s_tool_angular_velocity)
        return P_OK, any_mode, iterations, residual

    return period


period_kernel = _make_period(_STAMP)
