"""The exact path: a planar curve lifted onto a mirror surface, in the world frame O-XYZ.

`Path` is the geometric reference every contour error estimate is judged against:
  - evaluate(u) -> C, dC/du, d2C/du2 (N, 3), analytic (chain rule through z = f(x, y));
  - arc_length(u), parameter_at(s): composite Gauss-Legendre quadrature of |dC/du| on
    panels that never straddle a breakpoint, inverted by safeguarded Newton (to ~1e-13 m);
  - frames(u): Frenet frames (eqs. 30-32) with the straight-segment convention of `frenet`;
  - nearest(points): nearest point of the whole path, vectorised over query points
    (global search on a dense arc-length table through a k-d tree, then safeguarded
    Newton on (C(u) - P) . C'(u) = 0 from every discrete local minimum of the distance),
    returning parameter, arc length, point, vector, 3-D distance and the in-plane distance
    of A9 (component in the surface tangent plane at the nearest point);
  - nearest_along(points, s, window): the same on the piece of path within `window` of
    arc length around s (the contour error metric's "nearby piece"), running on across
    the path's continuations: a closed path's seam (`closed`), an end point that meets an
    inner point of the path with the same tangent (`continuations()`).
"""

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..frenet import frenet_frames

_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(16)
_NEAREST_BLOCK = 8192         # query points per block of Path.nearest
_ALONG_CANDIDATES = 1 << 21   # table samples per block of Path.nearest_along
CLOSED_TOLERANCE = 1e-7       # m: an end point this close to a point of the path meets it
_JOIN_COSINE_TOLERANCE = 1e-6  # 1 - cos of the largest tangent angle where the path meets


@dataclass
class NearestPoint:
    """Nearest points of a path to M query points P (world frame, m).

    parameter (M,) native u; arc_length (M,) s; point (M, 3) C(u*); vector (M, 3)
    C(u*) - P (from the query point to the path); distance (M,) |C(u*) - P|;
    in_plane_distance (M,) length of the vector's component in the surface tangent plane
    at C(u*) (A9; the X-Y distance on a flat mirror); surface_normal (M, 3) w at C(u*).
    """

    parameter: np.ndarray
    arc_length: np.ndarray
    point: np.ndarray
    vector: np.ndarray
    distance: np.ndarray
    in_plane_distance: np.ndarray
    surface_normal: np.ndarray


def _concatenate(parts):
    return NearestPoint(*(np.concatenate([getattr(r, f.name) for r in parts])
                          for f in dataclasses.fields(NearestPoint)))


def _first(result):
    """The NearestPoint of a single query point (unbatched fields)."""
    return NearestPoint(*(np.asarray(getattr(result, f.name))[0]
                          for f in dataclasses.fields(NearestPoint)))


class Path:
    """A curve on a surface. `curve`: a PlanarCurve; `surface`: an ompr_kinematics Surface.

    `native_timing`: whether the native parameter may be run linearly in time (smooth,
    single-piece curves such as eq. 57's); composite tool paths run by arc length only.
    """

    def __init__(self, curve, surface, native_timing=True, max_panels=20000):
        self.curve = curve
        self.surface = surface
        self.native_timing = bool(native_timing)
        self.u_start = float(curve.u_start)
        self.u_end = float(curve.u_end)
        self._build_length_table(max_panels)
        self._dense = None
        self._continuations = None
        # closed: the end point is the start point (the arc's full circle, an ellipse, ...)
        ends = self.point(np.array([self.u_start, self.u_end]))
        self.closed = bool(np.linalg.norm(ends[1] - ends[0]) <= CLOSED_TOLERANCE)
        self.path_type = ''         # set by the builders: the path type
        self.description = {}       # and its complete geometry parameters

    # -- geometry ----------------------------------------------------------------------
    def evaluate(self, u):
        """C, dC/du, d2C/du2, each (N, 3), at native parameters u (N,)."""
        p, d1, d2 = self.curve.derivatives(u)
        x, y = p[:, 0], p[:, 1]
        xd, yd, xdd, ydd = d1[:, 0], d1[:, 1], d2[:, 0], d2[:, 1]
        z = self.surface.height(x, y)
        fx, fy = self.surface.gradient(x, y)
        fxx, fxy, fyy = self.surface.hessian(x, y)
        zd = fx * xd + fy * yd
        zdd = fxx * xd * xd + 2.0 * fxy * xd * yd + fyy * yd * yd + fx * xdd + fy * ydd
        return (np.stack([x, y, z], axis=-1), np.stack([xd, yd, zd], axis=-1),
                np.stack([xdd, ydd, zdd], axis=-1))

    def point(self, u):
        return self.evaluate(u)[0]

    def speed(self, u):
        """|dC/du| (N,)."""
        return np.linalg.norm(self.evaluate(u)[1], axis=-1)

    def surface_normal(self, u):
        p = self.curve.derivatives(u)[0]
        return self.surface.normal(p[:, 0], p[:, 1])

    def frames(self, u):
        """Frenet frames at u (in the given order, see frenet.frenet_frames)."""
        p, d1, d2 = self.evaluate(u)
        return frenet_frames(d1, d2, self.surface.normal(p[:, 0], p[:, 1]))

    # -- arc length ---------------------------------------------------------------------
    def _panel_lengths(self, edges):
        a, b = edges[:-1], edges[1:]
        half = 0.5 * (b - a)
        nodes = (0.5 * (a + b))[:, None] + half[:, None] * _GL_NODES[None, :]
        speed = self.speed(nodes.ravel()).reshape(nodes.shape)
        return half * (speed @ _GL_WEIGHTS)

    def _build_length_table(self, max_panels):
        breaks = np.unique(np.clip(np.asarray(self.curve.breakpoints, dtype=float),
                                   self.u_start, self.u_end))
        if breaks[0] > self.u_start:
            breaks = np.insert(breaks, 0, self.u_start)
        if breaks[-1] < self.u_end:
            breaks = np.append(breaks, self.u_end)
        per_piece = 4
        previous = None
        while True:
            steps = np.linspace(0.0, 1.0, per_piece + 1)[:-1]
            span = np.diff(breaks)
            edges = np.append((breaks[:-1, None] + span[:, None] * steps[None, :]).ravel(),
                              breaks[-1])
            lengths = self._panel_lengths(edges)
            total = float(np.sum(lengths))
            if previous is not None and abs(total - previous) <= 1e-13 * max(total, 1e-3):
                break
            if per_piece * (breaks.size - 1) * 2 > max_panels:
                break
            previous = total
            per_piece *= 2
        self._edges = edges
        self._cumulative = np.concatenate([[0.0], np.cumsum(lengths)])
        self.length = float(self._cumulative[-1])
        if not (self.length > 0.0 and math.isfinite(self.length)):
            raise ValueError('the path has zero or non-finite length')

    def arc_length(self, u):
        """s(u) from the start of the path (N,), m."""
        u = np.clip(np.atleast_1d(np.asarray(u, dtype=float)), self.u_start, self.u_end)
        panel = np.clip(np.searchsorted(self._edges, u, side='right') - 1, 0,
                        self._edges.size - 2)
        a = self._edges[panel]
        half = 0.5 * (u - a)
        nodes = (a + half)[:, None] + half[:, None] * _GL_NODES[None, :]
        speed = self.speed(nodes.ravel()).reshape(nodes.shape)
        return self._cumulative[panel] + half * (speed @ _GL_WEIGHTS)

    def parameter_at(self, s):
        """Native parameter u(s) for arc lengths s (N,), by safeguarded Newton (converged
        to rounding: |s(u) - s| ~ 1e-16 L)."""
        s = np.clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, self.length)
        panel = np.clip(np.searchsorted(self._cumulative, s, side='right') - 1, 0,
                        self._edges.size - 2)
        lo, hi = self._edges[panel], self._edges[panel + 1]
        s_lo, s_hi = self._cumulative[panel], self._cumulative[panel + 1]
        u = lo + (hi - lo) * (s - s_lo) / np.where(s_hi > s_lo, s_hi - s_lo, 1.0)
        step_tol = 4e-16 * max(abs(self.u_end), abs(self.u_start), 1.0)
        floor = 2e-15 * max(self.length, 1e-3)      # rounding of the quadrature sums
        for _ in range(60):
            residual = self.arc_length(u) - s
            lo = np.where(residual < 0.0, u, lo)
            hi = np.where(residual > 0.0, u, hi)
            candidate = u - residual / self.speed(u)
            inside = (candidate >= lo) & (candidate <= hi)
            new = np.where(inside, candidate, 0.5 * (lo + hi))
            converged = np.all((np.abs(new - u) <= step_tol) | (np.abs(residual) <= floor))
            u = new
            if converged:
                break
        return u

    def evaluate_by_length(self, s):
        """u, C, dC/ds, d2C/ds2 at arc lengths s (chain rule through u(s))."""
        u = self.parameter_at(s)
        c, d1, d2 = self.evaluate(u)
        speed2 = np.sum(d1 * d1, axis=-1)
        u_s = 1.0 / np.sqrt(speed2)                                   # du/ds
        u_ss = -np.sum(d1 * d2, axis=-1) / (speed2 * speed2)          # d2u/ds2
        return u, c, d1 * u_s[:, None], d2 * (u_s ** 2)[:, None] + d1 * u_ss[:, None]

    # -- nearest point --------------------------------------------------------------------
    def _dense_table(self):
        """Samples uniform in arc length, spacing <= a quarter of the smallest rho."""
        if self._dense is None:
            u_nodes = np.linspace(self.u_start, self.u_end, 4 * self._edges.size + 1)
            kappa = self.frames(u_nodes).curvature
            rho_min = 1.0 / max(float(np.max(kappa)), 1e-12)
            spacing = min(self.length / 2000.0, 0.25 * rho_min, 1e-3)
            count = int(min(max(math.ceil(self.length / spacing) + 1, 64), 400000))
            s = np.linspace(0.0, self.length, count)
            u = self.parameter_at(s)
            u[0], u[-1] = self.u_start, self.u_end
            points = self.point(u)
            from scipy.spatial import cKDTree
            self._dense = (u, s, points, cKDTree(points), self.length / (count - 1))
        return self._dense

    def table_arc_length(self, u):
        """s(u) (N,), m, interpolated linearly in the nearest-point search table (samples
        at most 1 mm apart in s): cheap, for the centres of windowed searches. Off the
        exact arc_length by h_u^2 / 8 max |s''(u)| (h_u the table's step in u) on smooth
        pieces, a few um on the paper's spiral and the families; more across a jump of
        the native speed at a breakpoint (raster: 0.5 mm, but it runs by arc length)."""
        u_tab, s_tab, *_ = self._dense_table()
        return np.interp(np.asarray(u, dtype=float), u_tab, s_tab)

    def continuations(self):
        """(s_before, s_after): where the path goes on beyond its start and beyond its
        end, as arc lengths (m) of the path, None for an open end.

        A closed path (`closed`: its end point on its start point) goes on at its start
        beyond its end and at its end before its start: (length, 0). An end point that
        lies on an inner point of the path with the same tangent goes on there (the last
        circle of the concentric tool path closes on itself: beyond the end the path is
        that circle again). Windowed searches (`nearest_along`) run on across them.
        """
        if self._continuations is None:
            if self.closed:
                self._continuations = (self.length, 0.0)
            else:
                self._continuations = (self._inner_join(at_start=True),
                                       self._inner_join(at_start=False))
        return self._continuations

    def _inner_join(self, at_start):
        """Arc length of the inner point where the path meets its start (end) point with
        the same tangent, or None."""
        u_tab, s_tab, _, tree, spacing = self._dense_table()
        u_end = self.u_start if at_start else self.u_end
        s_end = 0.0 if at_start else self.length
        c, d1, _ = self.evaluate(np.array([u_end]))
        near = np.asarray(tree.query_ball_point(c[0], r=2.0 * spacing), dtype=int)
        near = near[np.abs(s_tab[near] - s_end) > 4.0 * spacing]
        if near.size == 0:
            return None
        u, d2 = self._refine(np.repeat(c, near.size, axis=0), near, u_tab)
        best = int(np.argmin(d2))
        if d2[best] > CLOSED_TOLERANCE ** 2:
            return None
        tangent = self.evaluate(u[best:best + 1])[1][0]
        cosine = float(tangent @ d1[0]) / float(np.linalg.norm(tangent) * np.linalg.norm(d1[0]))
        if cosine < 1.0 - _JOIN_COSINE_TOLERANCE:
            return None                     # the path crosses its end point: no continuation
        return float(self.arc_length(u[best:best + 1])[0])

    @staticmethod
    def _points(points):
        points = np.asarray(points, dtype=float)
        single = points.ndim == 1
        points = np.atleast_2d(points)
        if points.shape[-1] != 3 or not np.all(np.isfinite(points)):
            raise ValueError('query points must be finite (M, 3)')
        return points, single

    def nearest(self, points, near=None, window=None):
        """Nearest points of the path to `points` (M, 3) (or one point (3,)).

        Global by default. With `near` (native parameters (M,), e.g. of the reference
        samples) and `window` (m of arc length, scalar or (M,)), only the part of the
        path within `window` of `near` is searched (`nearest_along`: cheaper, and the
        right question for contour error: the nearest point of the nearby piece of path;
        the piece runs on across a closed path's seam).
        """
        points, single = self._points(points)
        if near is not None:
            if window is None:
                raise ValueError('nearest(): `near` needs a `window` (m of arc length)')
            near = np.broadcast_to(np.asarray(near, dtype=float), (points.shape[0],))
            result = self.nearest_along(points, self.arc_length(near), window)
            return _first(result) if single else result
        if points.shape[0] > _NEAREST_BLOCK:
            # Each point's answer is its own: blocks bound the candidate lists (a global
            # query of a 10-minute run held GBs of them at once).
            return _concatenate([self.nearest(points[i:i + _NEAREST_BLOCK])
                                 for i in range(0, points.shape[0], _NEAREST_BLOCK)])
        u_tab, _, _, tree, spacing = self._dense_table()
        d0, _ = tree.query(points)
        balls = tree.query_ball_point(points, r=d0 + 1.01 * spacing + 1e-15)
        sizes = np.fromiter((len(b) for b in balls), dtype=int, count=len(balls))
        query = np.repeat(np.arange(points.shape[0]), sizes)
        index = np.fromiter((i for b in balls for i in b), dtype=int, count=int(sizes.sum()))
        low = np.zeros(index.size, dtype=int)
        high = np.full(index.size, u_tab.size - 1)
        best_u, _ = self._best_seed(points, query, index, low, high)
        result = self._result(points, best_u)
        return _first(result) if single else result

    def nearest_along(self, points, arc_length, window):
        """Nearest points of the piece of path within `window` of arc length around
        `arc_length` to `points` (M, 3) (or one point (3,)).

        Parameters: arc_length (M,) m, the centre of each point's piece (e.g. the
        reference's own progress s(t) along the path); window (M,) or scalar, m. The piece
        is [s - window, s + window] clipped to the path and continued where the path goes
        on beyond its ends (`continuations`: a closed path's window wraps across its
        seam). At an open end the piece ends: a point beyond it has the end point as its
        nearest point (overshoot off the end of the path is a distance to the path).
        Returns a NearestPoint (world frame, m).
        """
        points, single = self._points(points)
        m = points.shape[0]
        s = np.broadcast_to(np.asarray(arc_length, dtype=float), (m,))
        w = np.broadcast_to(np.asarray(window, dtype=float), (m,))
        if not (np.all(np.isfinite(s)) and np.all(np.isfinite(w)) and np.all(w >= 0.0)):
            raise ValueError('nearest_along(): arc lengths and windows must be finite, '
                             'windows >= 0')
        if m == 0:
            return self._result(points, np.empty(0))
        *_, spacing = self._dense_table()
        # Blocks bound the candidate lists (about 2 w / spacing samples per point).
        cost = np.cumsum(np.minimum(2.0 * w, 2.0 * self.length) / spacing + 8.0)
        cuts = [0]
        while cuts[-1] < m:
            a = cuts[-1]
            spent = cost[a - 1] if a else 0.0
            b = int(np.searchsorted(cost, spent + _ALONG_CANDIDATES, side='right'))
            cuts.append(min(max(b, a + 1), a + _NEAREST_BLOCK, m))
        parts = [self._along_block(points[a:b], s[a:b], w[a:b])
                 for a, b in zip(cuts[:-1], cuts[1:])]
        result = parts[0] if len(parts) == 1 else _concatenate(parts)
        return _first(result) if single else result

    def _along_block(self, points, s, w):
        u_tab, s_tab, _, _, _ = self._dense_table()
        count = u_tab.size
        length = self.length
        s = np.clip(s, 0.0, length)
        lo_s, hi_s = s - w, s + w
        rows = np.arange(points.shape[0])
        ranges = [(rows, np.maximum(lo_s, 0.0), np.minimum(hi_s, length))]
        before, after = self.continuations()
        if after is not None:                    # the piece runs on beyond the end ...
            over = hi_s > length
            ranges.append((rows[over], np.full(int(over.sum()), after),
                           np.minimum(after + (hi_s[over] - length), length)))
        if before is not None:                   # ... and before the start
            under = lo_s < 0.0
            ranges.append((rows[under], np.maximum(before + lo_s[under], 0.0),
                           np.full(int(under.sum()), before)))
        query = np.concatenate([r[0] for r in ranges])
        first = np.searchsorted(s_tab, np.concatenate([r[1] for r in ranges]), side='left')
        last = np.searchsorted(s_tab, np.concatenate([r[2] for r in ranges]), side='right') - 1
        first = np.clip(first, 0, count - 1)
        last = np.clip(np.maximum(last, first), 0, count - 1)
        sizes = last - first + 1
        offsets = np.arange(int(sizes.sum())) - np.repeat(np.cumsum(sizes) - sizes, sizes)
        index = np.repeat(first, sizes) + offsets
        low, high = np.repeat(first, sizes), np.repeat(last, sizes)
        best_u, _ = self._best_seed(points, np.repeat(query, sizes), index, low, high)
        return self._result(points, best_u)

    def _best_seed(self, points, query, index, low, high):
        """(u (M,), squared distance (M,)) of the best refined seed of each query point:
        candidates are table samples `index` of point `query`, searched in [low, high]."""
        u_tab, _, p_tab, _, _ = self._dense_table()
        count = u_tab.size
        # Seeds: discrete local minima of the sampled distance along the path.
        target = points[query]
        dist = np.sum((p_tab[index] - target) ** 2, axis=-1)
        # (the ends of the searched range count as minima if the distance falls toward them)
        prev = np.where(index > low, np.sum((p_tab[np.maximum(index - 1, 0)] - target) ** 2,
                                            axis=-1), np.inf)
        nxt = np.where(index < high,
                       np.sum((p_tab[np.minimum(index + 1, count - 1)] - target) ** 2, axis=-1),
                       np.inf)
        seed = (dist <= prev) & (dist <= nxt)
        query, index = query[seed], index[seed]
        u, d2 = self._refine(points[query], index, u_tab)
        # Best seed per query point.
        order = np.lexsort((d2, query))
        query, u, d2 = query[order], u[order], d2[order]
        first_of = np.concatenate([[True], query[1:] != query[:-1]])
        best_u = np.empty(points.shape[0])
        best_d2 = np.empty(points.shape[0])
        best_u[query[first_of]] = u[first_of]
        best_d2[query[first_of]] = d2[first_of]
        return best_u, best_d2

    def _result(self, points, best_u):
        c = self.point(best_u)
        vector = c - points
        w = self.surface_normal(best_u)
        in_plane = vector - np.sum(vector * w, axis=-1, keepdims=True) * w
        return NearestPoint(best_u, self.arc_length(best_u), c, vector,
                            np.linalg.norm(vector, axis=-1),
                            np.linalg.norm(in_plane, axis=-1), w)

    def _refine(self, targets, index, u_tab):
        """Minimise |C(u) - P|^2 near table sample `index`: safeguarded Newton on
        phi(u) = (C(u) - P) . C'(u) inside the half-interval where phi changes sign
        (the neighbour of the sample on the side where the distance falls)."""
        count = u_tab.size
        u0 = u_tab[index]
        c, d1, _ = self.evaluate(u0)
        phi0 = np.sum((c - targets) * d1, axis=-1)
        left = phi0 > 0.0       # distance grows at the sample: the minimum is before it
        other = np.where(left, np.maximum(index - 1, 0), np.minimum(index + 1, count - 1))
        c1, d11, _ = self.evaluate(u_tab[other])
        phi1 = np.sum((c1 - targets) * d11, axis=-1)
        lo = np.where(left, u_tab[other], u0)
        hi = np.where(left, u0, u_tab[other])
        # a root of phi between the sample and its neighbour, else the better end
        bracketed = np.where(left, phi1 <= 0.0, phi1 >= 0.0) & (phi0 != 0.0)
        d2_seed = np.sum((c - targets) ** 2, axis=-1)
        d2_other = np.sum((c1 - targets) ** 2, axis=-1)
        u = np.where(d2_other < d2_seed, u_tab[other], u0)
        active = np.nonzero(bracketed)[0]
        tol = 1e-15 * max(abs(self.u_end - self.u_start), 1.0)
        x = u0[active]
        lo_a, hi_a, p_a = lo[active], hi[active], targets[active]
        for _ in range(60):
            if active.size == 0:
                break
            c, d1, d2 = self.evaluate(x)
            r = c - p_a
            phi = np.sum(r * d1, axis=-1)
            dphi = np.sum(d1 * d1, axis=-1) + np.sum(r * d2, axis=-1)
            lo_a = np.where(phi < 0.0, x, lo_a)
            hi_a = np.where(phi > 0.0, x, hi_a)
            with np.errstate(divide='ignore', invalid='ignore'):
                newton = x - phi / dphi
            ok = (dphi > 0.0) & (newton >= lo_a) & (newton <= hi_a)
            new = np.where(ok, newton, 0.5 * (lo_a + hi_a))
            done = (np.abs(new - x) <= tol) | (hi_a - lo_a <= tol) | (phi == 0.0)
            u[active[done]] = new[done]
            keep = ~done
            active, x = active[keep], new[keep]
            lo_a, hi_a, p_a = lo_a[keep], hi_a[keep], p_a[keep]
        if active.size:
            u[active] = x
        d2_new = np.sum((self.point(u) - targets) ** 2, axis=-1)
        best_end = np.minimum(d2_seed, d2_other)
        better = d2_new <= best_end
        fallback = np.where(d2_other < d2_seed, u_tab[other], u0)
        return np.where(better, u, fallback), np.where(better, d2_new, best_end)

    def nearest_brute_force(self, points, count=200001):
        """Reference for tests: the nearest of `count` samples uniform in the native
        parameter (an exact nearest-sample query, no refinement).

        Returns (u, distance, spacing) with spacing the longest chord between samples.
        """
        from scipy.spatial import cKDTree
        u = np.linspace(self.u_start, self.u_end, count)
        table = self.point(u)
        spacing = float(np.max(np.linalg.norm(np.diff(table, axis=0), axis=1)))
        points = np.atleast_2d(np.asarray(points, dtype=float))
        distance, best = cKDTree(table).query(points)
        return u[best], distance, spacing
