"""The fused plant period (ServoPlant._step_fused: one kernel call per control period)
against the separate kernels it replaces (ServoPlant._step_fast) and the numpy reference;
its errors; the controller's step_into; the batch loop (simulate) against the cores'
per-step API."""

import numpy as np
import pytest

from ompr_contour_ctrl.core.controller import OUTPUT_IMAGE, ContourController
from ompr_contour_ctrl.core.controller_config import load_controller_config
from ompr_contour_ctrl.core.trajectories import build_trajectory
from ompr_experiments.core.batch import simulate
from ompr_kinematics.core.jit import HAVE_JIT
from ompr_kinematics.core.parallel import ForwardKinematicsError
from ompr_kinematics.core.robot import OmprRobot
from ompr_sim_plant.core import _plant_kernels
from ompr_sim_plant.core.plant import (MODE_HOLD, STATE_IMAGE, CommandError, PlantCommand,
                                       PlantOptions, PlantState, ServoPlant, state_image)

STATE_FIELDS = ('position', 'velocity', 'true_position', 'true_velocity', 'effort', 'current',
                'platform_position', 'platform_velocity', 'tool_position', 'tool_axis',
                'tool_rotation', 'tool_velocity', 'tool_angular_velocity', 'saturated')

needs_jit = pytest.mark.skipif(not HAVE_JIT, reason='numba is not installed')


def _start(model):
    pm = OmprRobot(model).parallel
    r2 = pm.home_r2 + np.array([0.05, 0.02, 0.0])
    return np.concatenate([pm.leg_lengths(r2), [3.0, 1.9]])


def _commands(q0, steps):
    t = np.arange(steps) * 1e-3
    w = 2.0 * np.pi * 2.0
    amp = np.array([0.002, 0.002, 0.002, 0.01, 0.01])
    pos = q0 + amp * np.sin(w * t)[:, None]
    vel = amp * w * np.cos(w * t)[:, None]
    pos[260:] += np.array([0.02, -0.02, 0.02, 0.2, -0.2])      # a step: the limits
    tff = np.tile([300.0, -350.0, -350.0, 0.0, 0.0], (steps, 1))
    return [PlantCommand(pos[k], np.full(5, 1e-6), vel[k], tff[k], step_index=k)
            for k in range(steps)]


def _bad_commands(q0):
    nan = q0.copy()
    nan[1] = np.nan
    return (PlantCommand(nan), PlantCommand(q0, velocity_feedforward=[0, np.inf, 0, 0, 0]),
            PlantCommand(q0[:4]), PlantCommand(q0, torque_feedforward=np.zeros(6)),
            PlantCommand(None), PlantCommand(q0, mode=7))


def _run(model, options, fused, fast=True, steps=400):
    """Steps with holds (120-134), a latched brake (300-319) and bad commands at 200 and
    330 (each must raise CommandError and change nothing)."""
    q0 = _start(model)
    plant = ServoPlant(model, PlantOptions(**options), fast=fast)
    if fast:
        assert plant._fused == (options.get('dynamics_update', 'period') == 'period')
        plant._fused = plant._fused and fused
    plant.reset(q0)
    states = []
    for k, command in enumerate(_commands(q0, steps)):
        if k in (200, 330):
            before = plant.bank().x.copy(), plant.step_index, plant.state
            for bad in _bad_commands(q0):
                with pytest.raises(CommandError):
                    plant.step(bad)
            assert np.array_equal(plant.bank().x, before[0])
            assert plant.step_index == before[1] and plant.state is before[2]
        if k == 300:
            plant.brake()
        if k == 320:
            plant.release_brake()
        if 120 <= k < 135:
            command = PlantCommand(command.position_reference, mode=MODE_HOLD)
        states.append(plant.step(command).copy())
    return states


def _fields(states, name):
    return np.array([getattr(s, name) for s in states])


@needs_jit
@pytest.mark.parametrize('options', [dict(seed=1), dict(seed=2, dynamics_interval=3),
                                     dict(seed=3, position_noise_std=1e-7,
                                          encoder_resolution=1e-7, tool_pose=False)])
def test_fused_period_equals_the_separate_kernels_bitwise(model, options):
    fused = _run(model, options, True)
    separate = _run(model, options, False)
    for name in STATE_FIELDS:
        assert np.array_equal(_fields(fused, name), _fields(separate, name),
                              equal_nan=True), name
    for name in ('step_index', 'time', 'braking'):
        assert [getattr(s, name) for s in fused] == [getattr(s, name) for s in separate]
    assert any(s.saturated.any() for s in fused)                    # the limited steps ran
    assert sum(s.braking for s in fused) == 15 + 20                 # holds and the brake


@needs_jit
def test_fused_period_matches_the_numpy_reference(model):
    fused = _run(model, dict(seed=1), True)
    reference = _run(model, dict(seed=1), True, fast=False)
    for name in ('true_position', 'platform_position', 'tool_position', 'tool_rotation'):
        a, b = _fields(fused, name), _fields(reference, name)
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max(), name
    for name in ('true_velocity', 'effort', 'current', 'tool_velocity'):
        a, b = _fields(fused, name), _fields(reference, name)
        assert np.abs(a - b).max() <= 1e-9 * np.abs(b).max(), name
    np.testing.assert_array_equal(_fields(fused, 'saturated'), _fields(reference, 'saturated'))


@needs_jit
def test_fused_period_is_the_default_only_where_it_applies(model):
    assert ServoPlant(model, PlantOptions(seed=1))._fused
    assert ServoPlant(model, PlantOptions(seed=1, dynamics_interval=4))._fused
    assert not ServoPlant(model, PlantOptions(seed=1, dynamics_update='inner'))._fused
    assert not ServoPlant(model, PlantOptions(seed=1, disturbance_std=1.0))._fused
    assert not ServoPlant(model, PlantOptions(seed=1), fast=False)._fused


@needs_jit
def test_other_arrays_are_converted_without_compiling_in_the_loop(model):
    q0 = _start(model)
    plant = ServoPlant(model, PlantOptions(seed=1))
    separate = ServoPlant(model, PlantOptions(seed=1))
    separate._fused = False
    signatures = len(_plant_kernels.period_kernel.signatures)
    assert signatures >= 1
    plant.reset(q0)
    separate.reset(q0)
    readonly = q0.copy()
    readonly.setflags(write=False)
    for command in (PlantCommand(list(q0)), PlantCommand(q0.astype(np.float32)),
                    PlantCommand(readonly, velocity_feedforward=np.repeat(q0 * 0, 2)[::2]),
                    PlantCommand(q0, np.zeros(5), np.zeros(5), np.zeros(5))):
        a, b = plant.step(command), separate.step(command)
        for name in STATE_FIELDS:
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert len(_plant_kernels.period_kernel.signatures) == signatures


@needs_jit
@pytest.mark.parametrize('fused', [True, False])
def test_forward_kinematics_failure_leaves_the_plant_as_the_separate_kernels(model, fused):
    """Legs no platform pose reaches: ForwardKinematicsError with the same contents and the
    same plant state after it, on both paths."""
    q0 = _start(model)
    commands = _commands(q0, 20)
    results = []
    for use_fused in (fused, False):
        plant = ServoPlant(model, PlantOptions(seed=1))
        plant._fused = plant._fused and use_fused
        plant.reset(q0)
        for command in commands[:10]:
            plant.step(command)
        plant.bank().q[:3] = [0.2, 3.0, 0.2]
        with pytest.raises(ForwardKinematicsError) as error:
            plant.step(commands[10])
        results.append((error.value.iterations, error.value.residual, error.value.legs,
                        plant.bank().x.copy(), plant.step_index, plant._prepared_brake,
                        plant._hold_changed, plant.bank()._any_mode, plant.bank().brake))
    for a, b in zip(*results):
        assert np.array_equal(a, b, equal_nan=True)
    assert results[0][4] == 10                        # the step did not count


def test_state_image_is_the_flat_array_of_a_copied_state(model):
    plant = ServoPlant(model, PlantOptions(seed=1))
    state = plant.reset(_start(model))
    image = state_image(state)
    assert image is not None and image.shape == (STATE_IMAGE[-1][2],)
    for name, a, b in STATE_IMAGE:
        np.testing.assert_array_equal(image[a:b], np.ravel(getattr(state, name)))
    plant.step(_commands(_start(model), 1)[0], out=state)
    assert state_image(state) is image                            # filled in place
    assert state_image(PlantState()) is None                      # the dataclass's own
    assert state_image(PlantState().copy()) is not None
    state.effort = state.effort.copy()                            # a field bound elsewhere
    assert state_image(state) is None


@pytest.fixture(scope='module')
def short_arc(model):
    task = build_trajectory('arc', duration=0.5)
    return OmprRobot(model).inverse_solution(task)


@needs_jit
def test_step_into_writes_what_step_returns(model, short_arc):
    config = load_controller_config()
    a = ContourController(model, short_arc, config, 'ff_ccc', 1e-3)
    b = ContourController(model, short_arc, config, 'ff_ccc', 1e-3)
    q = short_arc.position[0] + 1e-5
    image = np.full(len(q) + 7, 7.0)
    image[:5] = q
    out = np.empty(OUTPUT_IMAGE[-1][2])
    for k in (0, 1, 2, 250, 499, 600):
        rho = a.step_into(k, image, out)
        expected = b.step(k, q, q * 0)
        assert rho == expected.curvature_radius
        for name, start, stop in OUTPUT_IMAGE:
            np.testing.assert_array_equal(out[start:stop], getattr(expected, name))
    with pytest.raises(ValueError, match='35 output'):
        a.step_into(0, q, out[:30])
    learning = ContourController(model, short_arc, config, 'ff_ccc_ilc', 1e-3,
                                 check_stability=False)
    with pytest.raises(TypeError, match='no learning'):
        learning.step_into(0, q, out)


def _simulate_per_step(model, joints, steps, full):
    """The batch loop on the cores' per-step API: controller.step -> PlantCommand ->
    plant.step (what simulate records, field by field)."""
    controller = ContourController(model, joints, load_controller_config(), 'ff_ccc', 1e-3)
    plant = ServoPlant(model, PlantOptions(control_period=1e-3, seed=0))
    state = plant.reset(joints.position[0])
    rec = {name: [] for name in ('position', 'velocity', 'effort', 'tool_position',
                                 'tool_velocity', 'tool_rotation', 'tool_angular_velocity')}
    out_rec = {name: [] for name, _, _ in OUTPUT_IMAGE}
    rho = []
    for k in range(steps + 1):
        for name in rec:
            rec[name].append(getattr(state, name).copy())
        if k == steps:
            break
        out = controller.step(k, state.position, state.velocity)
        for name in out_rec:
            out_rec[name].append(getattr(out, name).copy())
        rho.append(out.curvature_radius)
        state = plant.step(PlantCommand(out.position_reference, out.compensation,
                                        out.velocity_feedforward, out.torque_feedforward,
                                        step_index=k))
    return ({name: np.array(v) for name, v in rec.items()},
            {name: np.array(v) for name, v in out_rec.items()}, np.array(rho))


@pytest.mark.parametrize('full', [True, False])
def test_simulate_records_what_the_per_step_loop_gives(model, full):
    data, extras = simulate('arc', 'ff_ccc', path_parameters={'duration': 0.5}, full=full)
    steps = data.position.shape[0] - 1
    states, outputs, rho = _simulate_per_step(model, data.joints, steps, full)
    for name in ('position', 'velocity', 'effort', 'tool_position', 'tool_velocity'):
        got = getattr(data, name)
        assert got.flags.c_contiguous
        np.testing.assert_array_equal(got, states[name])
    for name in ('position_reference', 'compensation', 'velocity_feedforward',
                 'torque_feedforward', 'error_world'):
        np.testing.assert_array_equal(getattr(data, name), outputs[name])
    np.testing.assert_array_equal(data.error_magnitude,
                                  np.linalg.norm(outputs['error_world'], axis=1))
    if full:
        for name in ('tool_rotation', 'tool_angular_velocity'):
            np.testing.assert_array_equal(extras[name], states[name])
        for name in ('error_frenet', 'tracking_error_world', 'leg_tracking_error',
                     'compensation_world'):
            np.testing.assert_array_equal(extras[name], outputs[name])
        np.testing.assert_array_equal(extras['curvature_radius'], rho)
    else:
        assert extras is None
