"""Integration error of the servo plant against scipy's solve_ivp (DOP853, rtol 1e-10) on the
full nonlinear ODE (coupled leg-space dynamics evaluated at every right-hand side, Coulomb
friction, the five Fig. 8 cascades), assumption P10.

The run: from rest at the mirror centre pose, every axis makes a smooth quintic move in
0.1 s (legs 2-4 mm, heads 0.02 rad, peak leg acceleration ~2.3 m/s^2, far harsher than the
paper's paths) with speed feedforward, then holds; 0.1 s. Stated errors with the default
inner_steps = 5 (h = 0.2 ms) and the dynamics evaluated once per 1 ms period:
legs <= 3e-8 m, heads <= 5e-7 rad (measured 1.1e-8 m and 2.1e-7 rad), second order in h.
"""

import numpy as np
import pytest

from ompr_kinematics.core.robot import OmprRobot
from ompr_kinematics.core.samples import TaskSamples
from ompr_sim_plant.core.plant import PlantCommand, PlantOptions, ServoPlant
from ompr_sim_plant.core.reference import ReferenceSolver

K = 100
MOVE = np.array([0.004, -0.003, 0.002, 0.02, -0.02])
T_MOVE = 0.1


@pytest.fixture(scope='module')
def q0(model):
    task = TaskSamples(time=np.zeros(1), position=np.array([[0.0, 0.0, 1.097]]),
                       velocity=np.zeros((1, 3)), acceleration=np.zeros((1, 3)),
                       tangent=np.array([[1.0, 0, 0]]), normal=np.array([[0, 1.0, 0]]),
                       binormal=np.array([[0, 0, 1.0]]), curvature_radius=np.array([np.inf]),
                       surface_normal=np.array([[0, 0, 1.0]]))
    return OmprRobot(model).inverse_solution(task).position[0]


def _commands(q0, T):
    out = []
    for k in range(K):
        s = min(k * T / T_MOVE, 1.0)
        pos = 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5
        vel = (30 * s ** 2 - 60 * s ** 3 + 30 * s ** 4) / T_MOVE if s < 1.0 else 0.0
        out.append(PlantCommand(position_reference=q0 + MOVE * pos,
                                velocity_feedforward=MOVE * vel))
    return out


def _plant_run(model, q0, **options):
    plant = ServoPlant(model, PlantOptions(tool_pose=False, **options))
    plant.reset(q0)
    commands = _commands(q0, plant.T)
    q = [plant.state.true_position.copy()]
    v = [plant.state.true_velocity.copy()]
    for c in commands:
        s = plant.step(c)
        q.append(s.true_position.copy())
        v.append(s.true_velocity.copy())
    return plant, commands, np.array(q), np.array(v)


@pytest.fixture(scope='module')
def reference(model, q0):
    plant, commands, _, _ = _plant_run(model, q0)
    plant.reset(q0)
    return ReferenceSolver(plant, rtol=1e-10, atol=1e-13).run(commands)


def _errors(q, qr):
    d = np.abs(q - qr)
    return d[:, :3].max(), d[:, 3:].max()


def test_default_integration_error_against_solve_ivp(model, q0, reference):
    qr, vr = reference
    plant, _, q, v = _plant_run(model, q0)
    assert plant.inner_steps == 5
    legs, heads = _errors(q, qr)
    assert legs <= 3e-8
    assert heads <= 5e-7
    # relative to the motion: the tracking error itself is ~1e4 times larger
    assert np.abs(v - vr)[:, :3].max() <= 1e-5
    # and the solver did reproduce the motion (not a trivial agreement at rest)
    assert np.abs(qr[-1] - q0 - MOVE)[:3].max() < 1e-5
    assert np.abs(qr[-1] - q0 - MOVE)[3:].max() < 1e-3     # heads still creeping (Coulomb)


def test_error_is_second_order_in_the_inner_step(model, q0, reference):
    qr, _ = reference
    e5 = _errors(_plant_run(model, q0, inner_steps=5)[2], qr)
    e10 = _errors(_plant_run(model, q0, inner_steps=10)[2], qr)
    e20 = _errors(_plant_run(model, q0, inner_steps=20)[2], qr)
    assert e10[1] < e5[1] / 3.0 and e20[1] < e10[1] / 3.0          # heads: friction, h^2
    # legs: the coupling error falls as h^2 down to the floor of the dynamics frozen over
    # the period (~3.5e-9 m, see the next test)
    assert e20[0] < e5[0] / 3.0
    assert e20[0] <= 5e-9 and e20[1] <= 2e-8


def test_dynamics_once_per_period_costs_little_accuracy(model, q0, reference):
    qr, _ = reference
    period = _errors(_plant_run(model, q0, inner_steps=20)[2], qr)
    inner = _errors(_plant_run(model, q0, inner_steps=20, dynamics_update='inner')[2], qr)
    every5 = _errors(_plant_run(model, q0, inner_steps=5, dynamics_interval=5)[2], qr)
    assert inner[0] <= period[0]
    assert period[0] <= 5e-9              # freezing M_q, C_q, G_q over 1 ms: a few nm at most
    assert every5[0] <= 5e-8              # over 5 ms (option dynamics_interval=5): 2.4e-8
