"""Checks of every field of every message a node of the graph takes.

Each `check_*` function takes a message, or any object with the message's attributes
(the CDR views of ompr_kinematics.ros.wire, the bag reader's), and raises MessageProblem for
the first field that fails, naming the topic, the field, the value and the limit:

    /joint_states: position[1] (ups2) = nan: must be finite
    /ompr/task_reference: time[7] = 0.12: must be time[6] + sample_period (0.14 +- 1e-09 s)

Pure: numpy, math and PyYAML only (no rclpy, no message package): the nodes call them on
the messages they take, the bag reader on the messages it reads, the tests directly.
The limits come from the robot model (`Bounds.from_model`: the legs' stroke, the heads'
ranges, the UP chain's length, cond(J)); the rules are those of the message definitions
(ompr_msgs/msg/*.msg: sample-major flat arrays, uniform time, unit Frenet vectors, SI).
"""

import math

import numpy as np
import yaml

from .samples import AXIS_NAMES

__all__ = ['MessageProblem', 'Bounds', 'NS_PER_S', 'stamp_ns', 'check_stamp',
           'check_joint_state', 'check_servo_command', 'check_task_reference',
           'check_joint_reference', 'check_contour_error', 'MAX_SAMPLES', 'UNIT_TOLERANCE']

NS_PER_S = 1_000_000_000
MAX_SAMPLES = 10_000_000        # samples of a reference (about 1 GB of JointReference)
MAX_TEXT = 1_000_000            # characters of a YAML text field
UNIT_TOLERANCE = 1e-6           # | |v| - 1 | of a unit vector
TIME_TOLERANCE = 1e-9           # s, relative to max(1, |t|): uniform sample times
ESTIMATORS = ('osculating_circle', 'tangential', 'exact')
MODES = (0, 1)                  # ompr_msgs/ServoCommand MODE_RUN, MODE_HOLD
_AXIS_LIST = list(AXIS_NAMES)
_TASK_VECTORS = ('position', 'velocity', 'acceleration', 'tangent', 'normal', 'binormal',
                 'surface_normal')
_UNIT_VECTORS = ('tangent', 'normal', 'binormal', 'surface_normal')


class MessageProblem(ValueError):
    """A message field that fails its check: `topic`, `field`, `value` (as text) and
    `limit` (the rule it breaks), all in the message text."""

    def __init__(self, topic, field, value, limit):
        self.topic = topic
        self.field = field
        self.value = value if isinstance(value, str) else str(value)
        self.limit = limit
        super().__init__('%s: %s = %s: %s' % (topic, field, value, limit))


def _text(value):
    """A value as the problem text shows it (floats with repr precision, short arrays)."""
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, (list, tuple, np.ndarray)):
        values = list(value)
        shown = ', '.join(_text(v) for v in values[:6])
        return '[%s%s]' % (shown, ', ...' if len(values) > 6 else '')
    if isinstance(value, str):
        return repr(value if len(value) <= 60 else value[:57] + '...')
    return str(value)


class Bounds:
    """The joint-space limits of the robot model, in AXIS_NAMES order.

    low, high : (5,) arrays, m (legs) / rad (heads); up_length (2,) m;
    max_jacobian_condition, 1."""

    __slots__ = ('low', 'high', 'low_list', 'high_list', 'up_length', 'max_jacobian_condition')

    def __init__(self, low, high, up_length=(0.0, math.inf), max_jacobian_condition=math.inf):
        self.low = np.asarray(low, dtype=float)
        self.high = np.asarray(high, dtype=float)
        self.low_list = self.low.tolist()
        self.high_list = self.high.tolist()
        self.up_length = tuple(float(v) for v in up_length)
        self.max_jacobian_condition = float(max_jacobian_condition)

    @classmethod
    def from_model(cls, model):
        """The limits of a RobotModel (`model.limits`: leg_length (3, 2), head_psi,
        head_phi, up_length, max_jacobian_condition)."""
        limits = model.limits
        legs = np.asarray(limits.leg_length, dtype=float)
        low = list(legs[:, 0]) + [float(limits.head_psi[0]), float(limits.head_phi[0])]
        high = list(legs[:, 1]) + [float(limits.head_psi[1]), float(limits.head_phi[1])]
        return cls(low, high, limits.up_length, limits.max_jacobian_condition)

    def limit_text(self, j):
        unit = 'm' if j < 3 else 'rad'
        name = 'stroke' if j < 3 else 'range'
        return 'outside the %s of %s [%.6g, %.6g] %s' % (name, AXIS_NAMES[j], self.low[j],
                                                          self.high[j], unit)


# ---------------------------------------------------------------------------- helpers
def stamp_ns(stamp):
    """int ns of a builtin_interfaces/Time (sec, nanosec)."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def check_stamp(topic, stamp, field='header.stamp'):
    """The stamp in ns; MessageProblem for a negative time or nanosec >= 1e9."""
    sec, nanosec = int(stamp.sec), int(stamp.nanosec)
    if sec < 0:
        raise MessageProblem(topic, field + '.sec', sec, 'must be >= 0 (sim time from 0)')
    if not 0 <= nanosec < NS_PER_S:
        raise MessageProblem(topic, field + '.nanosec', nanosec, 'must be in [0, 1e9)')
    return sec * NS_PER_S + nanosec


def _step_of(topic, stamp, period_ns, field='header.stamp'):
    ns = check_stamp(topic, stamp, field)
    k, remainder = divmod(ns, period_ns)
    if remainder:
        raise MessageProblem(topic, field, '%d ns' % ns, 'must be a multiple of the control '
                             'period %d ns (sim time k T)' % period_ns)
    return k


def _floats(topic, field, values, count=None, what=None):
    """values as a float64 array of `count` entries, every one finite."""
    try:
        array = np.asarray(values, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise MessageProblem(topic, field, _text(values), 'must be numbers') from None
    if count is not None and array.size != count:
        raise MessageProblem(topic, field, '%d values' % array.size,
                             'must have %s' % (what or '%d values' % count))
    if array.size and not np.isfinite(array.sum()):
        bad = int(np.flatnonzero(~np.isfinite(array))[0])
        raise MessageProblem(topic, '%s[%d]' % (field, bad), _text(array[bad]),
                             'must be finite')
    return array


def _within_bounds(topic, field, q, bounds, names=AXIS_NAMES, index_of=None):
    """q (K, 5) or (5,) within bounds (bounds.low None: no limits); the first offending
    sample named."""
    if bounds.low is None:
        return
    q2 = q.reshape(-1, 5)
    bad = (q2 < bounds.low) | (q2 > bounds.high)
    if bad.any():
        k, j = (int(v) for v in np.argwhere(bad)[0])
        where = ('%s[%d]' % (field, 5 * k + j)) if q.ndim == 1 and q.size > 5 or \
            q2.shape[0] > 1 else '%s[%d]' % (field, j if index_of is None else index_of[j])
        label = '%s (%s%s)' % (where, names[j], ', sample %d' % k if q2.shape[0] > 1 else '')
        raise MessageProblem(topic, label, _text(q2[k, j]), bounds.limit_text(j))


def _count(topic, msg, field='sample_count', minimum=2):
    n = int(getattr(msg, field))
    if not minimum <= n <= MAX_SAMPLES:
        raise MessageProblem(topic, field, n, 'must be in [%d, %d]' % (minimum, MAX_SAMPLES))
    return n


def _uniform_time(topic, msg, n, field='time'):
    """The N sample times: finite, from >= 0, spaced by sample_period (finite, > 0)."""
    period = float(msg.sample_period)
    if not (math.isfinite(period) and period > 0.0):
        raise MessageProblem(topic, 'sample_period', _text(period), 'must be finite and > 0 s')
    time = _floats(topic, field, msg.time, n, '%d entries (sample_count)' % n)
    if time[0] < 0.0:
        raise MessageProblem(topic, '%s[0]' % field, _text(time[0]), 'must be >= 0 s')
    steps = np.diff(time)
    tolerance = TIME_TOLERANCE * np.maximum(1.0, np.abs(time[1:]))
    bad = np.abs(steps - period) > tolerance
    if bad.any():
        i = int(np.flatnonzero(bad)[0]) + 1
        rule = 'must increase' if steps[i - 1] <= 0 else 'must be uniform'
        raise MessageProblem(topic, '%s[%d]' % (field, i), _text(time[i]),
                             '%s: time[%d] + sample_period (%r +- %.0e s)' % (
                                 rule, i - 1, float(time[i - 1] + period), tolerance[i - 1]))
    return time


def _text_field(topic, msg, field, maximum=MAX_TEXT):
    value = getattr(msg, field)
    if not isinstance(value, str):
        raise MessageProblem(topic, field, _text(value), 'must be a string')
    if len(value) > maximum:
        raise MessageProblem(topic, field, '%d characters' % len(value),
                             'must be at most %d characters' % maximum)
    return value


def _frame(topic, msg, expected='world'):
    frame = msg.header.frame_id
    if frame != expected:
        raise MessageProblem(topic, 'header.frame_id', _text(frame), 'must be %r' % expected)


# ---------------------------------------------------------------------------- streams
def check_joint_state(msg, bounds, period_ns, topic='/joint_states'):
    """Check a sensor_msgs/JointState of the plant (or a view of one).

    Rules: stamp = k T (T = `period_ns`); names: the five AXIS_NAMES, each once (any
    order); position and velocity: one finite value per name; effort: none or one finite
    value per name; each position within `bounds` (Bounds: stroke, head ranges).

    Returns
    -------
    (k, index) : the step index and None for the AXIS_NAMES order, else the position of
        each AXIS_NAMES entry in the message's arrays.
    """
    k = _step_of(topic, msg.header.stamp, period_ns)
    names = msg.name
    index = None
    if names != _AXIS_LIST:
        names = list(names)
        missing = [n for n in AXIS_NAMES if n not in names]
        if missing or len(names) != len(AXIS_NAMES):
            extra = [n for n in names if n not in AXIS_NAMES]
            reason = ('misses axis %s' % ', '.join(missing)) if missing else \
                ('has %s' % ('unknown names %s' % extra if extra else 'a repeated name'))
            raise MessageProblem(topic, 'name', _text(names), 'must be the 5 axes %s, each '
                                 'once (it %s)' % (', '.join(AXIS_NAMES), reason))
        index = [names.index(n) for n in AXIS_NAMES]
    position, velocity, effort = msg.position, msg.velocity, msg.effort
    for field, values in (('position', position), ('velocity', velocity)):
        if len(values) != 5:
            raise MessageProblem(topic, field, '%d values' % len(values),
                                 'must have one per name (5)')
    if len(effort) not in (0, 5):
        raise MessageProblem(topic, 'effort', '%d values' % len(effort),
                             'must have none or one per name (5)')
    p = position.tolist() if hasattr(position, 'tolist') else list(position)
    v = velocity.tolist() if hasattr(velocity, 'tolist') else list(velocity)
    e = effort.tolist() if hasattr(effort, 'tolist') else list(effort)
    if not math.isfinite(math.fsum(p) + math.fsum(v) + math.fsum(e)) or \
            any(x != x for x in p + v + e):
        for field, values in (('position', p), ('velocity', v), ('effort', e)):
            for i, x in enumerate(values):
                if not math.isfinite(x):
                    axis = names[i] if i < len(names) else '?'
                    raise MessageProblem(topic, '%s[%d] (%s)' % (field, i, axis), _text(x),
                                         'must be finite')
    low, high = bounds.low_list, bounds.high_list
    for j in range(5):
        x = p[j if index is None else index[j]]
        if x < low[j] or x > high[j]:
            i = j if index is None else index[j]
            raise MessageProblem(topic, 'position[%d] (%s)' % (i, AXIS_NAMES[j]), _text(x),
                                 bounds.limit_text(j))
    return k, index


def check_servo_command(msg, bounds, period_ns, topic='/ompr/servo_command', stamp=True):
    """Check an ompr_msgs/ServoCommand (or a view of one).

    Rules: header.stamp = step_index T (`stamp=False`: only a valid time); mode MODE_RUN (0)
    or MODE_HOLD (1); the four arrays: 5 finite values each; in MODE_RUN the position
    reference and the position loop input (position_reference + compensation, Fig. 7 eq. 43)
    within `bounds`.
    Returns the step index."""
    k = int(msg.step_index)
    ns = check_stamp(topic, msg.header.stamp)
    if stamp and ns != k * period_ns:
        raise MessageProblem(topic, 'header.stamp', '%d ns' % ns, 'must be step_index (%d) x '
                             'the control period %d ns = %d ns' % (k, period_ns, k * period_ns))
    mode = int(msg.mode)
    if mode not in MODES:
        raise MessageProblem(topic, 'mode', mode, 'must be MODE_RUN (0) or MODE_HOLD (1)')
    arrays = {}
    for field in ('position_reference', 'compensation', 'velocity_feedforward',
                  'torque_feedforward'):
        arrays[field] = _floats(topic, field, getattr(msg, field), 5, '5 values (one per axis)')
    if mode == 0:
        _within_bounds(topic, 'position_reference', arrays['position_reference'], bounds)
        loop_input = arrays['position_reference'] + arrays['compensation']
        _within_bounds(topic, 'position_reference + compensation', loop_input, bounds)
    return k


def check_contour_error(msg, period_ns=None, topic='/ompr/contour_error'):
    """Check an ompr_msgs/ContourError: frame 'world'; stamp = step_index T (when
    `period_ns` is given); estimator known; every vector 3 finite values; magnitude
    finite, >= 0 and |error_frenet| (1e-9 relative); curvature_radius > 0 or +inf.
    Returns the step index."""
    _frame(topic, msg)
    k = int(msg.step_index)
    ns = check_stamp(topic, msg.header.stamp)
    if period_ns is not None and ns != k * period_ns:
        raise MessageProblem(topic, 'header.stamp', '%d ns' % ns, 'must be step_index (%d) x '
                             'the control period %d ns' % (k, period_ns))
    if msg.estimator not in ESTIMATORS:
        raise MessageProblem(topic, 'estimator', _text(msg.estimator),
                             'must be one of %s' % ', '.join(ESTIMATORS))
    vectors = {}
    for field in ('error_frenet', 'error_world', 'tracking_error_world', 'leg_tracking_error',
                  'compensation_world'):
        vectors[field] = _floats(topic, field, getattr(msg, field), 3, '3 values')
    magnitude = float(msg.magnitude)
    norm = float(np.linalg.norm(vectors['error_frenet']))
    if not (math.isfinite(magnitude) and magnitude >= 0.0 and
            abs(magnitude - norm) <= 1e-9 * max(1.0, norm) + 1e-15):
        raise MessageProblem(topic, 'magnitude', _text(magnitude), 'must be |error_frenet| '
                             '(%r m), finite, >= 0' % norm)
    rho = float(msg.curvature_radius)
    if not (rho > 0.0):                    # NaN fails too; +inf on straight segments
        raise MessageProblem(topic, 'curvature_radius', _text(rho), 'must be > 0 m or +inf')
    return k


# ---------------------------------------------------------------------------- references
def check_task_reference(msg, known_paths=None, topic='/ompr/task_reference'):
    """Check an ompr_msgs/TaskReference (ompr_msgs/msg/TaskReference.msg).

    Rules: frame 'world'; path_name non-empty and, with `known_paths`, one of them;
    path_parameters_yaml a YAML mapping (or empty); sample_count N in [2, MAX_SAMPLES];
    sample_period finite > 0; time: N finite entries from >= 0, uniform by sample_period;
    duration = time[N-1] - time[0]; the 7 vectors 3N finite values; tangent, normal,
    binormal and surface_normal unit (UNIT_TOLERANCE); curvature_radius N values > 0 or
    +inf. Returns N."""
    _frame(topic, msg)
    name = _text_field(topic, msg, 'path_name', 200)
    if not name.strip():
        raise MessageProblem(topic, 'path_name', _text(name), 'must name the path')
    if known_paths is not None and name not in known_paths:
        raise MessageProblem(topic, 'path_name', _text(name), 'must be a known path (%s)'
                             % ', '.join(sorted(known_paths)))
    text = _text_field(topic, msg, 'path_parameters_yaml')
    if text.strip():
        try:
            parameters = yaml.safe_load(text)
        except yaml.YAMLError as error:
            raise MessageProblem(topic, 'path_parameters_yaml', _text(text),
                                 'must be YAML (%s)' % str(error).splitlines()[0]) from None
        if parameters is not None and not isinstance(parameters, dict):
            raise MessageProblem(topic, 'path_parameters_yaml', _text(text),
                                 'must be a YAML mapping')
    n = _count(topic, msg)
    time = _uniform_time(topic, msg, n)
    duration = float(msg.duration)
    span = float(time[-1] - time[0])
    if not abs(duration - span) <= TIME_TOLERANCE * max(1.0, abs(span)):
        raise MessageProblem(topic, 'duration', _text(duration),
                             'must be time[N-1] - time[0] = %r s' % span)
    for field in _TASK_VECTORS:
        values = _floats(topic, field, getattr(msg, field), 3 * n,
                         '3N = %d values (sample_count %d)' % (3 * n, n))
        if field in _UNIT_VECTORS:
            norms = np.linalg.norm(values.reshape(n, 3), axis=1)
            bad = np.abs(norms - 1.0) > UNIT_TOLERANCE
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                raise MessageProblem(topic, '%s[%d:%d]' % (field, 3 * k, 3 * k + 3),
                                     _text(values[3 * k:3 * k + 3]), 'must be a unit vector '
                                     '(|v| = %r, tolerance %g)' % (float(norms[k]),
                                                                   UNIT_TOLERANCE))
    rho = np.asarray(msg.curvature_radius, dtype=np.float64).reshape(-1)
    if rho.size != n:
        raise MessageProblem(topic, 'curvature_radius', '%d values' % rho.size,
                             'must have N = %d values' % n)
    bad = ~(rho > 0.0) | np.isneginf(rho)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise MessageProblem(topic, 'curvature_radius[%d]' % k, _text(rho[k]),
                             'must be > 0 m or +inf')
    return n


def check_joint_reference(msg, bounds, known_paths=None, topic='/ompr/joint_reference'):
    """Check an ompr_msgs/JointReference (ompr_msgs/msg/JointReference.msg).

    Rules: frame 'world'; joint_names exactly AXIS_NAMES in that order; N in [2,
    MAX_SAMPLES]; time as for the task reference; position, velocity, acceleration 5N
    finite values, every position within `bounds`; platform_position 3N finite;
    up_length N values within bounds.up_length; jacobian_condition N values in [1,
    max_jacobian_condition]; task: none (sample_count 0) or a valid task reference with
    the same N and time base. Returns N."""
    _frame(topic, msg)
    names = list(msg.joint_names)
    if names != _AXIS_LIST:
        raise MessageProblem(topic, 'joint_names', _text(names),
                             'must be %s in this order' % ', '.join(AXIS_NAMES))
    n = _count(topic, msg)
    time = _uniform_time(topic, msg, n)
    position = _floats(topic, 'position', msg.position, 5 * n, '5N = %d values' % (5 * n))
    _within_bounds(topic, 'position', position, bounds)
    for field in ('velocity', 'acceleration'):
        _floats(topic, field, getattr(msg, field), 5 * n, '5N = %d values' % (5 * n))
    _floats(topic, 'platform_position', msg.platform_position, 3 * n, '3N = %d values' % (3 * n))
    up = _floats(topic, 'up_length', msg.up_length, n, 'N = %d values' % n)
    low, high = bounds.up_length
    bad = (up < low) | (up > high)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise MessageProblem(topic, 'up_length[%d]' % k, _text(up[k]),
                             'outside the UP chain length [%.6g, %.6g] m' % (low, high))
    cond = _floats(topic, 'jacobian_condition', msg.jacobian_condition, n, 'N = %d values' % n)
    bad = (cond < 1.0 - 1e-9) | (cond > bounds.max_jacobian_condition)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise MessageProblem(topic, 'jacobian_condition[%d]' % k, _text(cond[k]),
                             'must be in [1, %g] (max_jacobian_condition)'
                             % bounds.max_jacobian_condition)
    task = msg.task
    if int(task.sample_count) or len(task.time):
        check_task_reference(task, known_paths, topic=topic + ' task')
        if int(task.sample_count) != n:
            raise MessageProblem(topic, 'task.sample_count', int(task.sample_count),
                                 'must equal sample_count (%d)' % n)
        task_time = np.asarray(task.time, dtype=np.float64)
        offset = np.abs(task_time - time)
        if offset.max() > TIME_TOLERANCE * max(1.0, float(np.abs(time).max())):
            k = int(np.argmax(offset))
            raise MessageProblem(topic, 'task.time[%d]' % k, _text(task_time[k]),
                                 'must equal time[%d] (%r s)' % (k, float(time[k])))
    return n
