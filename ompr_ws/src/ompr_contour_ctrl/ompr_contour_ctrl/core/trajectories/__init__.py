"""Trajectory library of the OMPR (pure core): paths of eq. (57) and Fig. 4, CSV and
parametric paths on a mirror surface, time scaling, sampled TaskSamples, exact paths.

    from ompr_contour_ctrl.core.trajectories import plan_trajectory
    result = plan_trajectory('spiral')            # eq. (57) spiral, 40 s at 40 ms (A8)
    result.samples                                # TaskSamples (ompr_kinematics.core.samples)
    result.path.nearest(points)                   # exact nearest points (NearestPoint)

See builders.py for the types, parameters and presets, path.py for the exact path.
"""

from ompr_kinematics.core.samples import TaskSamples

from .builders import (PATH_TYPES, SURFACE_PARAMS, TIMING_PARAMS, TIMINGS, ParamSpec,
                       PathParameterError, PathType, Plan, PlanSpec, automatic_duration,
                       build_path, build_trajectory, default_presets_file, load_presets,
                       parse_path_name, path_from_parameters, path_parameters, plan,
                       plan_from_parameters, plan_trajectory, read_waypoints, resolve_spec,
                       sample_count, spec_from_parameters)
from .passes import pass_of_samples, pass_windows, repeat_passes
from .path import NearestPoint, Path

TaskTrajectory = TaskSamples
"""The architecture's name for the sampled task trajectory: the shared TaskSamples."""

__all__ = ['PATH_TYPES', 'SURFACE_PARAMS', 'TIMING_PARAMS', 'TIMINGS', 'NearestPoint',
           'ParamSpec', 'Path', 'PathParameterError', 'PathType', 'Plan', 'PlanSpec',
           'TaskSamples', 'TaskTrajectory', 'automatic_duration', 'build_path',
           'build_trajectory', 'default_presets_file', 'load_presets', 'parse_path_name',
           'pass_of_samples', 'pass_windows', 'path_from_parameters', 'path_parameters', 'plan',
           'plan_from_parameters', 'plan_trajectory', 'read_waypoints', 'repeat_passes',
           'resolve_spec', 'sample_count', 'spec_from_parameters']
