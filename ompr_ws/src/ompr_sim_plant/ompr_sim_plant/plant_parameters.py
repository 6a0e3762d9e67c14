"""The parameters of node `servo_plant` (one table: name, default, descriptor) and their
conversion to the core's PlantOptions. No rclpy: prepare_run and the catalog read the
table without starting a node; nodes/servo_plant.py declares it.
"""

from ompr_kinematics.core.robot_model import AXIS_NAMES
from ompr_kinematics.ros.parameter_table import Param, ParameterTable
from ompr_kinematics.ros.writer_guard import POLICIES

from .core.plant_io import PlantOptions

NODE_NAME = 'servo_plant'
_AXES = ', '.join(AXIS_NAMES)


def _per_axis(name, default, description, unit, lo, hi):
    """A 5-value parameter, one value per axis in AXIS_NAMES order."""
    return Param(name, [float(default)] * len(AXIS_NAMES),
                 '%s (5 values: %s)' % (description, _AXES), unit=unit, length=len(AXIS_NAMES),
                 range=(lo, hi))


# The node's parameters (declared at once; prepare_run checks parameter files against
# the table before any node starts; ompr_experiments.cli.catalog lists it).
PARAMETERS = ParameterTable(NODE_NAME, [
    Param('robot_file', '', 'Robot description YAML (empty: the ompr_kinematics default)'),
    Param('mode', 'lockstep', "'lockstep' (wait for the command of every step: "
          "deterministic) or 'realtime' (wall-clock period, latest command)",
          choices=('lockstep', 'realtime')),
    Param('control_rate', 1000.0, 'Command/state exchange rate (a whole number of ns per '
          'period)', unit='Hz', range=(1.0, 20000.0)),
    Param('inner_steps', 5, 'Inner integration steps per control period', range=(1, 200)),
    Param('dynamics_interval', 1, 'Evaluate the leg-space dynamics every this many periods',
          range=(1, 100)),
    Param('command_timeout', 5.0, 'Lock-step: wall time to wait for the command of a step '
          'before the plant brakes, raises a fault and exits 1', unit='s',
          range=(0.001, 3600.0)),
    Param('startup_timeout', 60.0, 'Wall time to wait for the joint reference and the '
          'subscribers, and for the answer to state 0 (0: forever)', unit='s',
          range=(0.0, 86400.0)),
    Param('republish_period', 0.1, 'Republish a state that waits for its command this '
          'often (wall)', unit='s', range=(0.001, 60.0)),
    Param('expected_subscribers', 1, 'Subscribers of /joint_states to wait for before '
          'state 0', range=(0, 100)),
    Param('settle_time', 0.5, 'Sim time simulated after the last reference sample',
          unit='s', range=(0.0, 3600.0)),
    Param('stale_command_limit', 0.02, 'Real time: a latest command older than this (sim '
          'time) makes the plant hold, which stops the run (Fault realtime_hold, exit 1)',
          unit='s', range=(0.0, 60.0)),
    Param('deadline_miss_limit', 0.05, "Real time: the largest share of the run's control "
          'periods whose command may come late (older than the step) or not at all; one '
          'more stops the run (Fault deadline_misses, exit 1)', range=(0.0, 1.0)),
    Param('brake_time', 2.0, 'On a fault: sim time at most to brake to rest', unit='s',
          range=(0.0, 60.0)),
    Param('diagnostics_period', 1.0, 'Publish /diagnostics this often (wall)', unit='s',
          range=(0.01, 3600.0)),
    Param('seed', 0, 'Seed of every random draw of the plant', range=(0, 2 ** 31 - 1)),
    Param('foreign_writers', 'reject', 'A second publisher on /ompr/servo_command or '
          "/ompr/joint_reference: 'reject' (drop and count its messages, warn once) or "
          "'fault' (the same, and brake and stop the run)", choices=POLICIES),
    Param('mass_scale', 1.0, 'Plant / nominal masses and inertias (mismatch)',
          range=(0.1, 10.0)),
    Param('mismatch_std', 0.0, 'Random (seeded) relative spread of mass and friction',
          range=(0.0, 0.49)),
    _per_axis('encoder_resolution', 0.0, 'Encoder count; 0: no quantisation',
              'm (legs) / rad (heads)', 0.0, 1.0),
    _per_axis('position_noise_std', 0.0, 'Measured position noise (white Gaussian)',
              'm / rad', 0.0, 1.0),
    _per_axis('velocity_noise_std', 0.0, 'Measured velocity noise', 'm/s / rad/s', 0.0, 10.0),
    _per_axis('disturbance_force', 0.0, 'Constant load disturbance', 'N (legs) / N*m (heads)',
              -1e6, 1e6),
    _per_axis('disturbance_std', 0.0, 'Random load disturbance per period', 'N / N*m',
              0.0, 1e6),
    _per_axis('disturbance_amplitude', 0.0, 'Sinusoidal load disturbance amplitude',
              'N / N*m', 0.0, 1e6),
    _per_axis('disturbance_frequency', 0.0, 'Sinusoidal load disturbance frequency', 'Hz',
              0.0, 1e4),
    _per_axis('friction_scale', 1.0, 'Plant / nominal Coulomb and viscous friction', '',
              0.0, 10.0),
    _per_axis('friction_velocity', 1e-3, 'Coulomb friction regularisation F_c tanh(v / v_s)',
              'm/s / rad/s', 1e-9, 1.0),
    # fidelity (the prototype profile, docs/assumptions.md P17, P18)
    _per_axis('transmission_stiffness', 0.0, 'Stiffness of the transmission after the motor '
              'encoder; 0: rigid', 'N/m (legs) / N*m/rad (heads)', 0.0, 1e12),
    Param('command_latency', 0, 'Control periods between a command and the drives applying '
          'it (fieldbus and drive cycle; lock-step too)', range=(0, 1000)),
])
PARAMETER_NAMES = PARAMETERS.names
_ARRAY_OPTIONS = tuple(p.name for p in PARAMETERS if p.length)


def plant_options(values, control_period):
    """The core's PlantOptions of the node's parameter values.

    Parameters
    ----------
    values : dict
        {name: value} of PARAMETERS (as `declare_table` returns them).
    control_period : float
        The control period T, s (a whole number of ns).

    Returns
    -------
    PlantOptions
    """
    return PlantOptions(
        control_period=control_period, inner_steps=values['inner_steps'], seed=values['seed'],
        dynamics_interval=values['dynamics_interval'],
        mass_scale=values['mass_scale'], mismatch_std=values['mismatch_std'],
        command_latency=values['command_latency'],
        **{name: list(values[name]) for name in _ARRAY_OPTIONS})
