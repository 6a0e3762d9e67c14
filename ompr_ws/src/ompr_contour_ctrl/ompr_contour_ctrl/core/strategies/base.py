"""The strategy interface: what a contour control strategy gets each control period and
what it gives back (docs/strategies.md is the user's guide).

A strategy is a class derived from `Strategy`. The controller (ContourController) builds
one per joint reference with a `StrategyContext` (the robot model, the reference, the
validated parameters, the period), runs its optional model-based `check_stability()` at
start-up, and then calls `step(sample, measured, command)` once per control period k:

- `sample` (ReferenceSample): the reference at t = k T: joint position/velocity/
  acceleration, tool position/velocity/acceleration (world), the Frenet frame and the
  curvature (eqs. 29-33), the error Jacobian J_e (eq. 37/43) and its inverse, the heads'
  tool Jacobian, the parallel Jacobian J (eq. 18) and the inverse-dynamics force along the
  reference (eq. 25 plus the actuators), and the pass index of a multi-pass reference;
- `measured` (Measurement): the measured joint positions and velocities and the
  controller's contour error estimate from them (eqs. 37-39: E_q, the tool deviation,
  eps in the Frenet and the world frame; config `estimator`);
- `command` (Command): the servo command of this period, prefilled with pid's (the joint
  reference at the position inputs, no compensation, the heads' speed feedforward, no
  torque feedforward). The strategy writes its fields in place.

Every array is a view the controller reuses from period to period: read it during step(),
copy what must be kept. Units SI, axis order AXIS_NAMES (legs l1..l3 in m, heads psi, phi
in rad), world frame O-XYZ.
"""

import math
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Mapping, Optional

import numpy as np

N_AXES = 5
N_LEGS = 3


class StrategyError(ValueError):
    """A strategy cannot be found, loaded or built (a configuration error: exit 2)."""


class StrategyFault(RuntimeError):
    """A strategy failed while running: raised in step() or gave a non-finite command.

    strategy: its name; step_index: the control period k; reason: what went wrong. The
    controller node turns it into a Fault (code strategy_error) and holds the plant."""

    def __init__(self, strategy, step_index, reason):
        self.strategy, self.step_index, self.reason = str(strategy), int(step_index), reason
        super().__init__('strategy %s failed at step %d: %s' % (strategy, step_index, reason))


@dataclass(frozen=True)
class Parameter:
    """One declared strategy parameter (validated like the built-in gains).

    name: key in the gains file's `strategy_parameters.<strategy>` section; default: its
    value when the file does not set it; description and unit (SI, '1' for none) for the
    docs and error messages; kind: 'float', 'int', 'bool' or 'choice' (one of `choices`);
    minimum / maximum: the inclusive range of a number.
    """

    name: str
    default: Any
    description: str
    unit: str = '1'
    kind: str = 'float'
    minimum: Optional[float] = None
    maximum: Optional[float] = None
    choices: tuple = ()

    def describe(self):
        """One line: name, default, unit, range, description (for docs and --list)."""
        if self.kind == 'choice':
            span = ' (one of %s)' % ', '.join(self.choices)
        elif self.minimum is not None or self.maximum is not None:
            span = ' [%s, %s]' % ('-inf' if self.minimum is None else '%g' % self.minimum,
                                  'inf' if self.maximum is None else '%g' % self.maximum)
        else:
            span = ''
        unit = '' if self.unit in ('', '1') or self.kind in ('bool', 'choice') else \
            ' ' + self.unit
        return '%s = %r%s%s: %s' % (self.name, self.default, unit, span, self.description)


@dataclass
class StrategyContext:
    """What a strategy is built with, once per joint reference.

    name: the strategy's registered name; model: the nominal RobotModel; robot: its
    OmprRobot (robot.parallel.jacobian = J of eq. 18, robot.error_jacobian = J_e,
    robot.dynamics = eqs. 25-27); reference: the JointSamples with their TaskSamples
    (`reference.task`); config: the ControllerConfig (estimator, heads' gain, ...);
    parameters: the strategy's validated parameters (read-only mapping); period: the
    control period T (s); source: the gains file the parameters come from; tables: the
    controller's per-sample tables (ReferenceTables) for strategies that look ahead.
    """

    name: str
    model: Any
    robot: Any
    reference: Any
    config: Any
    parameters: Mapping[str, Any]
    period: float
    source: str = ''
    tables: Any = None

    def __post_init__(self):
        self.parameters = MappingProxyType(dict(self.parameters))


@dataclass
class ReferenceSample:
    """The reference at one control period (views, valid during step()).

    k (step index), time (s) = k T, pass_index (0-based pass of a multi-pass reference);
    joint_position, joint_velocity, joint_acceleration (5,); tool_position, tool_velocity,
    tool_acceleration (3,) world frame; frenet (3, 3) with columns t, n, b (R_F, eq. 33);
    curvature (1/m, 0 on straight parts) and curvature_radius (m, inf there); error_jacobian
    J_e (3, 3): leg length change per tool displacement, heads held (eq. 37/43);
    error_jacobian_inverse (3, 3); head_jacobian (3, 2): tool displacement per head angle;
    parallel_jacobian J (3, 3): Ldot = J r2dot (eq. 18); dynamic_force (3,) N: the legs'
    force along the reference, eq. (25) plus the actuators' rotor inertia and friction.
    """

    k: int = 0
    time: float = 0.0
    pass_index: int = 0
    joint_position: np.ndarray = field(default_factory=lambda: np.zeros(N_AXES))
    joint_velocity: np.ndarray = field(default_factory=lambda: np.zeros(N_AXES))
    joint_acceleration: np.ndarray = field(default_factory=lambda: np.zeros(N_AXES))
    tool_position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    tool_velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    tool_acceleration: np.ndarray = field(default_factory=lambda: np.zeros(3))
    frenet: np.ndarray = field(default_factory=lambda: np.eye(3))
    curvature: float = 0.0
    curvature_radius: float = math.inf
    error_jacobian: np.ndarray = field(default_factory=lambda: np.eye(3))
    error_jacobian_inverse: np.ndarray = field(default_factory=lambda: np.eye(3))
    head_jacobian: np.ndarray = field(default_factory=lambda: np.zeros((3, 2)))
    parallel_jacobian: np.ndarray = field(default_factory=lambda: np.eye(3))
    dynamic_force: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass
class Measurement:
    """The measured joint state of one period and the controller's contour error estimate
    from it (views, valid during step()).

    joint_position, joint_velocity (5,): what the drives measure (m, rad; m/s, rad/s);
    leg_tracking_error (3,) m: E_q = l_ref - l (eq. 37); tracking_error_world (3,) m: the
    tool deviation A - D in the world frame (J_e^-1 E_q with the heads' part, eq. 37);
    error_frenet (3,) m: the contour error vector eps from the tool to the path model in
    (t, n, b) (eq. 39, or the tangent line, config `estimator`); error_world (3,) m: R_F eps.
    """

    joint_position: np.ndarray
    joint_velocity: np.ndarray
    leg_tracking_error: np.ndarray
    tracking_error_world: np.ndarray
    error_frenet: np.ndarray
    error_world: np.ndarray


@dataclass
class Command:
    """The servo command of one period (ompr_msgs/ServoCommand's fields), written in place.

    position_reference (5,) m / rad: the position-loop reference; compensation (5,) m / rad:
    added to it at the position-loop input (eq. 43); velocity_feedforward (5,) m/s, rad/s:
    added to the position loop's output (K_sv of Fig. 7); torque_feedforward (5,) N, N*m:
    added at the current loop as force (Fig. 7); compensation_world (3,) m: the world-frame
    correction behind `compensation` (recorded on /ompr/contour_error; zero if none).
    """

    position_reference: np.ndarray
    compensation: np.ndarray
    velocity_feedforward: np.ndarray
    torque_feedforward: np.ndarray
    compensation_world: np.ndarray


class Strategy:
    """Base class of every contour control strategy (docs/strategies.md).

    Class attributes a strategy sets: `summary` (one line), `citation` (the published
    source, or '' for an original), `parameters` (a tuple of Parameter). The instance gets
    `self.context` (StrategyContext) and `self.parameters` (its validated values).
    """

    summary = ''
    citation = ''
    parameters = ()

    def __init__(self, context: StrategyContext):
        self.context = context
        self.name = context.name
        self.parameters = context.parameters

    def check_stability(self) -> Optional[dict]:
        """The optional model-based check the controller runs at start-up (before the
        first period; ContourController(check_stability=True), the default in the node
        and the batch mode). Raise a ValueError subclass (e.g.
        ompr_contour_ctrl.core.stability.StabilityError) naming the strategy, the
        parameter and the reason to refuse the run; return a small dict (for logs) or
        None. Default: no check."""
        return None

    def reset(self):
        """Back to the state before the first period (the controller calls it on reset)."""

    def step(self, sample: ReferenceSample, measured: Measurement, command: Command):
        """One control period: write the command fields (in place). Raise to fail the run
        (the controller reports a StrategyFault naming the strategy and the step)."""
        raise NotImplementedError('%s.step' % type(self).__name__)

    def run_period(self, controller, k, q_measured, qdot_measured):
        """The whole control period k -> ControlOutput. The default is the controller's
        generic period (sample, estimate, step(), finiteness check); a strategy overrides
        it only to fuse the controller's part with its own (the built-ins' compiled
        kernel) or to wrap it (the learning strategy)."""
        return controller.generic_period(self, k, q_measured, qdot_measured)
