"""The example strategy, found by name through its entry point: its compensation is the
PD law of its docstring, J_e R_F (kp eps + kd d(eps)/dt), and it runs through the batch
mode (the graph's cores in one loop) and keeps the arc's contour error below pid's."""

import numpy as np

from ompr_contour_ctrl.core.strategies import (Command, Measurement, ReferenceSample,
                                               StrategyContext, strategy_class,
                                               strategy_names)


def test_it_is_registered_through_its_entry_point():
    from ompr_strategy_example.strategy import NormalPd
    assert 'example_pd' in strategy_names()
    assert strategy_class('example_pd') is NormalPd


def test_its_compensation_is_the_pd_law():
    cls = strategy_class('example_pd')
    params = {'kp': 2.0, 'kd': 0.003, 'speed_feedforward_gain': 1.0}
    context = StrategyContext('example_pd', None, None, None, None, params, 1e-3)
    strategy = cls(context)
    rotation = np.linalg.qr(np.arange(9.0).reshape(3, 3) + np.eye(3))[0]
    j_e = np.array([[1.0, 0.2, 0.0], [0.1, 0.9, 0.3], [0.0, 0.1, 1.1]])
    sample = ReferenceSample(frenet=rotation, error_jacobian=j_e,
                             joint_velocity=np.array([0.01, -0.02, 0.03, 0.1, 0.2]))
    commands = []
    for eps in (np.array([0.0, 1e-5, -2e-6]), np.array([0.0, 1.2e-5, -1e-6])):
        measured = Measurement(np.zeros(5), np.zeros(5), np.zeros(3), np.zeros(3), eps,
                               rotation @ eps)
        command = Command(np.zeros(5), np.zeros(5), np.zeros(5), np.zeros(5), np.zeros(3))
        strategy.step(sample, measured, command)
        commands.append(command)
    rate = (np.array([0.0, 1.2e-5, -1e-6]) - np.array([0.0, 1e-5, -2e-6])) / 1e-3
    expected = j_e @ rotation @ (2.0 * np.array([0.0, 1.2e-5, -1e-6]) + 0.003 * rate)
    np.testing.assert_allclose(commands[1].compensation[:3], expected, rtol=1e-12)
    np.testing.assert_allclose(commands[1].velocity_feedforward[:3], [0.01, -0.02, 0.03])


def test_it_runs_by_name_in_the_batch_mode():
    from ompr_experiments.core.batch import run_batch
    from ompr_experiments.core.metrics import run_metrics
    planner = {'duration': 1.0, 'arc.sweep': 2.0 * np.pi / 20.0}
    pd = run_metrics(run_batch('arc', 'example_pd', path_parameters=planner))
    pid = run_metrics(run_batch('arc', 'pid', path_parameters=planner))
    assert pd['strategy'] == 'example_pd'
    assert pd['max_contour_error_mm'] < 0.5 * pid['max_contour_error_mm']
