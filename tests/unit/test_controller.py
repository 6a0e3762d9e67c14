"""Contour controller core: reference interpolation, G_c, the channel gains of eqs. (40)
and (44), the three strategies, and a short closed loop with the plant."""

import numpy as np
import pytest
import yaml

from ompr_contour_ctrl.core.contour_error import osculating_circle
from ompr_contour_ctrl.core.controller import ContourController
from ompr_contour_ctrl.core.controller_config import (ControllerConfigError,
                                                      load_controller_config)
from ompr_contour_ctrl.core.cross_coupling import (CrossCouplingController,
                                                   compensation_gains, forward_channel_gains)
from ompr_contour_ctrl.core.reference_interpolation import LinearReference, QuinticReference
from ompr_contour_ctrl.core.trajectories import build_trajectory, path_from_parameters
from ompr_kinematics.core.robot import OmprRobot
from ompr_sim_plant.core.plant import PlantCommand, PlantOptions, ServoPlant

T = 0.001


# -- reference interpolation ---------------------------------------------------------------

def test_quintic_interpolation_is_exact_for_quintic_motion():
    rng = np.random.default_rng(3)
    coefficients = rng.normal(size=(6, 2))
    t = np.linspace(0.0, 1.0, 11)
    powers = np.stack([t ** j for j in range(6)], axis=1)
    d_powers = np.stack([j * t ** max(j - 1, 0) for j in range(6)], axis=1)
    dd_powers = np.stack([j * (j - 1) * t ** max(j - 2, 0) for j in range(6)], axis=1)
    ref = QuinticReference(t, powers @ coefficients, d_powers @ coefficients,
                           dd_powers @ coefficients)
    for tt in np.linspace(0.0, 1.0, 97):
        p, v, a = ref.evaluate(tt)
        exact = np.array([tt ** j for j in range(6)]) @ coefficients
        np.testing.assert_allclose(p, exact, atol=1e-12)
        np.testing.assert_allclose(v, np.array([j * tt ** max(j - 1, 0) for j in range(6)])
                                   @ coefficients, atol=1e-10)
        np.testing.assert_allclose(a, np.array([j * (j - 1) * tt ** max(j - 2, 0)
                                                for j in range(6)]) @ coefficients, atol=1e-8)


def test_quintic_interpolation_holds_at_rest_outside_the_samples():
    t = np.array([0.0, 0.5, 1.0])
    p = np.array([[0.0], [1.0], [2.0]])
    ref = QuinticReference(t, p, np.ones_like(p) * 2, np.zeros_like(p))
    assert ref.evaluate(-0.1)[0][0] == 0.0 and ref.evaluate(-0.1)[1][0] == 0.0
    assert ref.evaluate(1.3)[0][0] == 2.0 and ref.evaluate(1.3)[1][0] == 0.0
    assert ref.evaluate(1.0)[1][0] == pytest.approx(2.0)      # the last sample itself


def test_reference_interpolation_rejects_non_uniform_samples():
    with pytest.raises(ValueError, match='uniform'):
        QuinticReference([0.0, 0.1, 0.3], np.zeros(3), np.zeros(3), np.zeros(3))


def test_linear_reference_interpolates_and_clamps():
    ref = LinearReference([0.0, 1.0], np.array([[0.0, 10.0], [1.0, 30.0]]))
    np.testing.assert_allclose(ref.evaluate(0.25), [0.25, 15.0])
    np.testing.assert_allclose(ref.evaluate(5.0), [1.0, 30.0])


# -- G_c -------------------------------------------------------------------------------------

def test_cross_coupling_pid_terms():
    gc = CrossCouplingController(kp=2.0, ki=10.0, kd=0.0, derivative_filter_time=0.0,
                                 output_limit=1.0, period=0.01)
    e = np.array([0.0, 1e-4, -2e-4])
    out1 = gc.update(e)
    np.testing.assert_allclose(out1, 2.0 * e + 10.0 * 0.01 * e)
    out2 = gc.update(e)
    np.testing.assert_allclose(out2, 2.0 * e + 2 * 10.0 * 0.01 * e)


def test_cross_coupling_output_limit_and_anti_windup():
    gc = CrossCouplingController(kp=1.0, ki=100.0, kd=0.0, derivative_filter_time=0.0,
                                 output_limit=1e-3, period=0.01)
    for _ in range(200):
        out = gc.update(np.array([0.0, 1e-3, 0.0]))
    assert out[1] == pytest.approx(1e-3)                       # clamped
    assert gc.integral[1] <= 1e-3 + 1e-12                      # did not wind up
    out = gc.update(np.array([0.0, -1e-3, 0.0]))               # recovers at once
    assert out[1] < 0.0


def test_cross_coupling_derivative_is_filtered():
    gc = CrossCouplingController(kp=0.0, ki=0.0, kd=0.1, derivative_filter_time=0.05,
                                 output_limit=1.0, period=0.01)
    gc.update(np.zeros(3))
    first = gc.update(np.array([1e-3, 0.0, 0.0]))[0]
    unfiltered = 0.1 * 1e-3 / 0.01
    assert 0.0 < first < unfiltered                            # a step is softened ...
    later = [gc.update(np.array([1e-3, 0.0, 0.0]))[0] for _ in range(50)]
    assert later[-1] < 1e-3 * first                            # ... and decays


# -- eqs. (40), (41), (44) ---------------------------------------------------------------------

def test_forward_channel_gains_reproduce_eq_41(arc_joints, model):
    joints = arc_joints
    robot = OmprRobot(model)
    k = 400
    q = joints.position[k]
    j_e = robot.error_jacobian(q)
    task = joints.task
    frenet = np.stack([task.tangent[k], task.normal[k], task.binormal[k]], axis=1)
    rho = task.curvature_radius[k]
    e_q = np.array([3e-5, -2e-5, 1e-5])                       # l_ref - l_actual, m
    deviation = -np.linalg.solve(j_e, e_q)                    # eq. (37), A - D
    a_f = frenet.T @ deviation                                # eq. (38)
    c, delta = forward_channel_gains(a_f, rho, frenet, np.linalg.inv(j_e))
    eps_41 = -(c @ e_q) + delta                               # eq. (41), E_q sign per A-D
    np.testing.assert_allclose(eps_41, osculating_circle(a_f, rho)[0], atol=1e-15)
    np.testing.assert_allclose(compensation_gains(j_e, frenet), j_e @ frenet)


def test_compensation_points_against_the_contour_error(model, arc_task, arc_joints, config):
    """A known leg error: the compensation, mapped back to the task space, opposes the
    contour deviation (moving the tool along it reduces the distance to the path)."""
    task, joints = arc_task, arc_joints
    exact = path_from_parameters(task.path_name, task.path_parameters)
    robot = OmprRobot(model)
    ctrl = ContourController(model, joints, config, 'ccc', T)
    k = 5000                                                  # t = 5 s
    q_ref = ctrl.joints.evaluate(k * T)[0]
    q_meas = q_ref + np.array([4e-5, -3e-5, 2e-5, 0.0, 0.0])
    out = ctrl.step(k, q_meas, np.zeros(5))
    actual = robot.forward(q_meas).position
    d0 = exact.nearest(actual).distance
    task_compensation = np.linalg.solve(robot.error_jacobian(q_meas), out.compensation[:3])
    # J_e of the reference sample vs of the measured pose: equal to first order.
    assert np.linalg.norm(task_compensation - out.compensation_world) < \
        1e-3 * np.linalg.norm(out.compensation_world)
    moved = robot.forward(q_meas + 0.1 * out.compensation).position
    assert exact.nearest(moved).distance < d0
    assert np.dot(out.compensation_world, out.error_world) > 0   # along eps (toward path)
    assert out.magnitude == pytest.approx(d0, rel=0.02)


# -- strategies ------------------------------------------------------------------------------

def test_strategies_switch_compensation_and_feedforward(model, arc_joints, config):
    joints = arc_joints
    k = 3000
    outputs = {}
    for name in ('pid', 'ccc', 'ff_ccc'):
        ctrl = ContourController(model, joints, config, name, T)
        q_ref = ctrl.joints.evaluate(k * T)[0]
        outputs[name] = ctrl.step(k, q_ref + np.array([1e-4, 0, 0, 0, 0]), np.zeros(5))
    assert not np.any(outputs['pid'].compensation)
    assert not np.any(outputs['pid'].torque_feedforward)
    assert not np.any(outputs['pid'].velocity_feedforward[:3])
    assert np.any(outputs['pid'].velocity_feedforward[3:])    # heads: always speed FF
    assert np.any(outputs['ccc'].compensation[:3]) and not np.any(outputs['ccc'].compensation[3:])
    assert not np.any(outputs['ccc'].torque_feedforward)
    ff = outputs['ff_ccc']
    np.testing.assert_allclose(ff.velocity_feedforward, joints_velocity_at(joints, k * T))
    # The torque feedforward is dominated by gravity: UPS1 pushes, UPS2/3 pull (Fig. 11).
    assert ff.torque_feedforward[0] > 0 > ff.torque_feedforward[1]
    assert ff.torque_feedforward[2] < 0


def joints_velocity_at(joints, t):
    return QuinticReference(joints.time, joints.position, joints.velocity,
                            joints.acceleration).evaluate(t)[1]


def test_ff_ccc_beats_pid_in_a_short_closed_loop(model, config):
    """2 s of the arc with the plant, smooth start: the feedforward + CCC contour error is
    far below PID's (a constant-speed start is a velocity step that no feedforward follows)."""
    task = build_trajectory('arc', duration=2.0, sweep=0.6, time_scaling='smooth',
                            ramp_time=0.3)
    joints = OmprRobot(model).inverse_solution(task)
    exact = path_from_parameters(task.path_name, task.path_parameters)
    worst = {}
    for name in ('pid', 'ff_ccc'):
        ctrl = ContourController(model, joints, config, name, T)
        plant = ServoPlant(model, PlantOptions(control_period=T, inner_steps=5, seed=1))
        state = plant.reset(joints.position[0])
        points = []
        for k in range(2001):
            out = ctrl.step(k, state.position, state.velocity)
            state = plant.step(PlantCommand(out.position_reference, out.compensation,
                                            out.velocity_feedforward, out.torque_feedforward,
                                            step_index=k))
            points.append(state.tool_position.copy())
        worst[name] = exact.nearest(np.array(points)).distance[200:].max()
    assert worst['ff_ccc'] < 0.5 * worst['pid']


# -- gains file ------------------------------------------------------------------------------

def _write(tmp_path, data):
    path = tmp_path / 'gains.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def test_gains_file_errors_name_file_key_and_reason(tmp_path, config):
    good = yaml.safe_load(open(config.source))
    bad = yaml.safe_load(open(config.source))
    bad['strategies']['ccc']['cross_coupling_controller']['kp'] = -1.0
    with pytest.raises(ControllerConfigError) as error:
        load_controller_config(_write(tmp_path, bad))
    assert error.value.key == 'strategies.ccc.cross_coupling_controller.kp'
    assert str(tmp_path / 'gains.yaml') in str(error.value) and '>= 0' in str(error.value)
    bad = dict(good, estimator='nearest')
    with pytest.raises(ControllerConfigError, match='estimator'):
        load_controller_config(_write(tmp_path, bad))
    bad = yaml.safe_load(open(config.source))
    bad['strategies']['pid']['speed_gain'] = 1.0
    with pytest.raises(ControllerConfigError, match=r'strategies\.pid\.speed_gain: unknown key'):
        load_controller_config(_write(tmp_path, bad))
    with pytest.raises(ControllerConfigError, match='does not exist'):
        load_controller_config(tmp_path / 'missing.yaml')
    (tmp_path / 'broken.yaml').write_text('strategies: [unclosed\n')
    with pytest.raises(ControllerConfigError, match='not valid YAML'):
        load_controller_config(tmp_path / 'broken.yaml')
    with pytest.raises(ControllerConfigError, match='unknown strategy'):
        config.strategy('mpc')
