"""The recorded signals of one run as plain arrays, whether read from a bag or produced by
the batch mode, so that the metrics and plots are the same code for both.

Times in s (sim time, k * T); joints in AXIS_NAMES order (m / rad, m/s / rad/s,
N / N*m); tool signals in the world frame (m, m/s); commands as sent per step.
"""

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ompr_kinematics.core.samples import JointSamples, TaskSamples


@dataclass
class RunData:
    """One run. `run` holds the run description (strategy, path, seed, control_rate, ...)."""

    run: dict
    task: TaskSamples
    joints: Optional[JointSamples]
    time: np.ndarray                   # (K,) s, plant states
    position: np.ndarray               # (K, 5) measured
    velocity: np.ndarray               # (K, 5) measured
    effort: np.ndarray                 # (K, 5) driving forces / head torques
    tool_time: np.ndarray              # (K,) s
    tool_position: np.ndarray          # (K, 3) true tool point S, world
    tool_velocity: np.ndarray          # (K, 3) true tool velocity, world
    command_time: np.ndarray = field(default_factory=lambda: np.zeros(0))
    position_reference: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))
    compensation: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))
    velocity_feedforward: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))
    torque_feedforward: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))
    error_time: np.ndarray = field(default_factory=lambda: np.zeros(0))
    error_world: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    error_magnitude: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # messages of the bag left out: {topic: {'undecodable': n, 'invalid': n}} (bag_reader)
    skipped: dict = field(default_factory=dict)

    @property
    def strategy(self):
        return self.run.get('strategy', '')

    @property
    def path(self):
        return self.run.get('path', self.task.path_name)
