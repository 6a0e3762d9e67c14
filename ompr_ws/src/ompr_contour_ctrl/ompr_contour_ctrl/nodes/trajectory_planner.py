"""trajectory_planner: plans the task-space reference once and publishes it latched.

    ros2 run ompr_contour_ctrl trajectory_planner --ros-args -p path:=spiral
    ros2 run ompr_contour_ctrl trajectory_planner --ros-args -p path:=raster -p pitch:=0.01
    ros2 run ompr_contour_ctrl trajectory_planner --ros-args -p path:=csv:/data/loop.csv

Publishes (reliable, transient local, depth 1, frame "world"):
  /ompr/task_reference  ompr_msgs/TaskReference   the sampled trajectory (eqs. 29-33, 57)
  /ompr/path            nav_msgs/Path             the same samples as poses, for viewers

Parameters (read-only; `ros2 param describe` shows units and ranges):
  path           preset name of config/paths.yaml (line, arc, spiral, raster, concentric,
                 archimedean, ellipse, lissajous, rose), a path type, or csv:FILE (a
                 relative FILE is relative to the node's working directory)
  presets_file   YAML of presets ('' = the package's config/paths.yaml)
  duration, sample_period, time_scaling, ramp_time, timing, speed
  passes, pass_dwell, return_speed   N passes of the path in one reference (duration is
                 that of one pass; the pass windows go into the path parameters)
  surface.type, surface.z0, surface.radius
  the path type's parameters: mirror_diameter, pitch (tool paths), <type>.<name> others
Defaults are the preset's. An invalid parameter is named ("trajectory_planner: error:
parameter 'x': ...") and the node exits with status 2.
"""

import re
import sys
from dataclasses import replace

from rclpy.node import Node

from nav_msgs.msg import Path as PathMsg
from ompr_msgs.msg import TaskReference

from ompr_kinematics.ros.conversions import task_samples_to_msg
from ompr_kinematics.ros.parameter_table import (Param, ParameterTable, ParameterValueError,
                                             declare_table, unknown_parameters)
from ompr_kinematics.ros.node_runner import run_node
from ompr_kinematics.ros.qos import LATCHED

from ompr_contour_ctrl.conversions import path_from_samples
from ompr_contour_ctrl.core.trajectories import (SURFACE_PARAMS, TIMING_PARAMS,
                                                 PathParameterError, automatic_duration,
                                                 build_path, plan, resolve_spec)

NODE_NAME = 'trajectory_planner'
TASK_REFERENCE_TOPIC = '/ompr/task_reference'
PATH_TOPIC = '/ompr/path'


BASE_PARAMETERS = ParameterTable(NODE_NAME, [
    Param('path', 'line', 'Preset of the presets file, path type, or csv:FILE (waypoints x, '
          'y[, z] in m; a relative FILE is relative to the working directory)'),
    Param('presets_file', '', "YAML file of named presets ('' = the package's "
          'config/paths.yaml)'),
])


# the SI unit a ParamSpec description names after a comma ('Radius, m', 'ramp time, s')
_UNIT = re.compile(r', (m/s|rad/s|m|s|rad)\b')


def spec_param(name, spec, default=None):
    """Param of a core ParamSpec (type from its default, range from its bounds, unit from
    its description)."""
    default = spec.default if default is None else default
    if isinstance(spec.default, float) and not isinstance(default, bool):
        default = float(default)
    bounds = None
    if spec.minimum is not None and spec.maximum is not None and \
            isinstance(spec.default, (int, float)) and not isinstance(spec.default, bool):
        bounds = (spec.minimum, spec.maximum)
    unit = _UNIT.search(spec.description)
    return Param(name, default, spec.description, unit=unit.group(1) if unit else '',
                 range=bounds)


def parameter_table(path_type, defaults=None):
    """The planner's parameters for one path type: path, presets_file, duration, the
    type's own (`<type>.<name>`, plain for the shared ones), timing and surface;
    `defaults`: {name: value} of a preset (else the specs' defaults)."""
    defaults = defaults or {}
    params = [spec_param('duration', next(p for p in TIMING_PARAMS if p.name == 'duration'),
                     defaults.get('duration'))]
    params += [spec_param(spec.qualified(path_type.name), spec,
                      defaults.get(spec.qualified(path_type.name)))
               for spec in path_type.params]
    params += [spec_param(spec.name, spec, defaults.get(spec.name))
               for spec in TIMING_PARAMS + SURFACE_PARAMS if spec.name != 'duration']
    return BASE_PARAMETERS.extended(params)


def parameter_names(path_type):
    """Every parameter the planner declares for a path type (parameter_table's names)."""
    return parameter_table(path_type).names


class TrajectoryPlanner(Node):
    """Plans the trajectory given by its parameters and publishes it latched.

    Raises PathParameterError (a ValueError: exit 2 through run_node, which prints it)
    when a parameter is invalid.
    """

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        try:
            self.plan = self._plan_from_parameters()
        except PathParameterError:
            self.destroy_node()
            raise
        self._reference_publisher = self.create_publisher(
            TaskReference, TASK_REFERENCE_TOPIC, LATCHED)
        self._path_publisher = self.create_publisher(PathMsg, PATH_TOPIC, LATCHED)
        # stamp 0 (the default): sim time, the reference exists before the run (bags.md)
        samples = self.plan.samples
        self.task_reference = task_samples_to_msg(samples)
        self.path_message = path_from_samples(samples)
        self._reference_publisher.publish(self.task_reference)
        self._path_publisher.publish(self.path_message)
        spec = self.plan.spec
        passes = '' if spec.passes <= 1 else ' x %d passes (%.6g s in all)' % (
            spec.passes, samples.time[-1] - samples.time[0])
        self.get_logger().info(
            'published %s (%s, %s timing, %s time scaling): %d samples every %g s, '
            'duration %g s%s, length %.6g m, on %s and %s'
            % (samples.path_name, spec.type, spec.timing, self.plan.time_scaling.kind,
               samples.sample_count, spec.sample_period, spec.duration, passes,
               self.plan.path.length, TASK_REFERENCE_TOPIC, PATH_TOPIC))

    # -- parameters ----------------------------------------------------------------------
    def _declare(self, table):
        """declare_table, its ParameterValueError as the planner's PathParameterError."""
        try:
            return declare_table(self, table)
        except ParameterValueError as error:
            raise PathParameterError(error.parameter or 'path', error.reason) from None

    def _plan_from_parameters(self):
        base = self._declare(BASE_PARAMETERS)
        path_name, presets_file = base['path'], base['presets_file'] or None
        defaults = resolve_spec(path_name, presets_file=presets_file)
        path_type = defaults.path_type
        default_values = defaults.node_parameters()
        table = parameter_table(path_type, default_values)
        # everything but duration, whose default depends on the path
        rest = ParameterTable(NODE_NAME, [p for p in table if p.name not in BASE_PARAMETERS
                                          and p.name != 'duration'])
        overrides = self._declare(rest)
        if overrides['surface.type'] != 'paraboloid':
            overrides.pop('surface.radius')
        spec = resolve_spec(path_name, overrides, presets_file=presets_file)
        path = build_path(spec)
        default_duration = spec.duration
        if default_duration is None:
            default_duration = automatic_duration(path.length, spec.speed, spec.sample_period)
        duration = self._declare(ParameterTable(NODE_NAME, [replace(
            table['duration'], default=float(default_duration))]))['duration']
        self._reject_unknown(table.names, path_type.name)
        return plan(replace(spec, duration=float(duration)), path)

    def _reject_unknown(self, declared, type_name):
        overrides = getattr(self, '_parameter_overrides', {}) or {}
        unused = unknown_parameters(overrides, declared)
        if unused:
            raise PathParameterError(unused[0], 'not a parameter of path type %s (its '
                                     'parameters: %s)' % (type_name, ', '.join(sorted(
                                         set(declared) - {'path', 'presets_file'}))))


def main(args=None):
    """Plan, publish, spin until Ctrl-C (exit 0) / SIGTERM (exit 143); an invalid
    parameter exits 2 (node_runner.run_node)."""
    return run_node(TrajectoryPlanner, NODE_NAME, args=args)


if __name__ == '__main__':
    sys.exit(main())
