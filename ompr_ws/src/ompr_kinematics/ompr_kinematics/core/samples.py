"""Sampled trajectories shared by the planner, the inverse solution, the controller and
the plant: plain numpy containers, no ROS.

All arrays share the leading sample axis N; times in s, positions in m (legs) or rad
(heads), vectors in the world frame O-XYZ unless a field says otherwise.
"""

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import yaml

AXIS_NAMES = ('ups1', 'ups2', 'ups3', 'head_psi', 'head_phi')
"""Order of the five axes everywhere: three UPS legs (m), then the two heads (rad)."""


def control_period_ns(rate: float) -> int:
    """The control period T of a control rate, in whole nanoseconds.

    Parameters
    ----------
    rate : float
        Control rate f, Hz (> 0).

    Returns
    -------
    int
        T = 1e9 / f ns. The nodes stamp step k at k T on the integer-nanosecond clock, so
        1e9 / f must be an integer (within 1e-3 ns): ValueError otherwise, e.g. 3000 Hz.
    """
    rate = float(rate)
    if not (math.isfinite(rate) and rate > 0):
        raise ValueError('%r Hz: a control rate must be a positive number' % rate)
    period_ns = int(round(1e9 / rate))
    if abs(period_ns * rate - 1e9) > 1e-3:
        raise ValueError('%g Hz is not a whole number of nanoseconds per period (1e9 / rate '
                         'must be an integer, e.g. 1000, 2000, 500 Hz)' % rate)
    return period_ns


@dataclass
class TaskSamples:
    """Task-space reference of the tool point S, world frame, uniform in time.

    time (N,) s; position, velocity, acceleration (N, 3) m, m/s, m/s^2;
    tangent, normal, binormal (N, 3) unit Frenet vectors (eqs. 30-32);
    curvature_radius (N,) m (+inf on straight segments); surface_normal (N, 3) unit w of
    eq. (3), pointing into the surface. `path_name` and `path_parameters` (a dict, SI
    units) describe the path so that it can be rebuilt exactly.
    """

    time: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    tangent: np.ndarray
    normal: np.ndarray
    binormal: np.ndarray
    curvature_radius: np.ndarray
    surface_normal: np.ndarray
    path_name: str = ''
    path_parameters: dict = field(default_factory=dict)

    @property
    def sample_count(self) -> int:
        return int(self.time.shape[0])

    @property
    def sample_period(self) -> float:
        return float(self.time[1] - self.time[0]) if self.sample_count > 1 else 0.0

    @property
    def duration(self) -> float:
        """time[-1] - time[0], s (0 for no samples): TaskReference.duration."""
        return float(self.time[-1] - self.time[0]) if self.sample_count else 0.0


@dataclass
class JointSamples:
    """Joint-space reference of the five axes (AXIS_NAMES order), uniform in time.

    time (N,) s; position, velocity, acceleration (N, 5) in m, m/s, m/s^2 for the legs and
    rad, rad/s, rad/s^2 for the heads; platform_position (N, 3) m, O2 in the fixed frame
    (r2 of eq. 11); up_length (N,) m, L2 (eq. 13); jacobian_condition (N,) 1, cond(J) of
    eq. (18). `task` is the task reference this was solved from.
    """

    time: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    platform_position: np.ndarray
    up_length: np.ndarray
    jacobian_condition: np.ndarray
    task: Optional[TaskSamples] = None

    @property
    def sample_count(self) -> int:
        return int(self.time.shape[0])


def plain_data(value):
    """numpy scalars/arrays and tuples -> plain Python types (for yaml.safe_dump), e.g. of
    TaskSamples.path_parameters."""
    if isinstance(value, dict):
        return {str(k): plain_data(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain_data(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain_data(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value


def path_parameters_yaml(params) -> str:
    """TaskReference.path_parameters_yaml of a path_parameters dict: YAML with sorted keys
    (the same text for the same parameters, whatever order they were built in), '' for
    none; yaml.safe_load gives back plain_data(params)."""
    if not params:
        return ''
    return yaml.safe_dump(plain_data(params), sort_keys=True, default_flow_style=None)
