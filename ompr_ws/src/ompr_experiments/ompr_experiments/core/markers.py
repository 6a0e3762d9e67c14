"""The viewer scene of a run: the robot, the paths and the contour error as
visualization_msgs/MarkerArray fields in the world frame, for Foxglove and RViz.

Pure core (no rclpy, no message package): `Marker` objects with the fields of
visualization_msgs/msg/Marker, encoded to CDR by core.marker_cdr (batch bags, `bag_tool
annotate` and the marker_publisher node alike; `Marker.fields()` gives the nested dicts of
core.message_codec, the reference encoder). Every geometric point comes from the robot
model's kinematics (ompr_kinematics.core): `OmprRobot.forward` for the UP chain, the wrist
and the tool, `ParallelModule.inverse` at the platform position it found for the hinge
points, and eq. (1) (`frames.fixed_to_world`) into the world frame.

One MarkerArray per drawn joint state (`RobotScene.draw`), every marker stamped with that
state's stamp, frame `world` (Z down, docs/architecture.md):

  ns fixed_platform   id 0  TRIANGLE_LIST  the fixed hinges U1..U3
  ns moving_platform  id 0  TRIANGLE_LIST  the platform hinges O2 + R_p u_i
  ns legs             id 1..3  LINE_LIST   two points: fixed hinge U_i, platform hinge
  ns hinges           id 0  SPHERE_LIST    the six hinges, O1, O2 and O3
  ns up_chain         id 0  LINE_STRIP     O1 -> O2 -> O3 (UP chain, then d1 along e_L)
  ns wrist_arm        id 0  LINE_STRIP     O3 -> O4 (arm d2)
  ns spindle          id 0  ARROW          O4 -> S (tool length, along w)
  ns reference_path   id 0  LINE_STRIP     the task reference positions
  ns tool_trace       id 0  LINE_STRIP     the tool point S of the drawn states so far, each
                                           point coloured by the contour error of its step
  ns contour_error    id 0  ARROW          S -> S + error_gain * error_world (towards the path)
  ns legend           id 0  TEXT_VIEW_FACING  the error, the gain and the colour scale

The states drawn are one per viewer period of sim time (`rate`, default 30 Hz): the first
state whose stamp reaches each multiple of the period (`RobotScene.due`). The whole scene
is in every array (no marker relies on an earlier one), so a viewer that seeks in a bag
shows it complete. The trace and the reference path are decimated to at most
`trace_points` / `path_points` points (every second point dropped when the trace is full).

Colour scale (`error_color`): piecewise linear through blue, cyan, green, yellow and red
at 0, 1/4, 1/2, 3/4 and 1 of `color_range`; larger errors stay red.
"""

import dataclasses
import math
from typing import Optional

import numpy as np

from ompr_contour_ctrl.core.reference_interpolation import QuinticReference
from ompr_kinematics.core.frames import fixed_to_world

MARKER_TOPIC = '/ompr/markers'
VELOCITY_ERROR_TOPIC = '/ompr/velocity_error'
MARKER_TYPE = 'visualization_msgs/msg/MarkerArray'
VELOCITY_ERROR_TYPE = 'geometry_msgs/msg/Vector3Stamped'
FRAME_ID = 'world'
NS = 1_000_000_000

# visualization_msgs/Marker constants
ARROW, LINE_STRIP, LINE_LIST, SPHERE_LIST, TEXT_VIEW_FACING, TRIANGLE_LIST = 0, 4, 5, 7, 9, 11
ADD = 0
LEG_IDS = (1, 2, 3)

COLOR_STOPS = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 1.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0],
                        [1.0, 0.0, 0.0]])

_GREY = (0.55, 0.55, 0.6, 0.8)
_STEEL = (0.7, 0.72, 0.78, 0.9)
_LEG = (0.95, 0.55, 0.1, 1.0)
_UP = (0.3, 0.6, 0.95, 1.0)
_HINGE = (0.15, 0.15, 0.15, 1.0)
_ARM = (0.25, 0.8, 0.45, 1.0)
_SPINDLE = (0.85, 0.2, 0.6, 1.0)
_PATH = (1.0, 1.0, 1.0, 0.9)
_TEXT = (1.0, 1.0, 1.0, 1.0)


@dataclasses.dataclass(frozen=True)
class MarkerOptions:
    """What the scene draws and how often.

    rate: Hz of sim time between drawn states; error_gain: magnification of the contour
    error arrow (1); color_range: contour error (m) at the red end of the colour scale;
    trace_points / path_points: most points of the tool trace / the reference path.
    """

    rate: float = 30.0
    error_gain: float = 1000.0
    color_range: float = 0.25e-3
    trace_points: int = 500
    path_points: int = 500

    def __post_init__(self):
        checks = (('rate', self.rate, 0.0, 1e6), ('error_gain', self.error_gain, 0.0, 1e9),
                  ('color_range', self.color_range, 0.0, 10.0))
        for name, value, low, high in checks:
            if not (isinstance(value, (int, float)) and math.isfinite(value)
                    and low < value <= high):
                raise ValueError('marker option %s must be in (%g, %g], got %r'
                                 % (name, low, high, value))
        for name in ('trace_points', 'path_points'):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 2):
                raise ValueError('marker option %s must be an integer >= 2, got %r'
                                 % (name, value))

    @property
    def period_ns(self):
        """The viewer period in ns (sim time)."""
        return max(1, int(round(NS / self.rate)))


OPTION_NAMES = ('rate', 'error_gain', 'color_range', 'trace_points', 'path_points')


def options_from_parameters(parameters):
    """MarkerOptions of the marker_publisher's parameters (a dict; other keys ignored,
    missing ones default). ValueError naming a bad value."""
    return MarkerOptions(**{k: parameters[k] for k in OPTION_NAMES if k in parameters})


def error_color(magnitude, color_range):
    """RGB (N, 3) in [0, 1] of contour error magnitudes (m): piecewise linear through
    COLOR_STOPS over [0, color_range], clipped at both ends."""
    x = np.clip(np.asarray(magnitude, float) / float(color_range), 0.0, 1.0) * 4.0
    i = np.minimum(np.floor(x).astype(int), 3)
    s = (x - i)[..., None]
    return COLOR_STOPS[i] * (1.0 - s) + COLOR_STOPS[i + 1] * s


def _stamp(stamp_ns):
    return {'sec': int(stamp_ns // NS), 'nanosec': int(stamp_ns % NS)}


def _xyz(p):
    return {'x': float(p[0]), 'y': float(p[1]), 'z': float(p[2])}


def _rgba(c):
    return {'r': float(c[0]), 'g': float(c[1]), 'b': float(c[2]), 'a': float(c[3])}


@dataclasses.dataclass
class Marker:
    """One visualization_msgs/Marker of the scene: frame world, ADD, no lifetime (shown
    until the next array replaces it), orientation identity. `points` (M, 3) m world,
    `colors` (M, 4) RGBA per point or empty; `position` of the pose (the text's anchor)."""

    stamp_ns: int
    ns: str
    id: int
    type: int
    points: np.ndarray
    color: tuple = _GREY
    scale: tuple = (1.0, 1.0, 1.0)
    colors: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 4)))
    text: str = ''
    position: tuple = (0.0, 0.0, 0.0)
    frame_id: str = FRAME_ID
    action: int = ADD
    orientation: tuple = (0.0, 0.0, 0.0, 1.0)
    frame_locked: bool = False

    def fields(self):
        """The message fields as nested dicts (core.message_codec.encode's input)."""
        return {
            'header': {'stamp': _stamp(self.stamp_ns), 'frame_id': self.frame_id},
            'ns': self.ns, 'id': int(self.id), 'type': int(self.type),
            'action': int(self.action),
            'pose': {'position': _xyz(self.position),
                     'orientation': dict(zip('xyzw', map(float, self.orientation)))},
            'scale': _xyz(self.scale), 'color': _rgba(self.color),
            'lifetime': {'sec': 0, 'nanosec': 0}, 'frame_locked': bool(self.frame_locked),
            'points': [_xyz(p) for p in np.asarray(self.points, float).reshape(-1, 3)],
            'colors': [_rgba(c) for c in np.asarray(self.colors, float).reshape(-1, 4)],
            'texture_resource': '',
            'texture': {'header': {'stamp': {'sec': 0, 'nanosec': 0}, 'frame_id': ''},
                        'format': '', 'data': b''},
            'uv_coordinates': [], 'text': self.text, 'mesh_resource': '',
            'mesh_file': {'filename': '', 'data': b''}, 'mesh_use_embedded_materials': False,
        }


def marker(stamp_ns, ns, marker_id, kind, points=(), color=_GREY, scale=(1.0, 1.0, 1.0),
           colors=None, text='', position=(0.0, 0.0, 0.0)):
    """A Marker of the scene (see Marker)."""
    return Marker(stamp_ns=int(stamp_ns), ns=ns, id=int(marker_id), type=int(kind),
                  points=np.asarray(points, float).reshape(-1, 3), color=tuple(color),
                  scale=tuple(scale),
                  colors=np.zeros((0, 4)) if colors is None else np.asarray(colors, float),
                  text=text, position=tuple(float(v) for v in position))


def _decimate(points, limit):
    """At most `limit` rows of `points`, evenly spaced, first and last kept."""
    points = np.asarray(points, float)
    if points.shape[0] <= limit:
        return points
    return points[np.unique(np.linspace(0, points.shape[0] - 1, limit).round().astype(int))]


@dataclasses.dataclass
class RobotGeometry:
    """The points the scene draws for one joint state, m, world frame."""

    fixed_hinges: np.ndarray       # (3, 3) U_i
    platform_hinges: np.ndarray    # (3, 3) O2 + R_p u_i
    O1: np.ndarray
    O2: np.ndarray
    O3: np.ndarray
    O4: np.ndarray
    tool: np.ndarray               # S
    leg_lengths: np.ndarray        # (3,) |platform hinge - fixed hinge| of the model (eq. 12)


def robot_geometry(robot, q) -> RobotGeometry:
    """The drawn points of joint positions `q` (5,) in AXIS_NAMES order (m, rad).

    The platform position r2 comes from the parallel forward kinematics inside
    `robot.forward` (Newton on eq. 12); the hinges from `robot.parallel.inverse(r2)`:
    U_i (fixed frame) and r2 + R_p u_i (eq. 11), both taken to the world by eq. (1).
    """
    pose = robot.forward(np.asarray(q, float))
    r2 = np.asarray(pose.platform_position, float)
    parallel = robot.parallel.inverse(r2)
    fixed = fixed_to_world(robot.parallel.U, robot.model)
    platform = fixed_to_world(r2 + parallel.hinge_vectors, robot.model)
    return RobotGeometry(
        fixed_hinges=fixed, platform_hinges=platform,
        O1=fixed_to_world(np.zeros(3), robot.model), O2=fixed_to_world(r2, robot.model),
        O3=np.asarray(pose.O3, float), O4=np.asarray(pose.O4, float),
        tool=np.asarray(pose.position, float), leg_lengths=np.asarray(parallel.legs, float))


class RobotScene:
    """The markers of a run, state by state (module docstring).

    `robot`: an ompr_kinematics.core.robot.OmprRobot. `set_task(task)` gives the reference
    (TaskSamples: the drawn path and the reference velocity of `velocity_error`).
    Call `due(stamp_ns)` for every joint state in stamp order and `draw(...)` for those
    due; `draw` adds the state's tool point to the trace when its contour error is known.
    """

    def __init__(self, robot, options: Optional[MarkerOptions] = None, task=None):
        self.robot = robot
        self.options = options or MarkerOptions()
        self._period_ns = self.options.period_ns
        self._last_tick = None
        self._trace_points = []
        self._trace_errors = []
        self._trace_stride = 1
        self._drawn_with_error = 0
        self.path = np.zeros((0, 3))
        self._reference = None
        if task is not None:
            self.set_task(task)

    def set_task(self, task):
        """The task reference (TaskSamples) of the run."""
        self.path = _decimate(task.position, self.options.path_points)
        self._reference = None
        if task.sample_count >= 2:
            self._reference = QuinticReference(task.time, task.position, task.velocity,
                                               task.acceleration)

    @property
    def has_task(self):
        return self._reference is not None

    def is_due(self, stamp_ns):
        """Whether a state stamped `stamp_ns` would be due (nothing recorded)."""
        return self._last_tick is None or int(stamp_ns) // self._period_ns > self._last_tick

    def due(self, stamp_ns):
        """True for the first state at or after each multiple of the viewer period (that
        period is then taken: later states of it are not due)."""
        if not self.is_due(stamp_ns):
            return False
        self._last_tick = int(stamp_ns) // self._period_ns
        return True

    def velocity_error(self, stamp_ns, q, qdot):
        """dS/dt of the joint state (robot.tool_velocity) minus the reference velocity at
        the same time, m/s world; None before set_task."""
        if self._reference is None:
            return None
        velocity = np.asarray(self.robot.tool_velocity(np.asarray(q, float),
                                                       np.asarray(qdot, float)).velocity)
        _, reference, _ = self._reference.evaluate(stamp_ns / NS)
        return velocity - reference

    @property
    def trace(self):
        """(points (M, 3) m world, contour error magnitudes (M,) m) of the trace."""
        return (np.array(self._trace_points).reshape(-1, 3),
                np.array(self._trace_errors, dtype=float))

    def _add_trace(self, point, magnitude):
        self._drawn_with_error += 1
        if (self._drawn_with_error - 1) % self._trace_stride:
            return
        self._trace_points.append(np.asarray(point, float))
        self._trace_errors.append(float(magnitude))
        if len(self._trace_points) > self.options.trace_points:
            self._trace_points = self._trace_points[::2]
            self._trace_errors = self._trace_errors[::2]
            self._trace_stride *= 2

    def draw(self, stamp_ns, q, error_world=None, error_magnitude=None):
        """The markers (list of Marker) of the joint state `q` (5,) stamped
        `stamp_ns`; `error_world` (3,) m and `error_magnitude` m: the contour error of that
        step (ompr_msgs/ContourError: from the tool towards the path), None if unknown."""
        g = robot_geometry(self.robot, q)
        has_error = error_world is not None and error_magnitude is not None and \
            np.all(np.isfinite(error_world)) and math.isfinite(error_magnitude)
        if has_error:
            self._add_trace(g.tool, error_magnitude)
        s = stamp_ns
        markers = [
            marker(s, 'fixed_platform', 0, TRIANGLE_LIST, g.fixed_hinges, _GREY),
            marker(s, 'moving_platform', 0, TRIANGLE_LIST, g.platform_hinges, _STEEL),
        ]
        for leg, marker_id in enumerate(LEG_IDS):
            markers.append(marker(s, 'legs', marker_id, LINE_LIST,
                                  [g.fixed_hinges[leg], g.platform_hinges[leg]], _LEG,
                                  (0.02, 0.0, 0.0)))
        hinges = np.vstack([g.fixed_hinges, g.platform_hinges, g.O1, g.O2, g.O3])
        markers += [
            marker(s, 'hinges', 0, SPHERE_LIST, hinges, _HINGE, (0.035, 0.035, 0.035)),
            marker(s, 'up_chain', 0, LINE_STRIP, [g.O1, g.O2, g.O3], _UP, (0.03, 0.0, 0.0)),
            marker(s, 'wrist_arm', 0, LINE_STRIP, [g.O3, g.O4], _ARM, (0.025, 0.0, 0.0)),
            marker(s, 'spindle', 0, ARROW, [g.O4, g.tool], _SPINDLE, (0.03, 0.045, 0.03)),
        ]
        if self.path.shape[0] >= 2:
            markers.append(marker(s, 'reference_path', 0, LINE_STRIP, self.path, _PATH,
                                  (0.002, 0.0, 0.0)))
        points, errors = self.trace
        if points.shape[0] >= 2:
            rgb = error_color(errors, self.options.color_range)
            colors = np.hstack([rgb, np.ones((len(rgb), 1))])
            markers.append(marker(s, 'tool_trace', 0, LINE_STRIP, points, (1.0, 1.0, 1.0, 1.0),
                                  (0.003, 0.0, 0.0), colors=colors))
        text = 'contour error: unknown'
        if has_error:
            tip = g.tool + self.options.error_gain * np.asarray(error_world, float)
            color = tuple(error_color(error_magnitude, self.options.color_range)) + (1.0,)
            markers.append(marker(s, 'contour_error', 0, ARROW, [g.tool, tip], color,
                                  (0.004, 0.010, 0.010)))
            text = 'contour error %.4f mm' % (error_magnitude * 1e3)
        text += ' (arrow x%g); trace colour 0 (blue) .. %.3g mm (red)' % (
            self.options.error_gain, self.options.color_range * 1e3)
        markers.append(marker(s, 'legend', 0, TEXT_VIEW_FACING, [], _TEXT, (0.0, 0.0, 0.025),
                              text=text, position=g.tool + np.array([0.0, 0.0, -0.12])))
        return markers


def marker_array_fields(markers):
    """visualization_msgs/MarkerArray fields (nested dicts) of a list of Markers."""
    return {'markers': [m.fields() for m in markers]}


def vector3_stamped(stamp_ns, vector):
    """geometry_msgs/Vector3Stamped fields (frame world)."""
    return {'header': {'stamp': _stamp(stamp_ns), 'frame_id': FRAME_ID},
            'vector': _xyz(vector)}


def draw_run(robot, stamps_ns, position, velocity, error_stamps_ns, error_world,
             error_magnitude, task, options: Optional[MarkerOptions] = None):
    """The scene of a recorded run, state by state: yields (k, stamp_ns, markers,
    velocity_error or None) for every drawn joint state k (one per viewer period).

    `stamps_ns` (K,) int ns of the joint states (in order), `position`, `velocity` (K, 5)
    in AXIS_NAMES order; `error_stamps_ns` (E,), `error_world` (E, 3) m and
    `error_magnitude` (E,) m: the recorded contour errors, matched to the states by stamp.
    """
    scene = RobotScene(robot, options, task)
    errors = {int(s): i for i, s in enumerate(np.asarray(error_stamps_ns, dtype=np.int64))}
    for k, stamp in enumerate(np.asarray(stamps_ns, dtype=np.int64).tolist()):
        if not scene.due(stamp):
            continue
        i = errors.get(stamp)
        world, magnitude = (None, None) if i is None else (error_world[i],
                                                            float(error_magnitude[i]))
        markers = scene.draw(stamp, position[k], world, magnitude)
        yield k, stamp, markers, scene.velocity_error(stamp, position[k], velocity[k])
