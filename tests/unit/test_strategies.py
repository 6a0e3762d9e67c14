"""The strategy interface's registry and parameter validation, and the published
baselines' cores against hand-checked cases (docs/strategies.md):

- Koren and Lo's variable gains equal their formula on a circle, C_x = sin(theta) -
  E_x / 2R, C_y = cos(theta) + E_y / 2R, and the contour error they give is the exact
  distance to the circle to second order (the fixed gains of a line are only first order);
- Yeh and Hsu's contour error vector is E minus its tangential part;
- the MPCC's QP answers equal a dense KKT solve (numpy) to 1e-9;
- the MPCC on a straight line, on its own model with no disturbance, follows the line
  with the lag the cost predicts: the lag sequence of the finite-horizon LQ problem of
  the same cost (a backward Riccati recursion, no QP), applied every control period.
"""

import math

import numpy as np
import pytest

from ompr_contour_ctrl.core.controller import ContourController
from ompr_contour_ctrl.core.controller_config import (ControllerConfigError,
                                                      load_controller_config)
from ompr_contour_ctrl.core.strategies import (Measurement, ReferenceSample, Command,
                                               StrategyError, strategy_class,
                                               strategy_names)
from ompr_contour_ctrl.core.strategies.contour_vector import contour_error_vector
from ompr_contour_ctrl.core.strategies.mpcc_qp import (LENGTH, NX, PROGRESS,
                                                       PROGRESS_WEIGHT_SCALE,
                                                       RATE_WEIGHT_SCALE, stage_model)
from ompr_contour_ctrl.core.strategies.variable_gain import koren_lo_gains
from ompr_contour_ctrl.core.trajectories import build_trajectory
from ompr_kinematics.core.robot import OmprRobot

T = 1e-3


def test_registry_lists_builtins_then_baselines_and_names_the_known_ones():
    names = strategy_names()
    assert names[:7] == ('pid', 'ccc', 'ff_ccc', 'ff_ccc_ilc', 'vgcc', 'ecc', 'mpcc')
    for name in names[:7]:
        assert strategy_class(name).citation
    with pytest.raises(StrategyError, match="unknown strategy 'bogus' .*known: pid, ccc"):
        strategy_class('bogus')
    with pytest.raises(ControllerConfigError, match="strategies: unknown strategy 'bogus'"):
        load_controller_config().strategy('bogus')


@pytest.mark.parametrize('section, key, reason', [
    ({'mpcc': {'horizon': 0}}, 'strategy_parameters.mpcc.horizon', 'must be >= 2 stages'),
    ({'mpcc': {'horizn': 5}}, 'strategy_parameters.mpcc.horizn', 'unknown parameter'),
    ({'vgcc': {'kp': 'high'}}, 'strategy_parameters.vgcc.kp', 'must be a number'),
    ({'vgcc': {'torque_feedforward': 1}}, 'strategy_parameters.vgcc.torque_feedforward',
     'must be true or false'),
    ({'ff_ccc': {'kp': 1.0}}, 'strategy_parameters.ff_ccc', 'set in strategies:'),
    ({'nope': {}}, 'strategy_parameters.nope', "unknown strategy 'nope'"),
])
def test_strategy_parameters_are_validated_naming_file_key_and_reason(tmp_path, section,
                                                                      key, reason):
    import yaml
    from ompr_contour_ctrl.core.controller_config import default_gains_file
    data = yaml.safe_load(open(default_gains_file()))
    data['strategy_parameters'] = section
    path = tmp_path / 'gains.yaml'
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ControllerConfigError) as error:
        load_controller_config(str(path))
    assert error.value.file == str(path) and error.value.key == key
    assert reason in error.value.reason


def test_declared_defaults_are_used_and_overridden(tmp_path):
    import yaml
    from ompr_contour_ctrl.core.controller_config import default_gains_file
    data = yaml.safe_load(open(default_gains_file()))
    data['strategy_parameters'] = {'mpcc': {'horizon': 12}}
    path = tmp_path / 'gains.yaml'
    path.write_text(yaml.safe_dump(data))
    config = load_controller_config(str(path))
    assert config.strategy('mpcc').parameters['horizon'] == 12
    defaults = {p.name: p.default for p in strategy_class('vgcc').parameters}
    assert config.strategy('vgcc').parameters == defaults


# ----------------------------------------------------------------------- Koren and Lo
@pytest.mark.parametrize('theta', [0.3, 1.9, 4.0])
def test_koren_lo_gains_equal_the_formula_on_a_circle(theta):
    R = 0.2
    t = np.array([math.cos(theta), math.sin(theta), 0.0])      # tangent angle theta (CCW)
    n = np.array([-math.sin(theta), math.cos(theta), 0.0])     # towards the centre
    E = np.array([3e-5, -2e-5, 0.0])                           # reference minus actual
    C = koren_lo_gains(t, n, 1.0 / R, E)
    c_x = math.sin(theta) - E[0] / (2 * R)                     # Koren and Lo (1991)
    c_y = math.cos(theta) + E[1] / (2 * R)
    np.testing.assert_allclose(C, [-c_x, c_y, 0.0], rtol=0, atol=1e-15)
    assert C @ E == pytest.approx(-c_x * E[0] + c_y * E[1], rel=1e-12)


def test_koren_lo_estimate_is_the_exact_circle_distance_to_second_order():
    R, phi = 0.2, 0.7                                   # reference at polar angle phi
    centre = np.zeros(3)
    D = R * np.array([math.cos(phi), math.sin(phi), 0.0])
    t = np.array([-math.sin(phi), math.cos(phi), 0.0])
    n = -D / R
    for lag, normal in ((1e-4, 1e-6), (-5e-5, -2e-6)):
        E = lag * t + normal * n
        A = D - E                                           # the actual tool point
        exact = np.linalg.norm(A - centre) - R              # signed: outside positive
        estimate = koren_lo_gains(t, n, 1.0 / R, E) @ E
        assert abs(estimate - exact) < 1e-11                # O(E^3) and kappa E_n^2 / 2
        assert abs(E @ n - exact) > 5e-9                    # the fixed gain misses E_t^2 / 2R


def test_yeh_hsu_contour_vector_is_the_normal_part_of_the_error():
    t = np.array([0.6, 0.8, 0.0])
    E = np.array([1e-5, -3e-5, 2e-6])
    eps = contour_error_vector(E, t)
    assert eps @ t == pytest.approx(0.0, abs=1e-20)
    np.testing.assert_allclose(E - eps, (E @ t) * t, atol=1e-20)


# ----------------------------------------------------------------------------- MPCC
@pytest.fixture(scope='module')
def line_mpcc(model):
    task = build_trajectory('line')                         # 35 mm/s along X from t = 0
    joints = OmprRobot(model).inverse_solution(task)
    return ContourController(model, joints, load_controller_config(), 'mpcc', T)


def _period(strategy, k, deviation, velocity_error, sample_time=None):
    """One MPCC step with identity Jacobians: the core on its own model's coordinates."""
    sample = ReferenceSample(k=k, time=k * T if sample_time is None else sample_time,
                             joint_velocity=np.zeros(5))
    measured = Measurement(np.zeros(5), np.concatenate([velocity_error, [0.0, 0.0]]),
                           -np.asarray(deviation), np.asarray(deviation, float),
                           np.zeros(3), np.zeros(3))
    command = Command(np.zeros(5), np.zeros(5), np.zeros(5), np.zeros(5), np.zeros(3))
    strategy.step(sample, measured, command)
    return command


def test_mpcc_qp_answers_equal_a_dense_kkt_solve(line_mpcc):
    mpcc = line_mpcc.implementation
    mpcc.reset()
    x0 = np.array([3.0, -2.0, 0.5, 1.5, -0.5, 0.2, 4.0])       # um, mm/s, 10 us
    for t in (0.0, 5.0, 12.3):
        mpcc._update_qp(t, x0)
        z, status, _ = mpcc.qp.solve()
        assert status == 1
        dense = mpcc.qp.dense_solution()
        assert np.max(np.abs(z - dense)) <= 1e-9 * max(1.0, np.max(np.abs(dense)))
        u = z[mpcc.qp.u_index(0, 0):]
        assert np.max(np.abs(u)) < mpcc.qp._u_high[0]           # no bound active


def _riccati_first_gain(A, B, Q, R, N):
    """The finite-horizon LQ law u_0 = K x_0 of sum_{i=1..N} x_i^T Q x_i + sum u^T R u."""
    P = Q
    for _ in range(N):
        K = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P_prev = A.T @ P @ (A + B @ K)
        P = Q + P_prev
    return K


def test_mpcc_follows_a_line_with_the_lag_its_cost_predicts(line_mpcc):
    mpcc = line_mpcc.implementation
    p = mpcc.parameters
    mpcc.reset()
    v = np.array([0.035, 0.0, 0.0])                          # the line's speed, m/s
    # the cost on the line (QP units): d = dp - g dtheta, W = diag(q_l, 1, 1)
    g = v * PROGRESS / LENGTH
    W = np.diag([p['lag_weight'], 1.0, 1.0])
    Q = np.zeros((NX, NX))
    sel = [0, 1, 2, 6]
    block = np.zeros((4, 4))
    block[:3, :3], block[:3, 3], block[3, :3] = W, -W @ g, -W @ g
    block[3, 3] = g @ W @ g + p['progress_weight'] * PROGRESS_WEIGHT_SCALE
    Q[np.ix_(sel, sel)] = block
    R = np.diag([p['velocity_weight']] * 3 + [p['progress_rate_weight'] * RATE_WEIGHT_SCALE])
    A, B = stage_model(mpcc.stage, mpcc.tau)
    K = _riccati_first_gain(A, B, Q, R, p['horizon'])
    A_T, B_T = stage_model(T, mpcc.tau)                      # applied every period
    x = np.zeros(NX)
    x[0] = -10.0                                            # 10 um behind the reference
    predicted, simulated = [], []
    start = 5000                                            # mid-line, at cruise speed
    state = x.copy()
    from ompr_contour_ctrl.core.strategies.mpcc_qp import RATE, SPEED
    for k in range(start, start + 300):
        predicted.append((x[0] - g[0] * x[6]) * LENGTH)     # lag e_l = t . d
        x = A_T @ x + B_T @ (K @ x)
        # the strategy on the same model plant
        state[6] = mpcc.theta / PROGRESS
        simulated.append((state[0] - g[0] * state[6]) * LENGTH)
        command = _period(mpcc, k, state[:3] * LENGTH, state[3:6] * SPEED)
        du = (command.velocity_feedforward[:3] - mpcc.tau * 0.0) / SPEED
        dw = (mpcc.theta / PROGRESS - state[6]) / (T * RATE / PROGRESS)
        state = A_T @ state + B_T @ np.concatenate([du, [dw]])
    predicted, simulated = np.array(predicted), np.array(simulated)
    np.testing.assert_allclose(simulated, predicted, rtol=0, atol=1e-12)
    assert predicted[0] == pytest.approx(-1e-5)
    assert abs(predicted[-1]) < 2e-3 * abs(predicted[0])    # the lag decays away at cruise
