"""The single-sample fast paths of the 1 ms loop against the vectorised numpy references:
kinematics and dynamics kernels (ompr_kinematics.core.fast) and the compiled controller
step (ContourController.step vs step_reference). The kernels run compiled when numba is
installed; their plain Python versions (jit.python_function) are held to the same
results, so the fallback stays correct."""

import copy
import math
import pickle

import numpy as np
import pytest

from ompr_contour_ctrl.core.controller import ContourController, _step_kernel
from ompr_contour_ctrl.core.controller_config import load_controller_config
from ompr_kinematics.core import fast
from ompr_kinematics.core.jit import HAVE_JIT, python_function
from ompr_kinematics.core.parallel import ForwardKinematicsError

RTOL = 1e-12


@pytest.fixture(scope='module')
def fk(model):
    return fast.FastKinematics(model)


def _rel(a, b):
    """Normwise relative difference (max |a - b| over max |b|)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


def _workspace_states(robot, n, seed):
    """Random platform positions over (and beyond) the paper's workspace, random rates."""
    rng = np.random.default_rng(seed)
    pm = robot.parallel
    r2 = pm.home_r2 + rng.uniform(-1.0, 1.0, (n, 3)) * np.array([0.25, 0.25, 0.12])
    r2dot = rng.normal(size=(n, 3)) * rng.choice([1e-4, 1e-2, 0.3], size=(n, 1))
    heads = np.column_stack([math.pi + rng.uniform(-0.45, 0.45, n), rng.uniform(1.8, 2.2, n)])
    return r2, r2dot, heads, rng


# -- kinematics and dynamics kernels ------------------------------------------------------

def test_forward_kinematics_is_bitwise_the_single_sample_newton(robot, fk):
    pm = robot.parallel
    r2, _, _, rng = _workspace_states(robot, 300, 1)
    legs = pm.leg_lengths(r2)
    J = np.empty((3, 3))
    for k in range(r2.shape[0]):
        guess = r2[k] + rng.normal(size=3) * rng.choice([1e-6, 1e-3, 3e-2])
        reference = pm.forward(legs[k], guess)
        got = fk.forward(legs[k], guess, jacobian_out=J)
        assert np.array_equal(got, reference)                    # same floats, same order
        assert _rel(J, pm.jacobian(reference[None])[0]) <= RTOL
        assert np.array_equal(J, pm.jacobian(reference))          # the scalar path's J
    np.testing.assert_array_equal(fk.forward(legs[0]), pm.forward(legs[0]))   # from home


def test_forward_kinematics_failure_raises_like_the_reference(robot, fk):
    with pytest.raises(ForwardKinematicsError) as reference:
        robot.parallel.forward(np.array([5.0, 5.0, 0.1]))
    with pytest.raises(ForwardKinematicsError) as got:
        fk.forward(np.array([5.0, 5.0, 0.1]))
    assert got.value.iterations == reference.value.iterations


def test_leg_space_terms_match_the_vectorised_dynamics(robot, fk):
    r2, r2dot, _, _ = _workspace_states(robot, 400, 2)
    Mq, Cq, Gq = robot.dynamics.leg_space_terms(r2, r2dot)        # batch numpy reference
    worst = 0.0
    for k in range(r2.shape[0]):
        fM, fC, fG = fk.leg_space_terms(r2[k], r2dot[k])
        worst = max(worst, _rel(fM, Mq[k]), _rel(fC, Cq[k]), _rel(fG, Gq[k]))
    assert worst <= RTOL


def test_the_plants_dynamics_kernel_is_leg_space_terms_at_jinv_ldot(robot, fk):
    r2, r2dot, _, _ = _workspace_states(robot, 50, 3)
    J = robot.parallel.jacobian(r2)
    legs_dot = np.einsum('nij,nj->ni', J, r2dot)
    for k in range(r2.shape[0]):
        Jinv = np.linalg.inv(J[k])
        out = np.empty(3), np.empty((3, 3)), np.empty((3, 3)), np.empty(3)
        fast.dynamics_kernel(fk.params, r2[k], np.concatenate([legs_dot[k], [9.0, 9.0]]), Jinv,
                             *out, np.zeros(fast.WORK_SIZE))
        r2d, Mq, Cq, Gq = out
        np.testing.assert_allclose(r2d, Jinv @ legs_dot[k], rtol=0, atol=1e-15)
        ref = robot.dynamics.leg_space_terms(r2[k][None], r2d[None])
        assert max(_rel(a, b[0]) for a, b in zip((Mq, Cq, Gq), ref)) <= RTOL


def test_tool_state_matches_forward_and_tool_velocity(robot, fk):
    r2, r2dot, heads, rng = _workspace_states(robot, 300, 4)
    legs = robot.parallel.leg_lengths(r2)
    q = np.column_stack([legs, heads])
    J = robot.parallel.jacobian(r2)
    qdot = np.column_stack([np.einsum('nij,nj->ni', J, r2dot), rng.normal(size=(300, 2)) * 0.1])
    pose = robot.forward(q, r2_guess=r2)                         # batch numpy reference
    velocity = robot.tool_velocity(q, qdot, r2_guess=r2)
    worst = 0.0
    for k in range(q.shape[0]):
        s = fk.tool_state(q[k], qdot[k], pose.platform_position[k])
        worst = max(worst, _rel(s.position, pose.position[k]), _rel(s.normal, pose.normal[k]),
                    _rel(s.rotation, pose.spindle_rotation[k]),
                    _rel(s.velocity, velocity.velocity[k]),
                    _rel(s.normal_rate, velocity.normal_rate[k]),
                    _rel(s.angular_velocity, velocity.angular_velocity[k]))
    assert worst <= RTOL


def test_forward_tool_kernel_is_forward_then_tool_state(robot, fk):
    r2, r2dot, heads, rng = _workspace_states(robot, 30, 5)
    legs = robot.parallel.leg_lengths(r2)
    for k in range(r2.shape[0]):
        q = np.concatenate([legs[k], heads[k]])
        qdot = rng.normal(size=5) * 0.01
        start = r2[k] - 1e-3 * r2dot[k]
        out_r2, J, Jinv = start.copy(), np.empty((3, 3)), np.empty((3, 3))
        tool = [np.empty(3), np.empty(3), np.empty((3, 3)), np.empty(3), np.empty(3),
                np.empty(3)]
        status, _, _ = fast.forward_tool_kernel(fk.params, q, qdot, out_r2, r2dot[k], 1e-3,
                                                1e-12, 30, 1e-7, True, J, Jinv,
                                                np.zeros(fast.GEOMETRY_SIZE), *tool)
        assert status == 0
        expect = robot.parallel.forward(legs[k], start + 1e-3 * r2dot[k])
        np.testing.assert_array_equal(out_r2, expect)
        np.testing.assert_allclose(Jinv @ J, np.eye(3), atol=1e-13)
        s = fk.tool_state(q, qdot, expect)
        for a, b in zip(tool, (s.position, s.normal, s.rotation, s.velocity, s.normal_rate,
                               s.angular_velocity)):
            np.testing.assert_array_equal(a, b)


def test_the_plain_python_kernels_give_the_compiled_results(robot, fk):
    """The fallback without numba runs the same functions uncompiled."""
    r2, r2dot, heads, _ = _workspace_states(robot, 5, 6)
    par = fk.params
    for k in range(r2.shape[0]):
        a = [np.empty((3, 3)), np.empty((3, 3)), np.empty(3), np.empty((3, 3)),
             np.empty((3, 3)), np.zeros(fast.WORK_SIZE)]
        b = [x.copy() for x in a]
        assert fast.leg_space_kernel(par, r2[k], r2dot[k], *a)
        assert python_function(fast.leg_space_kernel)(par, r2[k], r2dot[k], *b)
        for x, y in zip(a[:5], b[:5]):
            np.testing.assert_allclose(x, y, rtol=1e-14, atol=1e-14 * np.abs(y).max())
        q = np.concatenate([robot.parallel.leg_lengths(r2[k]), heads[k]])
        g1, g2 = np.zeros(fast.GEOMETRY_SIZE), np.zeros(fast.GEOMETRY_SIZE)
        python_function(fast.geometry)(par, *r2[k], g1)
        fast.geometry(par, *r2[k], g2)
        np.testing.assert_array_equal(g1, g2)
        t1 = [np.empty(3), np.empty(3), np.empty((3, 3)), np.empty(3), np.empty(3), np.empty(3)]
        t2 = [x.copy() for x in t1]
        python_function(fast.tool_kernel)(par, q, np.full(5, 0.01), r2[k], g1, *t1)
        fast.tool_kernel(par, q, np.full(5, 0.01), r2[k], g2, *t2)
        for x, y in zip(t1, t2):
            np.testing.assert_allclose(x, y, rtol=1e-14, atol=1e-15)


# -- the controller step ------------------------------------------------------------------

FIELDS = ('position_reference', 'compensation', 'velocity_feedforward', 'torque_feedforward',
          'error_frenet', 'error_world', 'tracking_error_world', 'leg_tracking_error',
          'compensation_world')


# The contour and tracking errors and the compensation are small differences of the joint
# positions (~1 m): the 1-ulp differences of the interpolated reference (a sum in another
# order) give them ~1e-16 m, so they are compared relative to that operand scale.
OPERAND_SCALE = {'compensation': 1.0, 'error_frenet': 1.0, 'error_world': 1.0,
                 'tracking_error_world': 1.0, 'leg_tracking_error': 1.0,
                 'compensation_world': 1.0}


def _compare_controllers(fast_ctrl, ref_ctrl, joints, steps, seed, noise=2e-5):
    """Both controllers on the same measured states (the reference plus noise); returns
    the worst difference of every output relative to its range (or operand scale)."""
    rng = np.random.default_rng(seed)
    got, want = {f: [] for f in FIELDS}, {f: [] for f in FIELDS}
    for k in steps:
        i = min(max(k // 20, 0), joints.position.shape[0] - 1)
        q = joints.position[i] + rng.normal(size=5) * noise
        a = fast_ctrl.step(k, q, q)
        b = ref_ctrl.step(k, q, q)
        assert a.step_index == b.step_index == k
        assert a.curvature_radius == b.curvature_radius
        for f in FIELDS:
            got[f].append(getattr(a, f).copy())
            want[f].append(getattr(b, f).copy())
        fc, rc = fast_ctrl.cross_coupling, ref_ctrl.cross_coupling
        if rc is not None:
            for name in ('integral', 'derivative', 'previous_error', 'output'):
                x, y = getattr(fc, name), getattr(rc, name)
                assert np.abs(x - y).max() <= RTOL, name                 # m, operand ~1 m
    worst = {}
    for f in FIELDS:
        a, b = np.array(got[f]), np.array(want[f])
        worst[f] = float(np.abs(a - b).max() / max(np.abs(b).max(), OPERAND_SCALE.get(f, 0.0),
                                                    1e-300))
    return worst


@pytest.mark.parametrize('strategy', ['pid', 'ccc', 'ff_ccc'])
def test_controller_fast_step_matches_the_reference(model, arc_joints, strategy):
    config = load_controller_config()
    a = ContourController(model, arc_joints, config, strategy, 1e-3)
    b = ContourController(model, arc_joints, config, strategy, 1e-3, fast=False)
    assert a.fast == HAVE_JIT and not b.fast
    if not a.fast:
        a = ContourController(model, arc_joints, config, strategy, 1e-3, fast=True)
    steps = list(range(-3, 400)) + list(range(400, 20010, 37)) + [20000, 20001, 25000]
    worst = _compare_controllers(a, b, arc_joints, steps, 1)
    assert max(worst.values()) <= RTOL, worst


def test_controller_fast_step_other_estimator_and_no_head_errors(model, arc_joints):
    config = load_controller_config()
    config = type(config)(**{**config.__dict__, 'estimator': 'tangential',
                             'include_head_errors': False})
    a = ContourController(model, arc_joints, config, 'ff_ccc', 1e-3, fast=True)
    b = ContourController(model, arc_joints, config, 'ff_ccc', 1e-3, fast=False)
    worst = _compare_controllers(a, b, arc_joints, range(0, 20000, 13), 2)
    assert max(worst.values()) <= RTOL, worst


def test_controller_fast_step_saturates_and_resets_like_the_reference(model, arc_joints):
    """Large errors drive G_c into its output limit (anti-windup branch); reset() clears
    the state on both paths alike."""
    config = load_controller_config()
    a = ContourController(model, arc_joints, config, 'ccc', 1e-3, fast=True)
    b = ContourController(model, arc_joints, config, 'ccc', 1e-3, fast=False)
    worst = _compare_controllers(a, b, arc_joints, range(0, 3000, 3), 3, noise=5e-3)
    assert max(worst.values()) <= RTOL, worst
    limit = b.cross_coupling.limit
    assert np.any(np.isclose(np.abs(b.cross_coupling.output), limit))    # it did saturate
    a.reset()
    b.reset()
    worst = _compare_controllers(a, b, arc_joints, range(0, 600), 4)
    assert max(worst.values()) <= RTOL, worst


def test_controller_fast_step_accepts_lists_and_other_arrays(model, arc_joints):
    config = load_controller_config()
    a = ContourController(model, arc_joints, config, 'ff_ccc', 1e-3, fast=True)
    b = ContourController(model, arc_joints, config, 'ff_ccc', 1e-3, fast=False)
    q = arc_joints.position[10] + 1e-5
    readonly = q.copy()
    readonly.setflags(write=False)
    for value in (list(q), q.astype(np.float32), readonly, np.repeat(q, 2)[::2]):
        x = a.step(200, value, value)
        y = b.step(200, np.asarray(value, float), value)
        for f in FIELDS:
            np.testing.assert_allclose(getattr(x, f), getattr(y, f), rtol=1e-12, atol=1e-15)


def test_controller_outputs_are_fresh_arrays_every_step(model, arc_joints):
    a = ContourController(model, arc_joints, load_controller_config(), 'ff_ccc', 1e-3, fast=True)
    q = arc_joints.position[0]
    first = a.step(0, q, q)
    kept = first.position_reference.copy()
    a.step(500, q + 1e-4, q)
    np.testing.assert_array_equal(first.position_reference, kept)
    assert first.magnitude == pytest.approx(np.linalg.norm(first.error_frenet))


@pytest.mark.skipif(not HAVE_JIT, reason='numba is not installed')
def test_controller_compiles_at_construction_not_in_the_loop(model, arc_joints):
    a = ContourController(model, arc_joints, load_controller_config(), 'ff_ccc', 1e-3)
    before = len(_step_kernel.signatures)
    assert before >= 1
    q = arc_joints.position[0].copy()
    for k in range(50):
        a.step(k, q, q)
    assert len(_step_kernel.signatures) == before


def test_controller_plain_python_kernel_gives_the_compiled_result(model, arc_joints):
    a = ContourController(model, arc_joints, load_controller_config(), 'ff_ccc', 1e-3, fast=True)
    q = arc_joints.position[40] + 1e-5
    for t in (-0.5, 0.0, 0.0375, 7.3, 19.999, 25.0):
        outs, states, rhos = [], [], []
        for kern in (_step_kernel, python_function(_step_kernel)):
            state = [x.copy() for x in np.full((4, 3), 1e-6)]
            out = np.empty(35)
            rhos.append(kern(t, q, a._coefficients, a._values, a._cf, a._ci, *state, False,
                             out))
            outs.append(out)
            states.append(state)
        assert rhos[0] == rhos[1]
        np.testing.assert_allclose(outs[0], outs[1], rtol=1e-14, atol=1e-18)
        np.testing.assert_allclose(np.array(states[0]), np.array(states[1]), rtol=1e-14)


def test_fast_kinematics_pickles(fk, robot):
    r2 = robot.parallel.home_r2 + 0.01
    other = pickle.loads(pickle.dumps(fk))
    for a, b in zip(other.leg_space_terms(r2, np.ones(3) * 0.01),
                    copy.deepcopy(fk).leg_space_terms(r2, np.ones(3) * 0.01)):
        np.testing.assert_array_equal(a, b)
