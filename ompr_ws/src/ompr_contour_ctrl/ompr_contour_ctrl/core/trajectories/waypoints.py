"""The csv path family (pure core): waypoints x, y[, z] of a CSV file (or given as rows),
checked against the surface, joined by a C2 cubic spline (T6)."""

import math
import pathlib

import numpy as np

from . import curves
from .params import PathParameterError, _finite, _require


def read_waypoints(file):
    """(waypoints (M, 2 or 3), row numbers) of a CSV file: x, y[, z] in m, one per row.

    Separators: comma, semicolon or white space; '#' starts a comment; one header row of
    names (no field a number) is allowed before the first waypoint. Raises
    PathParameterError('path', ...) naming the file, the row and the rule.
    """
    path = pathlib.Path(str(file)).expanduser()
    _require(str(file) != '', 'path', 'csv: needs a file name (csv:FILE)')
    _require(path.is_file(), 'path', "csv file '%s' does not exist" % path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise PathParameterError('path', "cannot read csv file '%s': %s" % (path, error)) from None
    rows, columns = [], None
    for number, line in enumerate(text.splitlines(), start=1):
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        fields = [f for f in line.replace(',', ' ').replace(';', ' ').split() if f]
        try:
            values = [float(f) for f in fields]
        except ValueError:
            _require(not rows and columns is None and not any(map(_is_number, fields)),
                     'path', "csv file '%s' row %d: not numbers: %r (a waypoint row is x, y[, "
                     "z] in m; only one header row of names may come before the first)"
                     % (path, number, line))
            columns = len(fields)       # the header row
            continue
        _require(len(values) in (2, 3), 'path', "csv file '%s' row %d: %d values, expected "
                 "x, y or x, y, z" % (path, number, len(values)))
        if rows:
            _require(len(values) == len(rows[0][1]), 'path',
                     "csv file '%s' row %d: %d values, the first row has %d"
                     % (path, number, len(values), len(rows[0][1])))
        _require(all(math.isfinite(v) for v in values), 'path',
                 "csv file '%s' row %d: NaN or infinite value %r" % (path, number, line))
        rows.append((number, values))
    _require(len(rows) >= 4, 'path', "csv file '%s' has %d waypoints, at least 4 are needed"
             % (path, len(rows)))
    return np.array([v for _, v in rows], dtype=float), [n for n, _ in rows]


def _is_number(text):
    try:
        float(text)
    except ValueError:
        return False
    return True


def _build_csv(g, surface):
    if g.get('waypoints') is not None:
        points = np.asarray(g['waypoints'], dtype=float)
        rows = list(range(1, points.shape[0] + 1))
        _require(points.ndim == 2 and points.shape[1] in (2, 3), 'path',
                 'waypoints must be rows of x, y[, z]')
        _require(points.shape[0] >= 4, 'path', '%d waypoints, at least 4 are needed'
                 % points.shape[0])
        _require(bool(np.all(np.isfinite(points))), 'path', 'waypoints contain NaN or inf')
    else:
        points, rows = read_waypoints(g['file'])
    source = "csv file '%s'" % g['file'] if g.get('waypoints') is None else 'csv waypoints'
    tolerance = _finite(g['z_tolerance'], 'csv.z_tolerance')
    if points.shape[1] == 3:
        off = np.abs(points[:, 2] - surface.height(points[:, 0], points[:, 1]))
        worst = int(np.argmax(off))
        _require(off[worst] <= tolerance, 'path', '%s row %d: z = %.6g m is %.3g m off '
                 'the surface (csv.z_tolerance %.3g m)'
                 % (source, rows[worst], points[worst, 2], off[worst], tolerance))
    xy = points[:, :2]
    chords = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    bad = np.nonzero(chords <= 1e-9)[0]
    if bad.size:
        i = int(bad[0])
        raise PathParameterError('path', '%s rows %d and %d coincide at (x, y) = (%.6g, '
                                 '%.6g) m: consecutive waypoints must be more than 1e-9 m '
                                 'apart' % (source, rows[i], rows[i + 1], xy[i, 0], xy[i, 1]))
    return curves.SplineCurve(xy), {'waypoints': points.tolist()}
