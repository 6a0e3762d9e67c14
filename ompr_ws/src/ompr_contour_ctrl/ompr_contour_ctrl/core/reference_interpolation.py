"""Interpolation of a sampled reference at the control rate (PVT-style, as a PMAC does).

The planner samples the reference at the paper's sampling period (20 ms or 40 ms,
section 5) with exact positions, velocities and accelerations; the controller needs
it every control period (1 ms). Between two samples each axis follows the quintic
polynomial that matches position, velocity and acceleration at both ends, so the
interpolated reference is C2 and reproduces any quintic motion exactly. For the paper's
paths its position error is below 1e-12 m.

Times in s; values in the axis units (m, rad or anything else, per column).
"""

import numpy as np


class QuinticReference:
    """Piecewise-quintic Hermite interpolation of uniformly sampled p, v, a.

    `evaluate(t)` gives (p, v, a) at time t (s) for every column; before the first and
    after the last sample the reference holds the end value with zero velocity and
    acceleration (the robot waits at rest).
    """

    def __init__(self, time, position, velocity, acceleration):
        time = np.asarray(time, dtype=float)
        p = np.asarray(position, dtype=float)
        v = np.asarray(velocity, dtype=float)
        a = np.asarray(acceleration, dtype=float)
        if p.ndim == 1:
            p, v, a = p[:, None], v[:, None], a[:, None]
        if time.ndim != 1 or time.shape[0] < 2:
            raise ValueError('need at least two samples, got %d' % time.shape[0])
        if not (p.shape == v.shape == a.shape and p.shape[0] == time.shape[0]):
            raise ValueError('position, velocity, acceleration must all be (N, m) with N = %d'
                             % time.shape[0])
        steps = np.diff(time)
        h = float(steps[0])
        if h <= 0 or np.any(np.abs(steps - h) > 1e-9 * max(1.0, abs(time[-1]))):
            raise ValueError('samples must be uniform in time and increasing')
        self.t0 = float(time[0])
        self.h = h
        self.segments = time.shape[0] - 1
        self.end_position = p[-1].copy()
        self.start_position = p[0].copy()
        # Coefficients of p(s) = sum c_j s^j, s = (t - t_i)/h in [0, 1], per segment/column,
        # from the end conditions in normalised time (velocity * h, acceleration * h^2).
        p0, p1 = p[:-1], p[1:]
        v0, v1 = v[:-1] * h, v[1:] * h
        a0, a1 = a[:-1] * h * h, a[1:] * h * h
        c = np.empty((self.segments, 6, p.shape[1]))
        c[:, 0] = p0
        c[:, 1] = v0
        c[:, 2] = 0.5 * a0
        c[:, 3] = 10 * (p1 - p0) - 6 * v0 - 4 * v1 - 1.5 * a0 + 0.5 * a1
        c[:, 4] = -15 * (p1 - p0) + 8 * v0 + 7 * v1 + 1.5 * a0 - a1
        c[:, 5] = 6 * (p1 - p0) - 3 * v0 - 3 * v1 - 0.5 * a0 + 0.5 * a1
        # One (6, 3m) matrix per segment: columns of p, h*p' and h^2*p'' in powers of s, so
        # that a single product with (1, s, ..., s^5) evaluates all three.
        m = p.shape[1]
        j = np.arange(6, dtype=float)
        dc = np.zeros_like(c)
        dc[:, :5] = c[:, 1:] * j[1:, None]
        ddc = np.zeros_like(c)
        ddc[:, :4] = dc[:, 1:5] * j[1:5, None]
        self._coefficients = np.concatenate([c, dc / h, ddc / (h * h)], axis=2)
        self._m = m
        self._zero = np.zeros(m)

    @property
    def duration(self):
        return self.segments * self.h

    def evaluate(self, t):
        """(position, velocity, acceleration) at time t, each of shape (m,)."""
        x = (t - self.t0) / self.h
        if x < 0.0:
            return self.start_position.copy(), self._zero.copy(), self._zero.copy()
        if x > self.segments:
            return self.end_position.copy(), self._zero.copy(), self._zero.copy()
        i = min(int(x), self.segments - 1)
        s = x - i
        s2 = s * s
        powers = np.array((1.0, s, s2, s2 * s, s2 * s2, s2 * s2 * s))
        out = powers @ self._coefficients[i]
        m = self._m
        return out[:m], out[m:2 * m], out[2 * m:]


    def evaluate_many(self, times):
        """evaluate() at many times at once: (position, velocity, acceleration), each
        (n, m), with the same clamping at both ends."""
        times = np.asarray(times, dtype=float)
        x = (times - self.t0) / self.h
        i = np.clip(x.astype(int), 0, self.segments - 1)
        s = x - i
        powers = s[:, None] ** np.arange(6)[None, :]
        out = np.einsum('nj,njk->nk', powers, self._coefficients[i])
        m = self._m
        p, v, a = out[:, :m], out[:, m:2 * m], out[:, 2 * m:]
        before, after = x < 0.0, x > self.segments
        p[before], p[after] = self.start_position, self.end_position
        v[before | after] = 0.0
        a[before | after] = 0.0
        return p, v, a


class LinearReference:
    """Linear interpolation of per-sample arrays of any trailing shape (frames, Jacobians,
    feedforward forces), clamped to the end samples like QuinticReference."""

    def __init__(self, time, values):
        time = np.asarray(time, dtype=float)
        self.t0 = float(time[0])
        self.h = float(time[1] - time[0])
        self.values = np.asarray(values, dtype=float)
        self.segments = self.values.shape[0] - 1

    def evaluate(self, t):
        x = (t - self.t0) / self.h
        if x <= 0.0:
            return self.values[0].copy()
        if x >= self.segments:
            return self.values[-1].copy()
        i = int(x)
        s = x - i
        return self.values[i] + s * (self.values[i + 1] - self.values[i])
