"""Iterative learning contour control (strategy ff_ccc_ilc, core/ilc.py): the learning law,
the model-based convergence check, the gains file's ilc section and convergence in the
closed loop with the plant over a short multi-pass arc."""

import numpy as np
import pytest
import yaml

from ompr_contour_ctrl.core import ilc
from ompr_contour_ctrl.core.controller import ContourController
from ompr_contour_ctrl.core.controller_config import (ControllerConfigError,
                                                      default_gains_file,
                                                      load_controller_config)
from ompr_contour_ctrl.core.trajectories import build_trajectory
from ompr_experiments.core import metrics
from ompr_experiments.core.batch import run_batch

T = 1e-3
# 2 s of the arc, open: a return move (0.118 m chord at 0.1 m/s, 2.6 s) and the default
# 0.5 s dwell between passes (a shorter dwell leaves the axes creeping to rest at the next
# pass start, which does not repeat: docs/ilc.md)
SHORT_ARC = {'duration': 2.0, 'arc.sweep': 0.6, 'time_scaling': 'smooth', 'ramp_time': 0.3}


@pytest.fixture(scope='module')
def arc3(robot):
    return robot.inverse_solution(build_trajectory('arc', passes=3, **SHORT_ARC))


def _gains_file(tmp_path, **ilc_changes):
    with open(default_gains_file()) as f:
        data = yaml.safe_load(f)
    for key, value in ilc_changes.items():
        if key == 'q_cutoff':
            data['ilc']['q_filter']['cutoff'] = value
        elif value is None:
            data['ilc'].pop(key, None)
        else:
            data['ilc'][key] = value
    path = tmp_path / 'gains.yaml'
    path.write_text(yaml.safe_dump(data))
    return str(path)


def test_the_learning_strategy_runs_with_ff_ccc_gains(config):
    base, learning = config.strategy('ff_ccc'), config.strategy('ff_ccc_ilc')
    assert learning.base == 'ff_ccc' and learning.learning is not None
    for key in ('cross_coupling', 'speed_feedforward_gain', 'torque_feedforward',
                'cross_coupling_controller'):
        assert getattr(learning, key) == getattr(base, key)
    assert base.learning is None
    assert 0.0 < learning.learning.learning_gain < 2.0
    assert learning.learning.convergence_bound < 1.0


def test_a_learning_strategy_without_ilc_section_is_refused(tmp_path):
    with open(default_gains_file()) as f:
        data = yaml.safe_load(f)
    del data['ilc']
    path = tmp_path / 'gains.yaml'
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ControllerConfigError, match='ilc'):
        load_controller_config(str(path))
    with pytest.raises(ControllerConfigError, match='lead_steps'):
        load_controller_config(_gains_file(tmp_path, lead_steps=2.5))


def test_learning_law_gain_lead_and_q_filter(model, config, arc3):
    """delta_{j+1} = Q(delta_j + gamma z^lead e_j) by hand: a constant error learns gamma
    times itself (Q passes DC); an impulse comes back `lead` periods earlier, spread by Q
    (zero phase: symmetric about that instant), and the legs get J_e delta."""
    c = ContourController(model, arc3, config, 'ff_ccc_ilc', T, check_stability=False)
    learning = c.learning
    law = config.strategy('ff_ccc_ilc').learning
    assert learning.passes == 3
    (a0, b0), (a1, b1), _ = learning.windows
    assert b0 - a0 + 1 == learning.length == b1 - a1 + 1
    assert learning.row(a0) is None                           # nothing learned in pass 1
    constant = np.array([2e-6, -1e-6, 0.5e-6])
    impulse_at = learning.length // 2
    for k in range(a0, b0 + 1):
        e = constant.copy()
        if k - a0 == impulse_at:
            e[0] += 1e-5
        learning.record(k, e)
    entry = learning.history[0]
    assert entry['pass'] == 1 and entry['learned'] and entry['coverage'] == 1.0
    delta = learning.applied                                  # the offsets of pass 2
    # far from the impulse and the ends: gamma * constant
    far = np.r_[200:impulse_at - 200]
    np.testing.assert_allclose(delta[far], np.broadcast_to(law.learning_gain * constant,
                                                           (far.size, 3)), rtol=1e-6, atol=1e-12)
    # the impulse: peak lead_steps earlier, symmetric (filtfilt is zero phase)
    bump = delta[:, 0] - law.learning_gain * constant[0]
    peak = int(np.argmax(bump))
    assert peak == impulse_at - law.lead_steps
    np.testing.assert_allclose(bump[peak - 20:peak], bump[peak + 20:peak:-1], rtol=1e-6,
                               atol=1e-13)
    # its area is gamma * impulse (Q has unit DC gain), its width set by the 40 Hz cutoff
    assert bump.sum() == pytest.approx(law.learning_gain * 1e-5, rel=1e-3)
    assert bump[peak] < 0.5 * law.learning_gain * 1e-5
    # the table of pass 2: leg offsets J_e delta, and the tracking correction delta
    dt = arc3.task.sample_period
    sample = int(round((a1 * T + 0.3) / dt))                  # a reference sample in pass 2
    k = int(round(sample * dt / T))
    row = learning.row(k)
    i = k - a1
    j_e = np.asarray(c.robot.error_jacobian(arc3.position[sample])).reshape(3, 3)
    np.testing.assert_allclose(row[10:13], delta[i], atol=1e-15)
    np.testing.assert_allclose(row[0:3], j_e @ delta[i], rtol=1e-6, atol=1e-15)
    assert np.all(row[3:5] == 0.0)                            # the heads keep their servo


def test_convergence_check_accepts_the_default_law_and_refuses_bad_gains(model, config,
                                                                        arc3, tmp_path):
    report = ilc.check_convergence(model, config, 'ff_ccc_ilc', arc3, T)
    # gamma = 0.7: |1 - gamma G| ~ 0.3 where G ~ 1, the worst over frequency below 0.5
    assert 0.25 < report.worst < 0.5
    assert report.values['stuck'] == pytest.approx(1.0 - 0.7, abs=0.02)  # low frequency
    assert report.learning_band > 50.0 and report.q_at_band < 0.05
    # gamma = 2: |1 - 2 G| ~ 1 at low frequency and above it beyond: refused at start-up
    bad = load_controller_config(_gains_file(tmp_path, learning_gain=2.0))
    with pytest.raises(ilc.LearningConvergenceError, match='learning_gain 2') as error:
        ContourController(model, arc3, bad, 'ff_ccc_ilc', T)
    assert error.value.value >= bad.strategy('ff_ccc_ilc').learning.convergence_bound
    assert isinstance(error.value, ValueError)
    # too much phase lead for the loop's lag: diverges around 25 Hz, refused
    late = load_controller_config(_gains_file(tmp_path, lead_steps=12))
    worst = ilc.check_convergence(model, late, 'ff_ccc_ilc', arc3, T, raise_error=False)
    assert worst.worst > 1.0 and 10.0 < max(worst.frequencies.values()) < 60.0
    # a Q cutoff above the Nyquist frequency cannot be built
    with pytest.raises(ilc.LearningConvergenceError, match='Nyquist'):
        ilc.q_filter(load_controller_config(_gains_file(tmp_path, q_cutoff=600.0))
                     .strategy('ff_ccc_ilc').learning, T)
    # the check can be skipped explicitly (then the controller builds)
    ContourController(model, arc3, bad, 'ff_ccc_ilc', T, check_convergence=False)


def test_ilc_converges_on_a_short_arc():
    """The closed loop with the plant, 5 passes of a 2 s arc: pass 1 is ff_ccc (nothing
    learned yet), and the max in-plane contour error of pass 5 is at least 10x below it
    (the model predicts ~0.3 per pass: ~1/80 after four updates; measured ~27x, limited
    by what does not repeat at the pass start)."""
    ilc_run = run_batch('arc', 'ff_ccc_ilc', path_parameters=dict(SHORT_ARC, passes=5))
    errors = [p['max_contour_error_mm'] for p in metrics.pass_metrics(ilc_run)]
    assert len(errors) == 5
    assert errors[4] < errors[0] / 10.0
    assert errors[1] < 0.5 * errors[0] and errors[2] < 0.5 * errors[1]
    plain = run_batch('arc', 'ff_ccc', path_parameters=dict(SHORT_ARC, passes=2))
    first = metrics.pass_metrics(plain)[0]['max_contour_error_mm']
    assert errors[0] == pytest.approx(first, rel=1e-9)     # pass 1: ff_ccc exactly
