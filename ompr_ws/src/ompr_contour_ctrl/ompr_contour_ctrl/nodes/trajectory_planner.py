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
Defaults are the preset's. An invalid parameter logs an error naming it and the node
exits with status 2.
"""

import sys
from dataclasses import replace

import rclpy
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                 ParameterType)
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterException)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import (QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile,
                       QoSReliabilityPolicy)

from nav_msgs.msg import Path as PathMsg
from ompr_msgs.msg import TaskReference

from ompr_contour_ctrl.conversions import path_from_samples, task_reference_from_samples
from ompr_contour_ctrl.core.trajectories import (PATH_TYPES, SURFACE_PARAMS, TIMING_PARAMS,
                                                 PathParameterError, automatic_duration,
                                                 build_path, plan, resolve_spec)

NODE_NAME = 'trajectory_planner'
TASK_REFERENCE_TOPIC = '/ompr/task_reference'
PATH_TOPIC = '/ompr/path'
EXIT_INVALID_PARAMETER = 2
LATCHED_QOS = QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=1,
                         reliability=QoSReliabilityPolicy.RELIABLE,
                         durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
_ROS_OWN_PARAMETERS = {'use_sim_time', 'start_type_description_service'}
_TYPE_NAMES = {float: 'double', int: 'integer', str: 'string', bool: 'bool'}


def parameter_names(path_type):
    """Every parameter the planner declares for a path type (node names: qualified
    `<type>.<name>` for the type's own parameters, plain for the shared ones)."""
    names = ['path', 'presets_file', 'duration']
    names += [spec.qualified(path_type.name) for spec in path_type.params]
    names += [spec.name for spec in TIMING_PARAMS if spec.name != 'duration']
    names += [spec.name for spec in SURFACE_PARAMS]
    return names


def _descriptor(name, spec, description=None):
    """ParameterDescriptor of a core ParamSpec (type from its default, range from bounds)."""
    default = spec.default
    kwargs = {'name': name, 'description': description or spec.description, 'read_only': True}
    if isinstance(default, bool):
        kwargs['type'] = ParameterType.PARAMETER_BOOL
    elif isinstance(default, int):
        kwargs['type'] = ParameterType.PARAMETER_INTEGER
        if spec.minimum is not None and spec.maximum is not None:
            kwargs['integer_range'] = [IntegerRange(
                from_value=int(spec.minimum), to_value=int(spec.maximum), step=1)]
    elif isinstance(default, float):
        kwargs['type'] = ParameterType.PARAMETER_DOUBLE
        if spec.minimum is not None and spec.maximum is not None:
            kwargs['floating_point_range'] = [FloatingPointRange(
                from_value=float(spec.minimum), to_value=float(spec.maximum), step=0.0)]
    else:
        kwargs['type'] = ParameterType.PARAMETER_STRING
    return ParameterDescriptor(**kwargs)


class TrajectoryPlanner(Node):
    """Plans the trajectory given by its parameters and publishes it latched.

    Raises PathParameterError (after logging it) when a parameter is invalid.
    """

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        try:
            self.plan = self._plan_from_parameters()
        except PathParameterError as error:
            self.get_logger().error('invalid %s' % error)
            self.destroy_node()
            raise
        self._reference_publisher = self.create_publisher(
            TaskReference, TASK_REFERENCE_TOPIC, LATCHED_QOS)
        self._path_publisher = self.create_publisher(PathMsg, PATH_TOPIC, LATCHED_QOS)
        # stamp 0 (the default): sim time, the reference exists before the run (bags.md)
        samples = self.plan.samples
        self.task_reference = task_reference_from_samples(samples)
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
    def _override(self, name):
        parameter = (getattr(self, '_parameter_overrides', None) or {}).get(name)
        return None if parameter is None else parameter.value

    def _declare(self, name, default, descriptor):
        try:
            return self.declare_parameter(name, default, descriptor).value
        except InvalidParameterValueException as error:
            ranges = descriptor.floating_point_range or descriptor.integer_range
            if ranges:
                reason = '%r is outside the allowed range [%g, %g]' % (
                    self._override(name), ranges[0].from_value, ranges[0].to_value)
            else:
                reason = str(error)
            raise PathParameterError(name, reason) from None
        except InvalidParameterTypeException:
            value = self._override(name)
            hint = ' (write %r for a double)' % float(value) if isinstance(value, int) \
                and isinstance(default, float) and not isinstance(value, bool) else ''
            raise PathParameterError(name, 'must be a %s, got %s %r%s' % (
                _TYPE_NAMES.get(type(default), type(default).__name__),
                _TYPE_NAMES.get(type(value), type(value).__name__), value, hint)) from None
        except ParameterException as error:
            raise PathParameterError(name, str(error)) from None

    def _plan_from_parameters(self):
        string_type = ParameterType.PARAMETER_STRING
        known = ', '.join(sorted(set(PATH_TYPES) - {'csv'}))
        path_name = self._declare('path', 'line', ParameterDescriptor(
            name='path', type=string_type, read_only=True,
            description='Preset of the presets file, path type, or csv:FILE (waypoints x, y[, z] '
                        'in m)',
            additional_constraints='a preset name, one of %s, or csv:FILE' % known))
        presets_file = self._declare('presets_file', '', ParameterDescriptor(
            name='presets_file', type=string_type, read_only=True,
            description="YAML file of named presets ('' = the package's config/paths.yaml)"))
        presets_file = presets_file or None
        defaults = resolve_spec(path_name, presets_file=presets_file)
        default_values = defaults.node_parameters()
        path_type = defaults.path_type
        overrides = {}
        specs = [(spec.qualified(path_type.name), spec) for spec in path_type.params]
        specs += [(spec.name, spec) for spec in TIMING_PARAMS if spec.name != 'duration']
        surface_specs = [(spec.name, spec) for spec in SURFACE_PARAMS]
        for name, spec in specs + surface_specs:
            default = default_values.get(name, spec.default)
            if isinstance(spec.default, float):
                default = float(default)
            overrides[name] = self._declare(name, default, _descriptor(name, spec))
        if overrides['surface.type'] != 'paraboloid':
            overrides.pop('surface.radius')
        spec = resolve_spec(path_name, overrides, presets_file=presets_file)
        path = build_path(spec)
        duration_spec = next(p for p in TIMING_PARAMS if p.name == 'duration')
        default_duration = spec.duration
        if default_duration is None:
            default_duration = automatic_duration(path.length, spec.speed, spec.sample_period)
        duration = self._declare('duration', float(default_duration),
                                 _descriptor('duration', duration_spec))
        self._reject_unknown(parameter_names(path_type), path_type.name)
        return plan(replace(spec, duration=float(duration)), path)

    def _reject_unknown(self, declared, type_name):
        overrides = getattr(self, '_parameter_overrides', {}) or {}
        unused = sorted(set(overrides) - set(declared) - _ROS_OWN_PARAMETERS)
        if unused:
            raise PathParameterError(unused[0], 'not a parameter of path type %s (its '
                                     'parameters: %s)' % (type_name, ', '.join(sorted(
                                         set(declared) - {'path', 'presets_file'}))))


def main(args=None):
    """Plan, publish, spin until Ctrl-C / SIGTERM (exit 0); invalid parameters exit 2."""
    rclpy.init(args=args)
    node = None
    try:
        executor = SingleThreadedExecutor()
        node = TrajectoryPlanner()
        executor.add_node(node)
        executor.spin()
    except PathParameterError:
        return EXIT_INVALID_PARAMETER           # already logged by the node
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        # SIGINT / SIGTERM shut the context down while the node was starting (rclpy then
        # fails to create entities or wait sets): that is a clean stop too.
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
