"""The compiled servo plant against the numpy reference: the coupled servo bank period
(ServoBank.run_period vs prepare_coupled/step_coupled/finish_coupled), the whole plant
step in every option (ServoPlant(fast=True) vs fast=False) and the closed loop with the
controller; determinism and no JIT compilation inside the loop."""

import copy
import pickle

import numpy as np
import pytest

from ompr_contour_ctrl.core.controller import ContourController
from ompr_contour_ctrl.core.controller_config import load_controller_config
from ompr_contour_ctrl.core.trajectories import build_trajectory
from ompr_kinematics.core import fast as fastkin
from ompr_kinematics.core.jit import HAVE_JIT
from ompr_kinematics.core.robot import OmprRobot
from ompr_sim_plant.core import _plant_kernels, _servo_kernels
from ompr_sim_plant.core.plant import (MODE_HOLD, CommandError, PlantCommand, PlantOptions,
                                       PlantState, ServoPlant)
from ompr_sim_plant.core.servo_bank import ServoBank

STATE_FIELDS = ('position', 'velocity', 'true_position', 'true_velocity', 'effort', 'current',
                'platform_position', 'platform_velocity', 'tool_position', 'tool_axis',
                'tool_rotation', 'tool_velocity', 'tool_angular_velocity')


@pytest.fixture(scope='module')
def bank(model):
    constants = tuple(model.servo)
    b = ServoBank(constants, [250.0, 260.0, 270.0, 0.5, 0.5], [150.0] * 3 + [2.0] * 2, 2e-4,
                  coupled=range(3))
    b.set_friction([40.0] * 3 + [3.0] * 2, [1e-3] * 5)
    b.reset_at_rest(np.array([0.8, 0.85, 0.86, 3.0, 2.0]), np.zeros(5))
    return b


def _random_load_map(rng):
    P = rng.normal(size=(3, 6)) * np.array([50.0] * 3 + [5.0] * 3)
    p0 = rng.normal(size=5) * 10.0
    Q = np.eye(5)
    Q[:3, :3] += rng.normal(size=(3, 3)) * 0.1
    return P, p0, Q


def _reference_period(b, P, p0, Q, steps):
    b.prepare_coupled(P, p0, Q)
    for _ in range(steps):
        b.step_coupled()
    b.finish_coupled()


def _fast_period(b, P, p0, Q, steps):
    b._Pcc[...] = P
    b._p0[...] = p0
    b._Q[...] = Q
    b.run_period(steps, 1)


# -- the servo bank -----------------------------------------------------------------------

def test_bank_period_matches_the_reference_step_by_step(bank):
    """One inner step from the same state, linear and saturated: every state within 1e-12
    of the sum of the magnitudes of its terms (|Mz| |[x f f_prev 1]|: the states are
    differences of large terms, e.g. a velocity near rest), modes and counts equal."""
    rng = np.random.default_rng(1)
    ref = copy.deepcopy(bank)
    saturated = 0
    for k in range(300):
        P, p0, Q = _random_load_map(rng)
        ref.brake = k % 40 == 20
        ref.r[:] = ref.q + rng.normal(size=5) * (0.02 if k % 3 == 0 else 1e-5)
        ref.v_ff[:] = rng.normal(size=5) * 1e-3
        ref.i_ff[:] = rng.normal(size=5) * 0.1
        got = copy.deepcopy(ref)
        _reference_period(ref, P, p0, Q, 1)
        scale = (np.abs(ref._Mz) @ np.abs(got.xa))[:ref.ns] + np.abs(ref.x)
        _fast_period(got, P, p0, Q, 1)
        assert np.all(np.abs(got.x - ref.x) <= 1e-12 * scale)
        np.testing.assert_array_equal(got.modes, ref.modes)
        np.testing.assert_array_equal(got.saturation_count, ref.saturation_count)
        saturated += bool(ref.modes.any())
    assert saturated > 20                          # the slow path ran


def test_bank_periods_track_the_reference_over_a_run(bank):
    rng = np.random.default_rng(2)
    ref, got = copy.deepcopy(bank), copy.deepcopy(bank)
    for k in range(200):
        P, p0, Q = _random_load_map(rng)
        r = ref.q + rng.normal(size=5) * 1e-4
        for b in (ref, got):
            b.brake = k % 50 == 25
            b.r[:] = r
        _reference_period(ref, P, p0, Q, 5)
        _fast_period(got, P, p0, Q, 5)
        assert np.abs(got.q - ref.q).max() <= 1e-12 * np.abs(ref.q).max()
    np.testing.assert_array_equal(got.saturation_count, ref.saturation_count)


def test_bank_inputs_only_period_and_mixed_use(bank):
    """fold=2 (new inputs, same matrices) and numpy methods after run_period (and the
    other way round) see the same folded step."""
    rng = np.random.default_rng(3)
    ref, got = copy.deepcopy(bank), copy.deepcopy(bank)
    P, p0, Q = _random_load_map(rng)
    _reference_period(ref, P, p0, Q, 5)
    _fast_period(got, P, p0, Q, 5)
    p0b = p0 + 1.0
    for b in (ref, got):
        b.r[:] += 1e-4
    ref.prepare_inputs(p0b)
    for _ in range(5):
        ref.step_coupled()
    ref.finish_coupled()
    got._p0[...] = p0b
    got.run_period(5, 2)
    np.testing.assert_allclose(got.x, ref.x, rtol=0, atol=1e-9 * np.abs(ref.x).max())
    for _ in range(5):                             # numpy steps after the kernel's fold
        ref.step_coupled()
        got.step_coupled()
    ref.finish_coupled()
    got.finish_coupled()
    np.testing.assert_allclose(got.x, ref.x, rtol=0, atol=1e-9 * np.abs(ref.x).max())
    got.prepare_coupled(P, p0, Q)                  # the kernel after the numpy fold
    ref.prepare_coupled(P, p0, Q)
    got.run_period(5, 0)
    for _ in range(5):
        ref.step_coupled()
    ref.finish_coupled()
    np.testing.assert_allclose(got.x, ref.x, rtol=0, atol=1e-9 * np.abs(ref.x).max())
    with pytest.raises(RuntimeError):
        got.brake = True
        got.run_period(1, 2)                       # a brake change needs the fold


def test_bank_copies_keep_their_arrays_in_the_arena(bank):
    for other in (copy.deepcopy(bank), pickle.loads(pickle.dumps(bank))):
        for name in ('xa', 'buf', 'q', 'v', 'r', 'F_ext', '_Mz', '_Pcc', 'modes'):
            arena = other._ints if name == 'modes' else other._work
            assert np.shares_memory(getattr(other, name), arena.data), name
        np.testing.assert_array_equal(other.x, bank.x)


# -- the plant ----------------------------------------------------------------------------

def _start(model):
    pm = OmprRobot(model).parallel
    r2 = pm.home_r2 + np.array([0.05, 0.02, 0.0])
    return np.concatenate([pm.leg_lengths(r2), [3.0, 1.9]])


def _commands(q0, steps, amp=(0.002, 0.002, 0.002, 0.01, 0.01), jump_at=None):
    t = np.arange(steps) * 1e-3
    w = 2.0 * np.pi * 2.0
    amp = np.array(amp)
    pos = q0 + amp * np.sin(w * t)[:, None]
    vel = amp * w * np.cos(w * t)[:, None]
    if jump_at is not None:
        pos[jump_at:] += np.array([0.02, -0.02, 0.02, 0.2, -0.2])   # a step: saturation
    tff = np.tile([300.0, -350.0, -350.0, 0.0, 0.0], (steps, 1))
    return [PlantCommand(pos[k], np.full(5, 1e-6), vel[k], tff[k], step_index=k)
            for k in range(steps)]


def _run(model, fast, options, commands, q0, out=None, holds=()):
    plant = ServoPlant(model, PlantOptions(**options), fast=fast)
    assert plant.fast == fast
    plant.reset(q0)
    states = []
    for k, command in enumerate(commands):
        if k in holds:
            command = PlantCommand(command.position_reference, mode=MODE_HOLD)
        state = plant.step(command, out)
        states.append(state.copy() if out is not None else state)
    return plant, states


def _assert_states_close(got, ref):
    """Positions and the tool to 1e-12 of their range; rates, currents and forces (which
    the stiff current and speed loops make ~1e3 x more sensitive to rounding) to 1e-9."""
    for name in STATE_FIELDS:
        a = np.array([getattr(s, name) for s in got])
        b = np.array([getattr(s, name) for s in ref])
        if np.all(np.isnan(b)):
            assert np.all(np.isnan(a)), name
            continue
        tol = 1e-12 if name in ('position', 'true_position', 'platform_position',
                                'tool_position', 'tool_axis', 'tool_rotation') else 1e-9
        assert np.abs(a - b).max() <= tol * np.abs(b).max(), name
    for name in ('step_index', 'time', 'braking'):
        assert [getattr(s, name) for s in got] == [getattr(s, name) for s in ref], name
    np.testing.assert_array_equal([s.saturated for s in got], [s.saturated for s in ref])


OPTION_SETS = [
    dict(seed=1),
    dict(seed=2, dynamics_interval=5),
    dict(seed=3, dynamics_update='inner', inner_steps=3),
    dict(seed=4, mass_scale=1.1, mismatch_std=0.05, disturbance_force=[5, -5, 5, 0.1, 0.1],
         disturbance_std=2.0, disturbance_amplitude=[3, 3, 3, 0, 0],
         disturbance_frequency=0.5),
    dict(seed=5, encoder_resolution=[1e-7, 1e-7, 1e-7, 1e-5, 1e-5],
         position_noise_std=1e-7, velocity_noise_std=1e-6, tool_pose=False),
]


@pytest.mark.parametrize('options', OPTION_SETS)
def test_plant_fast_step_matches_the_numpy_step(model, options):
    q0 = _start(model)
    commands = _commands(q0, 400, jump_at=250)
    holds = range(120, 135)
    _, ref = _run(model, False, options, commands, q0, holds=holds)
    fast_plant, got = _run(model, True, options, commands, q0, holds=holds)
    _assert_states_close(got, ref)
    assert any(s.saturated.any() for s in ref)               # the slow path ran
    assert any(s.braking for s in ref)


def test_plant_fast_step_fills_a_given_state_like_a_new_one(model):
    q0 = _start(model)
    commands = _commands(q0, 100)
    _, fresh = _run(model, True, dict(seed=1), commands, q0)
    _, filled = _run(model, True, dict(seed=1), commands, q0, out=PlantState())
    for a, b in zip(fresh, filled):
        for name in STATE_FIELDS:
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert all(isinstance(s, PlantState) for s in fresh)
    assert fresh[0].tool_rotation.shape == (3, 3)
    kept = fresh[10].true_position.copy()
    np.testing.assert_array_equal(fresh[10].true_position, kept)   # later steps wrote elsewhere


def test_plant_fast_step_is_bitwise_deterministic(model):
    q0 = _start(model)
    commands = _commands(q0, 300, jump_at=200)
    options = dict(seed=7, disturbance_std=1.0, position_noise_std=1e-7)
    _, a = _run(model, True, options, commands, q0)
    plant, b = _run(model, True, options, commands, q0)
    for name in STATE_FIELDS:
        assert np.array_equal(np.array([getattr(s, name) for s in a]),
                              np.array([getattr(s, name) for s in b]), equal_nan=True), name
    plant.reset(q0)                                   # a reset plant repeats itself
    again = [plant.step(c) for c in commands]
    for name in STATE_FIELDS:
        assert np.array_equal(np.array([getattr(s, name) for s in a]),
                              np.array([getattr(s, name) for s in again]), equal_nan=True)


def test_plant_fast_step_refuses_bad_commands_and_accepts_other_arrays(model):
    q0 = _start(model)
    plant = ServoPlant(model, PlantOptions(seed=1), fast=True)
    ref = ServoPlant(model, PlantOptions(seed=1), fast=False)
    plant.reset(q0)
    ref.reset(q0)
    before = plant.bank().x.copy()
    bad = q0.copy()
    bad[2] = np.nan
    for command in (PlantCommand(bad), PlantCommand(q0, torque_feedforward=[0.0] * 4),
                    PlantCommand(q0, mode=7), PlantCommand(None)):
        with pytest.raises(CommandError):
            plant.step(command)
    np.testing.assert_array_equal(plant.bank().x, before)
    assert plant.step_index == 0
    readonly = q0.copy()
    readonly.setflags(write=False)
    for command in (PlantCommand(list(q0)), PlantCommand(q0.astype(np.float32)),
                    PlantCommand(readonly, velocity_feedforward=np.repeat(q0 * 0, 2)[::2])):
        a, b = plant.step(command), ref.step(command)
        np.testing.assert_allclose(a.true_position, b.true_position, rtol=1e-13)


def test_plant_brake_to_rest_on_the_fast_path(model):
    q0 = _start(model)
    plant, _ = _run(model, True, dict(seed=1), _commands(q0, 100), q0)
    states = plant.brake_to_rest(max_time=1.0)
    assert all(s.braking for s in states)
    assert np.abs(states[-1].true_velocity).max() < 1e-3


def test_plant_copies_keep_their_arrays_in_the_arena(model):
    q0 = _start(model)
    plant, _ = _run(model, True, dict(seed=1), _commands(q0, 20), q0)
    other = pickle.loads(pickle.dumps(plant))
    assert np.shares_memory(other._r2, other._arena.data)
    commands = _commands(q0, 20)
    for c in commands:
        a, b = plant.step(c), other.step(c)
        np.testing.assert_array_equal(a.tool_position, b.tool_position)


@pytest.mark.skipif(not HAVE_JIT, reason='numba is not installed')
def test_plant_compiles_at_construction_not_in_the_loop(model):
    """Every kernel the step uses has its machine code after ServoPlant() (compiled or
    loaded from numba's cache in _warm_up); stepping adds no specialisation."""
    kernels = [_plant_kernels.command_kernel, _plant_kernels.load_map_kernel,
               _plant_kernels.output_kernel, _servo_kernels.bank_period,
               fastkin.dynamics_kernel, fastkin.forward_tool_kernel]
    q0 = _start(model)
    plant = ServoPlant(model, PlantOptions(seed=1))
    counts = [len(k.signatures) for k in kernels]
    assert all(counts)
    plant.reset(q0)
    out = PlantState()
    for k, command in enumerate(_commands(q0, 60, jump_at=30)):
        plant.step(command, out if k % 2 else None)
    plant.step(None)
    assert [len(k.signatures) for k in kernels] == counts


# -- the closed loop ----------------------------------------------------------------------

def _closed_loop(model, joints, fast, steps):
    controller = ContourController(model, joints, load_controller_config(), 'ff_ccc', 1e-3,
                                   fast=fast)
    plant = ServoPlant(model, PlantOptions(control_period=1e-3, seed=1), fast=fast)
    state = plant.reset(joints.position[0])
    tool = np.empty((steps, 3))
    for k in range(steps):
        out = controller.step(k, state.position, state.velocity)
        state = plant.step(PlantCommand(out.position_reference, out.compensation,
                                        out.velocity_feedforward, out.torque_feedforward,
                                        step_index=k))
        tool[k] = state.tool_position
    return tool


def test_closed_loop_fast_matches_numpy_and_repeats_bitwise(model):
    joints = OmprRobot(model).inverse_solution(build_trajectory('arc'))
    ref = _closed_loop(model, joints, False, 1500)
    a = _closed_loop(model, joints, True, 1500)
    b = _closed_loop(model, joints, True, 1500)
    assert np.abs(a - ref).max() <= 1e-12                       # m
    assert np.array_equal(a, b)


_FALLBACK_SCRIPT = r'''
import numpy as np
from ompr_kinematics.core.jit import HAVE_JIT
from ompr_kinematics.core.robot import OmprRobot
from ompr_kinematics.core.robot_model import load_robot
from ompr_contour_ctrl.core.controller import ContourController
from ompr_contour_ctrl.core.controller_config import load_controller_config
from ompr_contour_ctrl.core.trajectories import build_trajectory
from ompr_sim_plant.core.plant import PlantCommand, PlantOptions, ServoPlant
assert not HAVE_JIT
model = load_robot()
joints = OmprRobot(model).inverse_solution(build_trajectory('arc'))
tools = []
for fast in (True, False):
    c = ContourController(model, joints, load_controller_config(), 'ff_ccc', 1e-3,
                          fast=fast)
    p = ServoPlant(model, PlantOptions(seed=1), fast=fast)
    assert c.fast == fast and p.fast == fast
    s = p.reset(joints.position[0])
    tool = []
    for k in range(25):
        o = c.step(k, s.position, s.velocity)
        s = p.step(PlantCommand(o.position_reference, o.compensation,
                                o.velocity_feedforward, o.torque_feedforward))
        tool.append(s.tool_position.copy())
    tools.append(np.array(tool))
print(float(np.abs(tools[0] - tools[1]).max()))
'''


def test_without_numba_the_kernels_run_as_plain_python():
    """OMPR_DISABLE_JIT=1 (as without numba): the default is the numpy path, fast=True runs
    the uncompiled kernels, and both agree."""
    import os
    import subprocess
    import sys
    env = dict(os.environ, OMPR_DISABLE_JIT='1')
    done = subprocess.run([sys.executable, '-c', _FALLBACK_SCRIPT], env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert float(done.stdout.strip().splitlines()[-1]) <= 1e-12
