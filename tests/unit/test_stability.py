"""Stability analysis (ompr_contour_ctrl.core.stability, docs/stability.md): the single
branch of eq. (36) against an independently built transfer function and scipy.signal, the
linearised cross-coupled loop of Fig. 7 against the plant and the controller it models,
margins, the Lyapunov equation of eq. (54), and the start-up check in ContourController."""

import dataclasses
import json
import math

import numpy as np
import pytest
import yaml
from scipy import signal
from support import LEG_LOAD_MASS, servo_axis, servo_loops

from ompr_contour_ctrl.core import stability as st
from ompr_contour_ctrl.core.controller import ContourController
from ompr_contour_ctrl.core.controller_config import load_controller_config
from ompr_contour_ctrl.core.cross_coupling import CrossCouplingController
from ompr_contour_ctrl.core.trajectories import build_trajectory
from ompr_contour_ctrl.nodes import stability_report as cli
from ompr_kinematics.core.robot import OmprRobot
from ompr_kinematics.core.servo_model import discretise
from ompr_sim_plant.core.servo_bank import ServoBank

T = 0.001


@pytest.fixture(scope='module')
def references(robot):
    return {name: robot.inverse_solution(build_trajectory(name))
            for name in ('line', 'arc', 'spiral')}


def _scaled_gains(config, strategy, **factors):
    """A config whose strategy's G_c gains are multiplied (or replaced, `set_` prefix)."""
    s = config.strategies[strategy]
    g = s.cross_coupling_controller
    values = {}
    for key, f in factors.items():
        if key.startswith('set_'):
            values[key[4:]] = f
        else:
            values[key] = getattr(g, key) * f
    s2 = dataclasses.replace(s, cross_coupling_controller=dataclasses.replace(g, **values))
    return dataclasses.replace(config, strategies={**config.strategies, strategy: s2})


def _robot_with(model, axis, **values):
    servo = list(model.servo)
    i = [p.axis for p in servo].index(axis)
    servo[i] = dataclasses.replace(servo[i], **values)
    return dataclasses.replace(model, servo=tuple(servo))


def _cancel(tf, tol=1e-6):
    """Poles of tf left after cancelling the pole-zero pairs the nesting creates (the
    mechanical pole -B/M appears in both the armature loop's numerator and denominator)."""
    poles, zeros = list(tf.poles), list(tf.zeros)
    kept = []
    for p in poles:
        match = [i for i, z in enumerate(zeros) if abs(z - p) <= tol * abs(p)]
        if match:
            zeros.pop(match[0])
        else:
            kept.append(p)
    return np.array(kept)


@pytest.mark.parametrize('axis', ['ups1', 'head_phi'])
def test_branch_poles_match_an_independent_transfer_function(model, axis):
    c, mass, viscous = servo_axis(model, axis)
    result = st.analyse_branch(c, mass, viscous, inner_step=T / 5)
    closed, _, _, _ = servo_loops(c, mass, viscous)
    expected = _cancel(signal.TransferFunction(*closed))
    assert result.poles.size == expected.size == 7
    got = np.sort_complex(result.poles)
    ref = np.sort_complex(expected)
    assert np.max(np.abs(got - ref) / np.abs(ref)) < 1e-7
    # the report's ss2tf cross-check agrees too, the DC gain is 1, every pair well damped
    assert np.max(np.abs(np.sort_complex(result.transfer_function_poles) - ref)
                  / np.abs(ref)) < 1e-6
    assert result.stable and abs(result.dc_gain - 1.0) < 1e-9
    assert result.min_damping > 0.6
    assert math.isclose(result.min_damping, min(
        -p.real / abs(p) for p in expected if abs(p.imag) > 1e-6), rel_tol=1e-6)


@pytest.mark.parametrize('axis', ['ups2', 'head_psi'])
def test_branch_loop_margins_agree_with_scipy_freqresp(model, axis):
    """Each loop's crossover and margins, evaluated on the nested block diagram with
    scipy.signal.freqresp: |L(j w_c)| = 1, 180 - |arg L(j w_c)| = PM, |L(j w_pc)| = 1/GM at
    arg L = -180 deg."""
    c, mass, viscous = servo_axis(model, axis)
    result = st.analyse_branch(c, mass, viscous, inner_step=T / 5)
    _, position, speed, current = servo_loops(c, mass, viscous)
    for name, tf in (('position', position), ('speed', speed), ('current', current)):
        m = result.loops[name]
        _, h = signal.freqresp(signal.TransferFunction(*tf),
                               w=np.array([m.gain_crossover, m.phase_crossover]))
        assert abs(abs(h[0]) - 1.0) < 1e-6, name
        assert abs(180.0 - abs(np.degrees(np.angle(h[0]))) - m.phase_margin) < 1e-4, name
        assert abs(abs(np.degrees(np.angle(h[1]))) - 180.0) < 1e-4, name
        assert abs(1.0 / abs(h[1]) - m.gain_margin) < 1e-5 * m.gain_margin, name
    # the default tuning (P6): inner loops faster than outer ones, healthy margins
    lp, lv, li = (result.loops[k] for k in ('position', 'speed', 'current'))
    assert lp.gain_crossover < lv.gain_crossover < li.gain_crossover
    assert min(lp.phase_margin, lv.phase_margin, li.phase_margin) > 60.0
    assert min(lp.gain_margin, lv.gain_margin, li.gain_margin) > 5.0


def test_siso_margins_textbook_loop():
    """L = 4 / (s (s + 1) (s + 2)): phase -180 deg at w = sqrt 2, GM = 1.5; and
    L = 1 / (s (s + 1)): crossover w^2 = (sqrt 5 - 1) / 2, PM = 180 - 90 - atan(w)."""
    den = np.polymul([1.0, 0.0], np.polymul([1.0, 1.0], [1.0, 2.0]))
    tf = signal.TransferFunction([4.0], den)
    m = st.siso_margins(lambda w: signal.freqresp(tf, w=w)[1], 1e-3, 1e3)
    assert math.isclose(m.gain_margin, 1.5, rel_tol=1e-9)
    assert math.isclose(m.phase_crossover, math.sqrt(2.0), rel_tol=1e-9)
    tf = signal.TransferFunction([1.0], [1.0, 1.0, 0.0])
    m = st.siso_margins(lambda w: signal.freqresp(tf, w=w)[1], 1e-3, 1e3)
    wc = math.sqrt((math.sqrt(5.0) - 1.0) / 2.0)
    assert math.isclose(m.gain_crossover, wc, rel_tol=1e-9)
    assert math.isclose(m.phase_margin, 90.0 - math.degrees(math.atan(wc)), rel_tol=1e-9)
    assert math.isinf(m.gain_margin)
    assert math.isclose(m.delay_margin, math.radians(m.phase_margin) / wc, rel_tol=1e-12)


def test_branch_discrete_model_is_the_plants(model):
    """eig of the matrix the plant's ServoBank actually steps (identified column by column
    through its public step()) equal exp(p h) of the continuous poles."""
    c, mass, viscous = servo_axis(model, 'ups1')
    h = T / 5
    result = st.analyse_branch(c, mass, viscous, inner_step=h)
    bank = ServoBank([c], mass, viscous, h)
    phi = np.zeros((7, 7))
    for j in range(7):
        bank.reset_at_rest(0.0)
        bank.r[:] = 0.0
        state = np.zeros(7)
        state[j] = 1e-9                      # tiny: every loop output far below its limit
        bank.set_state(state[None, :])
        bank.step()
        phi[:, j] = bank.get_state()[0] / 1e-9
    z = np.linalg.eigvals(phi)
    expected = np.exp(result.poles * h)
    assert np.max(np.abs(np.sort_complex(z) - np.sort_complex(expected))) < 1e-9
    assert result.discrete_pole_mismatch < 1e-12
    # the ZOH position loop at h keeps its crossover; the margins lose only the ZOH lag
    d = result.discrete_position_margins
    assert abs(d.gain_crossover - result.loops['position'].gain_crossover) < 1e-3 * d.gain_crossover
    lag = math.degrees(d.gain_crossover * h / 2.0)
    assert abs(result.loops['position'].phase_margin - d.phase_margin - lag) < 0.05


# -- the coupled leg plant and the loop maps ----------------------------------------------

def test_leg_plant_uncoupled_equals_the_single_branches(model):
    constants = list(model.servo[:3])
    masses = [250.0, 280.0, 300.0]
    A, B, C = st.leg_plant(constants, np.diag(masses))
    expected = np.concatenate([st.analyse_branch(c, m, c.viscous_friction, margins=False).poles
                               for c, m in zip(constants, masses)])
    got = np.linalg.eigvals(A)
    assert np.max(np.abs(np.sort_complex(got) - np.sort_complex(expected))
                  / np.abs(np.sort_complex(expected))) < 1e-8
    # unit DC gain from each position input to its own leg, none to the others
    dc = C @ np.linalg.solve(-A, B)
    assert np.allclose(dc, np.eye(3), atol=1e-9)


def test_leg_plant_matches_the_servo_plant_response(model, references):
    """The linearised coupled legs (full M_q, dtau/dL, dtau/dLdot) against the nonlinear
    ServoPlant (eq. 25 dynamics re-evaluated every period), friction off, after a 20 um
    step of leg 1's position reference at rest: the response of all three legs (the
    others through the mass coupling) agrees to 1e-4 of the step over 80 ms (measured
    5e-6); with the mass matrix's diagonal only the error is the 3 % coupling itself."""
    from ompr_sim_plant.core.plant import PlantCommand, PlantOptions, ServoPlant
    ref = references['arc']
    q0 = ref.position[0]
    robot = OmprRobot(model)
    M, D, K = st.linearise_leg_dynamics(robot, ref.platform_position[:1], np.zeros((1, 3)),
                                        np.zeros((1, 3)))
    constants = [p.scaled(viscous_friction=0.0, coulomb_friction=0.0)
                 for p in model.servo[:3]]
    A, B, C = st.leg_plant(constants, M[0], D[0], K[0])
    Phi, Gamma = discretise(A, B, T)
    plant = ServoPlant(model, PlantOptions(control_period=T, inner_steps=10, seed=0,
                                           friction_scale=0.0, tool_pose=False))
    state = plant.reset(q0)
    step = np.array([20e-6, 0.0, 0.0])
    x = np.zeros(A.shape[0])
    sim, lin = [], []
    for k in range(80):
        cmd = q0.copy()
        cmd[:3] += step
        state = plant.step(PlantCommand(cmd, step_index=k))
        x = Phi @ x + Gamma @ step
        sim.append(state.position[:3] - q0[:3])
        lin.append(C @ x)
    sim, lin = np.array(sim), np.array(lin)
    assert abs(sim[-1, 0] - step[0]) < 0.05 * step[0]       # it settled near the step
    assert np.max(np.abs(sim[:, 1:])) > 1e-3 * step[0]         # the coupling is visible
    assert np.max(np.abs(sim - lin)) < 1e-4 * step[0]


def test_gc_state_space_equals_the_controller():
    """The discrete G_c state space reproduces CrossCouplingController.update (no clamp)."""
    cc = CrossCouplingController([2.0, 3.0, 1.5], [20.0, 5.0, 0.0], [0.01, 0.0, 0.02], 0.005,
                                 1.0, T)
    Ac, Bc, Cc, Dc = st.cross_coupling_state_space(cc, discrete=True)
    rng = np.random.default_rng(5)
    errors = rng.normal(scale=1e-4, size=(200, 3))
    z = np.zeros(Ac.shape[0])
    cc.reset()
    cc.update(np.zeros(3))          # the first call only seeds previous_error
    for e in errors:
        expected = cc.update(e)
        got = Cc @ z + Dc @ e
        z = Ac @ z + Bc @ e
        np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-15)
    # only the driven components get states
    Ac2, _, Cc2, Dc2 = st.cross_coupling_state_space(cc, True, components=(1, 2))
    assert Ac2.shape[0] < Ac.shape[0] and Dc2[0, 0] == 0.0 and not Cc2[0].any()


def test_error_map_is_the_tangential_one_at_zero_error():
    for rho in (0.2, 5.0, np.inf):
        for estimator in ('osculating_circle', 'tangential'):
            K = st.error_map_jacobian(estimator, rho)
            np.testing.assert_allclose(K, np.diag([0.0, -1.0, -1.0]), atol=1e-8)
    # away from zero error the osculating circle couples E_t and E_n (order kappa E)
    K = st.error_map_jacobian('osculating_circle', 0.2, operating_error=[-1e-3, 2e-4, 0.0])
    assert abs(K[0, 0]) > 1e-4 and abs(K[1, 1] + 1.0) < 1e-2


def test_loop_maps_match_the_controller_step(model, config, references):
    """Ke, Mx and the first G_c output of the linear model equal what ContourController.step
    computes for a small leg deviation at a reference sample (the controller's own eqs.
    37-44 code path)."""
    ref = references['arc']
    i = 400                                   # reference sample (t = 8 s)
    k = int(round(ref.time[i] / T))
    (loop,) = st.loop_model(model, config, 'ccc', ref, T, [i])
    ctrl = ContourController(model, ref, config, 'ccc', T)
    delta = np.array([3e-7, -2e-7, 1e-7])
    q = ref.position[i].copy()
    q[:3] += delta
    out = ctrl.step(k, q, ref.velocity[i])
    Ac, Bc, Cc, Dc = loop.gc_discrete
    expected = loop.Mx @ (Dc @ (loop.Ke @ delta))
    np.testing.assert_allclose(out.compensation[:3], expected, rtol=1e-4,
                               atol=1e-6 * np.abs(expected).max())


# -- the default gains ----------------------------------------------------------------------

@pytest.mark.parametrize('path', ['line', 'arc', 'spiral'])
def test_default_gains_are_stable_along_the_paper_paths(model, config, references, path):
    ref = references[path]
    for strategy in ('pid', 'ccc', 'ff_ccc'):
        rho = st.check_gains(model, config, strategy, ref, T)
        assert rho < 1.0
        result = st.analyse_strategy(model, config, strategy, ref, T, samples=7)
        assert result.stable
        w = result.worst
        assert w['spectral_radius']['value'] < 0.999
        assert w['continuous_max_real']['value'] < -1.0
        assert w['lyapunov_discrete_min_eigenvalue']['positive_definite']
        assert w['lyapunov_continuous_min_eigenvalue']['positive_definite']
        for a in result.samples:
            assert a.lyapunov_discrete.min_eigenvalue >= 1.0 - 1e-9    # P >= Q = I
            assert a.lyapunov_discrete.residual < 1e-8
            assert a.lyapunov_continuous.residual < 1e-6
        if strategy != 'pid':
            assert w['gain_margin_upper']['value'] > 4.0
            assert w['loci_phase_margin']['value'] > 60.0
            assert w['return_difference_min']['value'] > 0.2
            for a in result.samples:
                # the characteristic-loci gain margin is the gain sweep's
                assert math.isclose(a.loci.gain_margin, a.gain_margin_upper, rel_tol=1e-3)


def test_a_delay_reduces_the_margins(model, config, references):
    ref = references['arc']
    base = st.analyse_strategy(model, config, 'ff_ccc', ref, T, samples=3, lyapunov_check=False)
    late = st.analyse_strategy(model, config, 'ff_ccc', ref, T, samples=3, lyapunov_check=False,
                               delay=2)
    assert late.stable
    assert late.worst['gain_margin_upper']['value'] < base.worst['gain_margin_upper']['value']
    assert late.worst['loci_phase_margin']['value'] < base.worst['loci_phase_margin']['value']


# -- unstable gain sets ----------------------------------------------------------------------

def test_a_huge_cross_coupling_gain_is_flagged_and_refused(model, config, references):
    ref = references['arc']
    gm = st.analyse_strategy(model, config, 'ccc', ref, T, samples=5, lyapunov_check=False) \
        .worst['gain_margin_upper']['value']
    # just inside and just outside the predicted gain margin
    st.check_gains(model, _scaled_gains(config, 'ccc', kp=0.97 * gm, ki=0.97 * gm), 'ccc',
                   ref, T)
    with pytest.raises(st.StabilityError):
        st.check_gains(model, _scaled_gains(config, 'ccc', kp=1.03 * gm, ki=1.03 * gm), 'ccc',
                       ref, T, samples=5)
    bad = _scaled_gains(config, 'ccc', set_kp=60.0)
    with pytest.raises(st.StabilityError) as info:
        ContourController(model, ref, bad, 'ccc', T)
    error = info.value
    assert isinstance(error, ValueError)
    assert error.strategy == 'ccc' and 'strategies.ccc.cross_coupling_controller' in error.gain_set
    assert error.spectral_radius >= 1.0 and abs(error.eigenvalue) >= 1.0
    message = str(error)
    assert "'ccc'" in message and 'kp=60' in message and 'eigenvalue' in message
    assert 'sample %d' % error.sample_index in message
    # the other strategies of the same file are untouched; the check can be switched off
    ContourController(model, ref, bad, 'pid', T)
    ContourController(model, ref, bad, 'ccc', T, check_stability=False)
    # Lyapunov (eq. 54): P is positive definite for the stable loop only
    (loop,) = st.loop_model(model, bad, 'ccc', ref, T, [error.sample_index])
    (good,) = st.loop_model(model, config, 'ccc', ref, T, [error.sample_index])
    for kind in (True, False):
        assert st.lyapunov(good.closed_loop_discrete() if kind else good.closed_loop_continuous(),
                           discrete=kind).positive_definite
    bad_d = st.lyapunov(loop.closed_loop_discrete(), discrete=True)
    assert not bad_d.positive_definite and bad_d.min_eigenvalue < 0.0
    assert bad_d.contraction is None


def test_the_unstable_gain_set_really_diverges_in_the_plant(model, config, references):
    """The nonlinear plant + controller with G_c at 0.7x and 1.4x the predicted gain margin:
    the first settles, the second oscillates up to the G_c output limit."""
    from ompr_sim_plant.core.plant import PlantCommand, PlantOptions, ServoPlant
    ref = references['arc']
    gm = st.analyse_strategy(model, config, 'ccc', ref, T, samples=3, lyapunov_check=False) \
        .worst['gain_margin_upper']['value']
    swing = {}
    for factor in (0.7, 1.4):
        cfg = _scaled_gains(config, 'ccc', kp=factor * gm, ki=factor * gm)
        ctrl = ContourController(model, ref, cfg, 'ccc', T, check_stability=False)
        plant = ServoPlant(model, PlantOptions(control_period=T, inner_steps=5, seed=1,
                                               tool_pose=False))
        state = plant.reset(ref.position[0])
        comp = []
        for k in range(400):
            out = ctrl.step(k, state.position, state.velocity)
            state = plant.step(PlantCommand(out.position_reference, out.compensation,
                                            out.velocity_feedforward, out.torque_feedforward,
                                            step_index=k))
            comp.append(out.compensation[:3].copy())
        # step-to-step swing of the compensation over the last 100 ms
        swing[factor] = np.abs(np.diff(np.array(comp)[-100:], axis=0)).max()
    assert swing[1.4] > 100.0 * swing[0.7]
    assert swing[1.4] > 1e-4                  # a mm-scale oscillation (output limit 2 mm)


def test_a_negative_damping_speed_loop_is_refused(model, config, references):
    ref = references['line']
    bad = _robot_with(model, 'ups2', K_pv=-450.0)
    with pytest.raises(st.StabilityError) as info:
        ContourController(bad, ref, config, 'pid', T)
    assert 'ups2' in str(info.value) and 'K_pv=-450' in str(info.value)
    branch = st.analyse_branch(bad.servo[1], LEG_LOAD_MASS, 150.0,
                               margins=False)
    assert not branch.stable and branch.slowest_pole.real > 0
    bad_head = _robot_with(model, 'head_phi', K_p=-50.0)
    with pytest.raises(st.StabilityError, match='head_phi'):
        st.check_gains(bad_head, config, 'ff_ccc', ref, T)


# -- the command-line report ------------------------------------------------------------------

def test_stability_report_cli_json(capsys):
    assert cli.main(['--path', 'line', '--samples', '3', '--json']) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report['strategies']) == {'pid', 'ccc', 'ff_ccc', 'ff_ccc_ilc'}
    assert len(report['branches']) == 5
    ccc = report['strategies']['ccc']
    assert ccc['stable'] and ccc['worst']['spectral_radius']['value'] < 1.0
    assert ccc['worst']['lyapunov_discrete_min_eigenvalue']['positive_definite']
    assert report['branches'][0]['loops']['position']['phase_margin'] > 60.0


def test_stability_report_cli_text_and_exit_codes(tmp_path, capsys):
    assert cli.main(['--path', 'arc', '--samples', '2', '--strategy', 'ccc',
                     '--eigenvalues']) == 0
    text = capsys.readouterr().out
    assert 'Single branch' in text and 'ups1' in text and 'ccc' in text and 'PD' in text
    gains = yaml.safe_load(open(load_controller_config().source))
    gains['strategies']['ccc']['cross_coupling_controller']['kp'] = 80.0
    path = tmp_path / 'gains.yaml'
    path.write_text(yaml.safe_dump(gains))
    assert cli.main(['--path', 'arc', '--samples', '2', '--gains', str(path)]) == 1
    assert 'NO' in capsys.readouterr().out
    assert cli.main(['--path', 'no_such_path']) == 2
    assert 'no_such_path' in capsys.readouterr().err
    assert cli.main(['--strategy', 'bogus']) == 2
