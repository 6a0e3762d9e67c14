"""The prototype's plant options: the elastic transmission after the motor encoder (P17)
and the command latency (P18), checked against computations that do not share the
plant's code (the statics of ompr_kinematics.dynamics, OmprRobot's forward kinematics,
a second plant fed the delayed commands)."""

import numpy as np
import pytest

from ompr_kinematics.core.robot import OmprRobot
from ompr_kinematics.core.samples import TaskSamples
from ompr_sim_plant.core.plant import PlantCommand, PlantOptions, ServoPlant

STIFFNESS = [3.0e7, 3.0e7, 3.0e7, 1.0e5, 1.0e5]      # N/m, N*m/rad


@pytest.fixture(scope='module')
def machine(model):
    return OmprRobot(model)


def _poses(machine, points):
    n = len(points)
    ez = np.tile([0.0, 0.0, 1.0], (n, 1))
    task = TaskSamples(time=np.arange(n, dtype=float), position=np.array(points, dtype=float),
                       velocity=np.zeros((n, 3)), acceleration=np.zeros((n, 3)),
                       tangent=np.tile([1.0, 0.0, 0.0], (n, 1)),
                       normal=np.tile([0.0, 1.0, 0.0], (n, 1)), binormal=ez,
                       curvature_radius=np.full(n, np.inf), surface_normal=ez)
    joints = machine.inverse_solution(task)
    return joints.position, joints.platform_position


def _hold(plant, q, seconds):
    state = None
    for _ in range(int(round(seconds / plant.T))):
        state = plant.step(PlantCommand(position_reference=q.copy()))
    return state


def test_static_deflection_is_the_statics_over_the_stiffness(model, machine):
    """At rest away from the calibration pose (the tool at the mirror centre, w = +Z), each
    axis is shorter by (F - F_cal) / k: F the static leg forces G_q of eq. (25) at the pose
    plus a constant load on the heads, F_cal the legs' G_q at the centre pose; the tool is
    the forward kinematics of those axes."""
    q, r2 = _poses(machine, [[0.0, 0.0, 1.097], [0.15, -0.12, 1.097]])
    G = machine.dynamics.static_leg_forces(r2)
    head_load = np.array([0.0, 0.0, 0.0, 1.5, -2.0])             # N*m, held by the heads
    options = PlantOptions(transmission_stiffness=STIFFNESS, disturbance_force=head_load)
    plant = ServoPlant(model, options)
    assert np.allclose(plant.calibration_effort, np.r_[G[0], 0.0, 0.0], rtol=1e-12)
    plant.reset(q[1])
    state = _hold(plant, q[1], 1.5)
    expected_force = np.r_[G[1], head_load[3:]]
    assert np.allclose(state.effort, expected_force, rtol=1e-6, atol=1e-6)
    deflection = (expected_force - np.r_[G[0], 0.0, 0.0]) / np.array(STIFFNESS)
    assert np.max(np.abs(state.true_position - q[1])) < 1e-9      # the encoders hold q
    assert np.allclose(state.load_position, q[1] - deflection, rtol=0, atol=1e-12)
    assert np.abs(deflection[:3]).max() > 1e-6                     # microns, not nothing
    pose = machine.forward(q[1] - deflection)
    assert np.allclose(state.tool_position, pose.position, rtol=0, atol=1e-12)
    rigid = machine.forward(q[1]).position
    assert np.linalg.norm(state.tool_position - rigid) > 1e-6
    # at the calibration pose, at rest, the rigid and the elastic machine agree
    centre = ServoPlant(model, PlantOptions(transmission_stiffness=STIFFNESS))
    at_rest = centre.reset(q[0])
    assert np.allclose(at_rest.load_position, q[0], rtol=0, atol=1e-12)


@pytest.mark.parametrize('fast', [False, True])
def test_moving_tool_is_the_kinematics_of_the_deflected_axes(model, machine, fast):
    """While moving: every state's tool pose is the forward kinematics of
    q - (effort - F_cal) / k, and the twist its mean over the period (P19)."""
    q, _ = _poses(machine, [[0.0, 0.0, 1.097]])
    q0 = q[0]
    plant = ServoPlant(model, PlantOptions(transmission_stiffness=STIFFNESS), fast=fast)
    previous = plant.reset(q0)
    amplitude = np.array([2e-3, -1.5e-3, 1e-3, 0.02, -0.01])
    calibration = plant.calibration_effort
    for k in range(1, 120):
        t = k * plant.T
        state = plant.step(PlantCommand(
            position_reference=q0 + amplitude * np.sin(6.0 * t),
            velocity_feedforward=6.0 * amplitude * np.cos(6.0 * t)))
        load = state.true_position - (state.effort - calibration) / np.array(STIFFNESS)
        assert np.allclose(state.load_position, load, rtol=0, atol=1e-15)
        assert np.allclose(state.tool_position, machine.forward(load).position, rtol=0,
                           atol=1e-12)
        assert np.allclose(state.tool_velocity,
                           (state.tool_position - previous.tool_position) / plant.T,
                           rtol=0, atol=1e-12)
        previous = state.copy()


def test_compiled_and_numpy_steps_agree_with_an_elastic_transmission(model, machine):
    q, _ = _poses(machine, [[0.05, 0.05, 1.097]])
    plants = [ServoPlant(model, PlantOptions(transmission_stiffness=STIFFNESS,
                                             command_latency=1), fast=f) for f in (False, True)]
    states = [[p.reset(q[0])] for p in plants]
    for k in range(60):
        command = PlantCommand(position_reference=q[0] + 2e-5 * k,
                               velocity_feedforward=np.full(5, 0.02))
        for p, out in zip(plants, states):
            out.append(p.step(command).copy())
    for a, b in zip(*states):
        # positions to rounding; rates are pose differences over T (rounding / T)
        for name, tol in (('true_position', 1e-12), ('load_position', 1e-12),
                          ('tool_position', 1e-12), ('effort', 1e-7),
                          ('tool_velocity', 1e-9), ('tool_angular_velocity', 1e-9),
                          ('velocity', 1e-9)):
            assert np.allclose(getattr(a, name), getattr(b, name), rtol=0, atol=tol), name


def test_command_latency_applies_each_command_d_periods_later(model, machine):
    """A plant with command_latency d fed c_0, c_1, ... moves exactly as a plant without
    latency fed c_0 (d + 1 times), c_1, c_2, ...: the first command is held until d
    commands have arrived."""
    q, _ = _poses(machine, [[0.0, 0.0, 1.097]])
    d = 2
    commands = [PlantCommand(position_reference=q[0] + 2e-5 * k * np.array([1, -1, 1, 5, 5]),
                             velocity_feedforward=np.full(5, 0.02 if k else 0.0))
                for k in range(80)]
    late = ServoPlant(model, PlantOptions(command_latency=d))
    reference = ServoPlant(model)
    late.reset(q[0])
    reference.reset(q[0])
    fed = [commands[0]] * d + commands
    for k in range(len(commands)):
        a = late.step(commands[k])
        b = reference.step(fed[k])
        assert np.array_equal(a.true_position, b.true_position), k
        assert np.array_equal(a.tool_position, b.tool_position), k
    with pytest.raises(ValueError, match='command_latency'):
        ServoPlant(model, PlantOptions(command_latency=-1))
    with pytest.raises(ValueError, match='command_latency'):
        ServoPlant(model, PlantOptions(command_latency=1.5))


def test_transmission_stiffness_is_validated(model):
    with pytest.raises(ValueError, match='transmission_stiffness'):
        ServoPlant(model, PlantOptions(transmission_stiffness=[-1.0, 1e7, 1e7, 1e5, 1e5]))
    rigid = ServoPlant(model)
    assert not np.any(rigid.calibration_effort)
