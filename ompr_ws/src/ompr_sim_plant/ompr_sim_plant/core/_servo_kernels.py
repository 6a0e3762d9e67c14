"""The compiled steps of ServoBank (servo_bank.py): one control period of the coupled
stepping in one kernel call (`bank_period`), with the same algebra as the bank's numpy
methods, each kernel's docstring naming the method it must equal (tests/unit/
test_fast_paths_plant.py holds them together, ~1e-16 relative: sums in another order).

The kernels do not fold the step into one matrix as ServoBank.prepare_coupled does: with
K = I + G1S P~ (P~ y = P y[cols], rank 3) they apply
    z = K (A x1 + G0 Q f) + c,   x1 = x + Kf1 (f - f_prev),   y = Cs x1 + c_y,
A = Phi + G01c P~, Kf1 = K G1 Q, which is the same algebra at about the same cost per
inner step, while the per-period preparation shrinks to the 3 x 3 solve, Kf1 and c. Large
products run column by column (constants stored transposed) so that every inner loop is
over contiguous independent outputs: vectorised by the compiler while each output keeps its
own sequential sum (no reassociation, no fast-math: deterministic).

The bank's arrays live in three arenas (arena.py): the constants (`CONSTS`: step matrices
of both brake states, limits), the work arrays (`WORK`: state, inputs, folded step) and the
integers (`INTS`: modes, saturation counts, coupled axes). A kernel takes an arena as its
`data` and `header` and finds an array by its index in these layouts; `work_arrays`,
`int_arrays` and `CONST_NAMES` give the shapes ServoBank allocates. The state and input
blocks (e.g. the velocities v) are aliases into the state and input vectors, so that the
layout of servo_model reaches the kernels as data, never as a compile-time constant.

Kernels that call kernels of other modules (inv3_kernel of ompr_kinematics.core.fast) are
made by a factory closing over `_STAMP`, the hash of those modules' sources: numba hashes a
kernel's closure values into its cache key, so an edit there compiles them again (numba's
cache itself only checks the time stamp of this file; jit.py).
"""

import math
from collections import namedtuple

from ompr_kinematics.core import fast as _fast
from ompr_kinematics.core.fast import inv3_kernel
from ompr_kinematics.core.jit import kernel, source_stamp
from ompr_kinematics.core.servo_model import INPUT, N_INPUTS, N_STATES, STATE

__all__ = ['MODE_LINEAR', 'MODE_CURRENT_LIMIT', 'MODE_VOLTAGE_LIMIT', 'MODE_BOTH_LIMITS',
           'N_MODES', 'WORK', 'INTS', 'CONSTS', 'WORK_NAMES', 'INT_NAMES', 'CONST_NAMES',
           'PER_BRAKE', 'work_arrays', 'int_arrays', 'arena_vector', 'arena_matrix', 'bank_period']

_STAMP = source_stamp(_fast)

# The saturation mode of an axis over an inner step (bit flags): which loop output is at
# its limit; it indexes the axis's exact step matrices (axis_rows).
MODE_LINEAR = 0          # neither limit active
MODE_CURRENT_LIMIT = 1   # i_c = i_sat, z_v frozen
MODE_VOLTAGE_LIMIT = 2   # u_pwm = u_sat, z_i frozen
MODE_BOTH_LIMITS = 3     # both
N_MODES = 4

# -- layouts ----------------------------------------------------------------------------
# The state vector xa = [x | f | f_prev | 1] (f the Coulomb friction at x, f_prev the one
# the last coupled step held, 1 the carrier of the step's constant part) and the work
# buffer buf = [x | u]; then the folded step (ServoBank.prepare_coupled) and scratch.
_WORK_STORAGE = ('xa', 'buf', 'next', 'y', 'Mz', 'z', 'p0', 'Q', 'Ftmp', 'Kf1', 'G1S',
                 'Pcc', 'Sm', 'S', 'Xb', 'MK', 'coulomb', 'inv_vs', 'Kf1T', 'G1ST', 'tmp',
                 'cz')
# aliases: blocks of xa (x, f, f_prev and the state blocks q, v, i) and of buf's inputs u
_WORK_ALIASES = ('x', 'f', 'f_prev', 'q', 'v', 'i', 'u', 'F_ext', 'r', 'v_ff', 'i_ff',
                 'i_sat', 'u_sat')
WORK_NAMES = _WORK_STORAGE + _WORK_ALIASES
WORK = namedtuple('WorkArrays', WORK_NAMES)(*range(len(WORK_NAMES)))
INT_NAMES = ('modes', 'saturation_count', 'coupled', 'coupled_cols')
INTS = namedtuple('IntArrays', INT_NAMES)(*range(len(INT_NAMES)))
# constants: one per brake state at index 2 j + brake (CONSTS.AT + brake), then the others
PER_BRAKE = ('AT', 'G0T', 'G1T', 'G1cT', 'G1cr', 'G01cT', 'full', 'fullT_u', 'out',
             'axis_rows')
_SINGLE = ('ucsat', 'limits', 'inv_limits', 'current_limit', 'pwm_limit')
CONST_NAMES = tuple('%s%d' % (name, b) for name in PER_BRAKE for b in (0, 1)) + _SINGLE
CONSTS = namedtuple('ConstArrays', PER_BRAKE + _SINGLE)(
    *range(0, 2 * len(PER_BRAKE), 2), *range(2 * len(PER_BRAKE), len(CONST_NAMES)))


def work_arrays(n, nc, ncols):
    """The work arena's (name, shape[, parent, start]) in WORK_NAMES order: n axes, nc of
    them coupled through ncols state columns."""
    ns = N_STATES * n
    size = (N_STATES + N_INPUTS) * n
    storage = [('xa', (ns + 2 * n + 1,)), ('buf', (size,)), ('next', (ns,)), ('y', (2 * n,)),
               ('Mz', (ns + 2 * n, ns + 2 * n + 1)), ('z', (ns + 2 * n,)), ('p0', (n,)),
               ('Q', (n, n)), ('Ftmp', (n,)), ('Kf1', (ns, n)), ('G1S', (ns, nc)),
               ('Pcc', (nc, ncols)), ('Sm', (nc, nc)), ('S', (nc, nc)),
               ('Xb', (ns, ns + 2 * n)), ('MK', (ns + 2 * n, n)), ('coulomb', (n,)),
               ('inv_vs', (n,)), ('Kf1T', (n, ns)), ('G1ST', (nc, ns)),
               ('tmp', (ns + nc + n,)), ('cz', (ns + 2 * n,))]
    aliases = [('x', (ns,), 'xa', 0), ('f', (n,), 'xa', ns), ('f_prev', (n,), 'xa', ns + n)]
    aliases += [(name, (n,), 'xa', getattr(STATE, name) * n) for name in ('q', 'v', 'i')]
    aliases += [('u', (size - ns,), 'buf', ns)]
    aliases += [(name, (n,), 'buf', ns + getattr(INPUT, name) * n)
                for name in ('F_ext', 'r', 'v_ff', 'i_ff', 'i_sat', 'u_sat')]
    return storage + aliases


def int_arrays(n, nc, ncols):
    """The integer arena's (name, shape) in INT_NAMES order."""
    return [('modes', (n,)), ('saturation_count', (n,)), ('coupled', (nc,)),
            ('coupled_cols', (ncols,))]


# -- arena access and small products -------------------------------------------------------
@kernel
def arena_vector(data, header, index):
    """Array `index` of an arena as a 1-D view."""
    offset = header[index, 0]
    return data[offset:offset + header[index, 1] * header[index, 2]]


@kernel
def arena_matrix(data, header, index):
    """Array `index` of an arena as a (rows, cols) view."""
    offset = header[index, 0]
    rows, cols = header[index, 1], header[index, 2]
    return data[offset:offset + rows * cols].reshape((rows, cols))


@kernel
def _matvec(matrix, vector, out):
    """out = matrix @ vector with a row-major matrix (the rare saturated steps)."""
    for r in range(matrix.shape[0]):
        acc = 0.0
        for c in range(matrix.shape[1]):
            acc += matrix[r, c] * vector[c]
        out[r] = acc


@kernel
def _matvec_t(transposed, vector, out, count):
    """out = sum over c < count of transposed[c, :] vector[c]: A x with A stored
    transposed, summed column after column (vectorised over the outputs)."""
    m = out.shape[0]
    for r in range(m):
        out[r] = 0.0
    for c in range(count):
        xc = vector[c]
        row = transposed[c]
        for r in range(m):
            out[r] += row[r] * xc


# -- the kernels, in the order of a period ----------------------------------------------
@kernel
def _friction_into(work, work_header):
    """f = F_c tanh(v / v_s) (ServoBank.friction into f)."""
    f = arena_vector(work, work_header, WORK.f)
    v = arena_vector(work, work_header, WORK.v)
    coulomb = arena_vector(work, work_header, WORK.coulomb)
    inv_vs = arena_vector(work, work_header, WORK.inv_vs)
    for a in range(f.shape[0]):
        f[a] = math.tanh(v[a] * inv_vs[a]) * coulomb[a]


@kernel
def _settle(work, work_header):
    """x += Kf1 (f - f_prev) (ServoBank._settle; the caller keeps the pending flag)."""
    x = arena_vector(work, work_header, WORK.x)
    f = arena_vector(work, work_header, WORK.f)
    f_prev = arena_vector(work, work_header, WORK.f_prev)
    df = arena_vector(work, work_header, WORK.Ftmp)
    n = f.shape[0]
    for a in range(n):
        df[a] = f[a] - f_prev[a]
    tmp = arena_vector(work, work_header, WORK.tmp)[:x.shape[0]]
    _matvec_t(arena_matrix(work, work_header, WORK.Kf1T), df, tmp, n)
    for r in range(x.shape[0]):
        x[r] += tmp[r]


@kernel
def _low_rank(work, work_header, ints, ints_header, vec, ns):
    """vec[:ns] += G1S (P vec[cols]): the rank-3 part of K = I + G1S P~."""
    Pcc = arena_matrix(work, work_header, WORK.Pcc)
    cols = arena_vector(ints, ints_header, INTS.coupled_cols)
    G1ST = arena_matrix(work, work_header, WORK.G1ST)
    t0 = 0.0
    t1 = 0.0
    t2 = 0.0
    for j in range(cols.shape[0]):
        vj = vec[cols[j]]
        t0 += Pcc[0, j] * vj
        t1 += Pcc[1, j] * vj
        t2 += Pcc[2, j] * vj
    g0, g1, g2 = G1ST[0], G1ST[1], G1ST[2]
    for r in range(ns):
        vec[r] += g0[r] * t0 + g1[r] * t1 + g2[r] * t2


@kernel
def _prepare_inputs(consts, consts_header, work, work_header, ints, ints_header, brake):
    """ServoBank.prepare_inputs with p0 already in place: the constant part c of the step,
    c = K Gamma u for the states, the scaled loop outputs' constant part for the checks."""
    ns = arena_vector(work, work_header, WORK.x).shape[0]
    p0 = arena_vector(work, work_header, WORK.p0)
    F_ext = arena_vector(work, work_header, WORK.F_ext)
    for a in range(p0.shape[0]):
        F_ext[a] = p0[a]
    u = arena_vector(work, work_header, WORK.u)
    cz = arena_vector(work, work_header, WORK.cz)
    _matvec_t(arena_matrix(consts, consts_header, CONSTS.fullT_u + brake), u, cz[:ns],
              u.shape[0])                                               # Gamma u
    _low_rank(work, work_header, ints, ints_header, cz, ns)
    out = arena_matrix(consts, consts_header, CONSTS.out + brake)
    inv_limits = arena_vector(consts, consts_header, CONSTS.inv_limits)
    for r in range(out.shape[0]):
        acc = 0.0
        for c in range(u.shape[0]):
            acc += out[r, ns + c] * u[c]
        cz[ns + r] = acc * inv_limits[r]


def _make_fold(stamp):
    @kernel
    def fold(consts, consts_header, work, work_header, ints, ints_header, brake):
        """ServoBank.prepare_coupled for the kernels (P, p0, Q already in Pcc, p0, Q; three
        coupled axes): G1S = G1_c (I - P G1_c[cols])^-1 (Woodbury), Kf1 = K G1 Q and the
        constant part. False when I - P G1_c[cols] is singular."""
        if len(stamp) == 0:                  # never: uses the cell (the cache key)
            return False
        ns = arena_vector(work, work_header, WORK.x).shape[0]
        Pcc = arena_matrix(work, work_header, WORK.Pcc)
        Q = arena_matrix(work, work_header, WORK.Q)
        n = Q.shape[0]
        nc, ncols = Pcc.shape[0], Pcc.shape[1]
        G1cr = arena_matrix(consts, consts_header, CONSTS.G1cr + brake)
        Sm = arena_matrix(work, work_header, WORK.Sm)
        for i in range(nc):
            for j in range(nc):
                acc = 0.0
                for k in range(ncols):
                    acc += Pcc[i, k] * G1cr[k, j]
                Sm[i, j] = (1.0 if i == j else 0.0) - acc
        S = arena_matrix(work, work_header, WORK.S)
        if not inv3_kernel(Sm, S):
            return False
        G1cT = arena_matrix(consts, consts_header, CONSTS.G1cT + brake)
        G1ST = arena_matrix(work, work_header, WORK.G1ST)
        G1S = arena_matrix(work, work_header, WORK.G1S)
        for j in range(nc):
            row = G1ST[j]
            for r in range(ns):
                row[r] = 0.0
            for k in range(nc):
                sk = S[k, j]
                src = G1cT[k]
                for r in range(ns):
                    row[r] += src[r] * sk
            for r in range(ns):
                G1S[r, j] = row[r]
        G1T = arena_matrix(consts, consts_header, CONSTS.G1T + brake)
        Kf1T = arena_matrix(work, work_header, WORK.Kf1T)
        Kf1 = arena_matrix(work, work_header, WORK.Kf1)
        for a in range(n):
            row = Kf1T[a]
            _matvec_t(G1T, Q[:, a], row, n)                         # (G1 Q)[:, a]
            _low_rank(work, work_header, ints, ints_header, row, ns)   # K (G1 Q)[:, a]
            for r in range(ns):
                Kf1[r, a] = row[r]
        _prepare_inputs(consts, consts_header, work, work_header, ints, ints_header, brake)
        return True

    return fold


_fold = _make_fold(_STAMP)


@kernel
def _step_limited(consts, consts_header, work, work_header, ints, ints_header, brake):
    """ServoBank._step_limited: buf[:ns] = x and the inputs set, y holds the outputs."""
    buf = arena_vector(work, work_header, WORK.buf)
    x = arena_vector(work, work_header, WORK.x)
    ns = x.shape[0]
    y = arena_vector(work, work_header, WORK.y)
    i_sat = arena_vector(work, work_header, WORK.i_sat)
    u_sat = arena_vector(work, work_header, WORK.u_sat)
    modes = arena_vector(ints, ints_header, INTS.modes)
    saturation_count = arena_vector(ints, ints_header, INTS.saturation_count)
    current_limit = arena_vector(consts, consts_header, CONSTS.current_limit)
    pwm_limit = arena_vector(consts, consts_header, CONSTS.pwm_limit)
    ucsat = arena_matrix(consts, consts_header, CONSTS.ucsat)
    n = modes.shape[0]
    size = buf.shape[0]
    for a in range(n):
        mode = MODE_LINEAR
        if abs(y[a]) > current_limit[a]:
            mode = MODE_CURRENT_LIMIT
            i_sat[a] = math.copysign(current_limit[a], y[a])
            u = 0.0
            for c in range(size):
                u += ucsat[a, c] * buf[c]
        else:
            u = y[n + a]
        if abs(u) > pwm_limit[a]:
            mode |= MODE_VOLTAGE_LIMIT
            u_sat[a] = math.copysign(pwm_limit[a], u)
        modes[a] = mode
    nxt = arena_vector(work, work_header, WORK.next)
    _matvec(arena_matrix(consts, consts_header, CONSTS.full + brake), buf, nxt)
    rows = arena_matrix(consts, consts_header, CONSTS.axis_rows + brake)
    n_states = ns // n
    for a in range(n):
        mode = modes[a]
        if mode:
            base = (a * N_MODES + mode) * n_states
            for s in range(n_states):
                acc = 0.0
                for c in range(size):
                    acc += rows[base + s, c] * buf[c]
                nxt[s * n + a] = acc
            saturation_count[a] += 1
    for r in range(ns):
        x[r] = nxt[r]



@kernel
def _coupled_step(xa, v, pending, any_mode, coulomb, inv_vs, df, Kf1T, w, AT, z, Pcc, cols,
                  Q, G1ST, cz, modes):
    """ServoBank.step_coupled, the linear case: returns (stepped, pending, any_mode);
    stepped False when a loop output is beyond its limit (then x holds the corrected state
    and the caller runs _limited_step). xa = [x | f | f_prev | 1], v its velocity block;
    df, w, z scratch."""
    n = v.shape[0]
    ns = xa.shape[0] - 2 * n - 1
    m = ns + 2 * n
    nc = Pcc.shape[0]
    for a in range(n):                                  # f = F_c tanh(v / v_s)
        xa[ns + a] = math.tanh(v[a] * inv_vs[a]) * coulomb[a]
    # w = [x1 | P x1[cols] | Q f], x1 = x + Kf1 (f - f_prev) (the pending Heun correction)
    x1 = w[:ns]
    if pending:
        for a in range(n):
            df[a] = xa[ns + a] - xa[ns + n + a]
        _matvec_t(Kf1T, df, x1, n)
        for r in range(ns):
            x1[r] += xa[r]
    else:
        for r in range(ns):
            x1[r] = xa[r]
    for i in range(nc):
        acc = 0.0
        for j in range(cols.shape[0]):
            acc += Pcc[i, j] * x1[cols[j]]
        w[ns + i] = acc
    for a in range(n):
        acc = 0.0
        for j in range(n):
            acc += Q[a, j] * xa[ns + j]
        w[ns + nc + a] = acc
    # z = K (A x1 + G0 Q f) + c and y = Cs x1 + c_y, A = Phi + G01c P~: AT = the rows
    # [Phi; Cs], [G01c; 0], [G0; 0] (transposed)
    _matvec_t(AT, w, z, w.shape[0])
    t0 = 0.0
    t1 = 0.0
    t2 = 0.0
    for j in range(cols.shape[0]):
        zj = z[cols[j]]
        t0 += Pcc[0, j] * zj
        t1 += Pcc[1, j] * zj
        t2 += Pcc[2, j] * zj
    g0, g1, g2 = G1ST[0], G1ST[1], G1ST[2]
    for r in range(ns):
        z[r] += (g0[r] * t0 + g1[r] * t1 + g2[r] * t2) + cz[r]
    fast = True
    for r in range(ns, m):
        z[r] += cz[r]
        if not abs(z[r]) <= 1.0:
            fast = False
    if fast:
        for r in range(ns):
            xa[r] = z[r]
        for a in range(n):
            xa[ns + n + a] = xa[ns + a]
        if any_mode:
            for a in range(n):
                modes[a] = MODE_LINEAR
        return True, True, False
    if pending:                                         # settle the correction
        for r in range(ns):
            xa[r] = x1[r]
    return False, False, True


@kernel
def _limited_step(consts, consts_header, work, work_header, ints, ints_header, brake):
    """The slow path of step_coupled (pending correction already settled): step with the
    load force F_ext = P x + p0 + Q f held, an axis at a limit on its saturated mode's
    exact matrices."""
    _friction_into(work, work_header)
    xa = arena_vector(work, work_header, WORK.xa)
    buf = arena_vector(work, work_header, WORK.buf)
    f = arena_vector(work, work_header, WORK.f)
    F_ext = arena_vector(work, work_header, WORK.F_ext)
    p0 = arena_vector(work, work_header, WORK.p0)
    Q = arena_matrix(work, work_header, WORK.Q)
    Pcc = arena_matrix(work, work_header, WORK.Pcc)
    cols = arena_vector(ints, ints_header, INTS.coupled_cols)
    coupled = arena_vector(ints, ints_header, INTS.coupled)
    F = arena_vector(work, work_header, WORK.Ftmp)
    n = p0.shape[0]
    ns = arena_vector(work, work_header, WORK.x).shape[0]
    for a in range(n):
        F[a] = p0[a]
    for i in range(coupled.shape[0]):
        acc = 0.0
        for j in range(cols.shape[0]):
            acc += Pcc[i, j] * xa[cols[j]]
        F[coupled[i]] += acc
    for a in range(n):
        acc = 0.0
        for j in range(n):
            acc += Q[a, j] * f[j]
        F_ext[a] = F[a] + acc
    for r in range(ns):
        buf[r] = xa[r]
    _matvec(arena_matrix(consts, consts_header, CONSTS.out + brake), buf,
            arena_vector(work, work_header, WORK.y))
    _step_limited(consts, consts_header, work, work_header, ints, ints_header, brake)


def _make_bank_period(stamp):
    @kernel
    def bank_period(consts, consts_header, work, work_header, ints, ints_header, brake,
                    fold, steps, any_mode):
        """One control period of the coupled stepping (ServoBank.run_period): fold 1 =
        prepare_coupled, 2 = prepare_inputs, 0 = neither; then `steps` step_coupled and
        finish_coupled. Returns (ok, any_mode); ok False when I - P G1 is singular
        (nothing stepped)."""
        if len(stamp) == 0:                  # never: uses the cell (the cache key)
            return False, any_mode
        if fold == 1:
            if not _fold(consts, consts_header, work, work_header, ints, ints_header, brake):
                return False, any_mode
        elif fold == 2:
            _prepare_inputs(consts, consts_header, work, work_header, ints, ints_header,
                            brake)
        xa = arena_vector(work, work_header, WORK.xa)
        v = arena_vector(work, work_header, WORK.v)
        f = arena_vector(work, work_header, WORK.f)
        f_prev = arena_vector(work, work_header, WORK.f_prev)
        coulomb = arena_vector(work, work_header, WORK.coulomb)
        inv_vs = arena_vector(work, work_header, WORK.inv_vs)
        df = arena_vector(work, work_header, WORK.Ftmp)
        Kf1T = arena_matrix(work, work_header, WORK.Kf1T)
        w = arena_vector(work, work_header, WORK.tmp)
        AT = arena_matrix(consts, consts_header, CONSTS.AT + brake)
        z = arena_vector(work, work_header, WORK.z)
        Pcc = arena_matrix(work, work_header, WORK.Pcc)
        cols = arena_vector(ints, ints_header, INTS.coupled_cols)
        Q = arena_matrix(work, work_header, WORK.Q)
        G1ST = arena_matrix(work, work_header, WORK.G1ST)
        cz = arena_vector(work, work_header, WORK.cz)
        modes = arena_vector(ints, ints_header, INTS.modes)
        pending = False
        for _ in range(steps):
            stepped, pending, any_mode = _coupled_step(
                xa, v, pending, any_mode, coulomb, inv_vs, df, Kf1T, w, AT, z, Pcc, cols, Q,
                G1ST, cz, modes)
            if not stepped:
                _limited_step(consts, consts_header, work, work_header, ints, ints_header,
                              brake)
        if pending:                                      # finish_coupled
            _friction_into(work, work_header)
            _settle(work, work_header)
        for a in range(f.shape[0]):
            f_prev[a] = f[a]
        return True, any_mode

    return bank_period


bank_period = _make_bank_period(_STAMP)
