"""The servo plant with the default robot: gravity holding forces (Fig. 11), determinism,
brake, command checks, mismatch/disturbance/measurement options, tool pose."""

import numpy as np
import pytest

from ompr_kinematics.core.robot import OmprRobot
from ompr_kinematics.core.samples import TaskSamples
from ompr_sim_plant.core.plant import (MODE_HOLD, CommandError, PlantCommand, PlantOptions,
                                       PlantState, ServoPlant)

LINE_X = np.linspace(-0.35, 0.35, 5)      # the paper's 700 mm line in Z = 1097 mm (eq. 57)


@pytest.fixture(scope='module')
def machine(model):
    return OmprRobot(model)


def _line_poses(machine, xs=LINE_X):
    n = xs.size
    S = np.column_stack([xs, np.zeros(n), np.full(n, 1.097)])
    ex = np.tile([1.0, 0.0, 0.0], (n, 1))
    ey = np.tile([0.0, 1.0, 0.0], (n, 1))
    ez = np.tile([0.0, 0.0, 1.0], (n, 1))
    task = TaskSamples(time=np.arange(n, dtype=float), position=S,
                       velocity=np.zeros((n, 3)), acceleration=np.zeros((n, 3)), tangent=ex,
                       normal=ey, binormal=ez, curvature_radius=np.full(n, np.inf),
                       surface_normal=ez)
    joints = machine.inverse_solution(task)
    return joints.position, joints.platform_position, S


@pytest.fixture(scope='module')
def centre_pose(machine):
    q, r2, S = _line_poses(machine, np.array([0.0]))
    return q[0], r2[0], S[0]


def _hold(plant, q0, seconds):
    cmd = PlantCommand(position_reference=q0.copy())
    state = None
    for _ in range(int(round(seconds / plant.T))):
        state = plant.step(cmd)
    return state


def _unload_drives(plant):
    """The drives switched on without any holding current: integrators, currents and
    voltages zero (the robot sags until the loops find the gravity load)."""
    bank = plant.bank()
    for name in ('z_v', 'z_i', 'u_a', 'i', 'i_f'):
        getattr(bank, name)[:] = 0.0


def test_holding_still_needs_the_gravity_forces_of_the_model(model, machine):
    """From drives without holding current, the loops settle on the leg forces G_q of eq.
    (25) at every pose of the paper's line; UPS1 pushes (+) and UPS2, UPS3 pull (-), so
    UPS1's is the largest (signed) driving force, as in Fig. 11."""
    q, r2, _ = _line_poses(machine)
    G = machine.dynamics.static_leg_forces(r2)
    for k in range(q.shape[0]):
        plant = ServoPlant(model, PlantOptions(tool_pose=False))
        plant.reset(q[k])
        _unload_drives(plant)
        state = _hold(plant, q[k], 1.5)
        assert np.allclose(state.effort[:3], G[k], rtol=1e-6, atol=1e-6)
        assert np.max(np.abs(state.true_position - q[k])) < 1e-9
        assert np.max(np.abs(state.true_velocity)) < 1e-8
        assert np.max(np.abs(state.effort[3:])) < 1e-6          # heads carry no gravity (P12)
        f = state.effort[:3]
        assert f[0] > 0 > f[1] and f[2] < 0
        assert f[0] == max(f)


def test_reset_starts_at_rest_on_the_gravity_load(model, centre_pose):
    q0, _, _ = centre_pose
    plant = ServoPlant(model)
    state = plant.reset(q0)
    G = plant.kin.dynamics.static_leg_forces(state.platform_position)
    assert np.allclose(state.effort[:3], G, rtol=1e-12)
    assert np.array_equal(state.true_position, q0)
    state = _hold(plant, q0, 0.2)
    assert np.max(np.abs(state.true_position - q0)) < 1e-12
    assert np.allclose(state.effort[:3], G, rtol=1e-9)
    assert state.step_index == 200 and state.time == pytest.approx(0.2)


def test_first_command_with_feedforward_starts_bumpless(model, centre_pose):
    """The drives start from the equilibrium that includes the first command's torque
    feedforward (P16): a feedforward of the gravity forces at rest moves nothing, and the
    integrators do not add the gravity a second time."""
    q0, _, _ = centre_pose
    plant = ServoPlant(model)
    state = plant.reset(q0)
    gravity = np.concatenate([state.effort[:3], np.zeros(2)])
    cmd = PlantCommand(position_reference=q0.copy(), torque_feedforward=gravity)
    deviation = 0.0
    for _ in range(300):
        state = plant.step(cmd)
        deviation = max(deviation, np.max(np.abs(state.true_position - q0)))
    assert deviation < 1e-12
    assert np.allclose(state.effort[:3], gravity[:3], rtol=1e-9)
    # Switching the same feedforward on later is the bump that the start avoids.
    late = ServoPlant(model)
    late.reset(q0)
    _hold(late, q0, 0.05)
    bump = 0.0
    for _ in range(300):
        moved = late.step(cmd)
        bump = max(bump, np.max(np.abs(moved.true_position[:3] - q0[:3])))
    assert bump > 1e-6


def test_mass_mismatch_and_disturbance_change_the_holding_forces(model, centre_pose):
    q0, r2, _ = centre_pose
    G = OmprRobot(model).dynamics.static_leg_forces(r2)
    d = np.array([20.0, -10.0, 5.0, 0.5, -0.3])
    plant = ServoPlant(model, PlantOptions(mass_scale=1.1, disturbance_force=d,
                                           tool_pose=False))
    plant.reset(q0)
    _unload_drives(plant)
    state = _hold(plant, q0, 1.5)
    assert np.allclose(state.effort[:3], 1.1 * G + d[:3], rtol=1e-6)
    # the heads creep into their steady state through the steep Coulomb zone (|v| << v_s)
    assert np.allclose(state.effort[3:], d[3:], rtol=1e-3)


def _run(plant, q0, steps, amplitude=(0.002, -0.002, 0.001, 0.01, -0.01)):
    out = []
    w = 2 * np.pi * 2.0
    for k in range(steps):
        t = k * plant.T
        cmd = PlantCommand(position_reference=q0 + np.array(amplitude) * np.sin(w * t),
                           velocity_feedforward=np.array(amplitude) * w * np.cos(w * t))
        out.append(plant.step(cmd))
    return out


_FIELDS = ('position', 'velocity', 'true_position', 'true_velocity', 'effort', 'current',
           'platform_position', 'tool_position', 'tool_velocity')


def test_lockstep_determinism_same_seed_bitwise_identical(model, centre_pose):
    q0, _, _ = centre_pose
    options = dict(seed=7, position_noise_std=1e-7, velocity_noise_std=1e-5,
                   encoder_resolution=[1e-8, 1e-8, 1e-8, 1e-6, 1e-6],
                   disturbance_std=[5.0, 5.0, 5.0, 0.1, 0.1], disturbance_amplitude=2.0,
                   disturbance_frequency=0.5, mismatch_std=0.05)
    a = ServoPlant(model, PlantOptions(**options))
    b = ServoPlant(model, PlantOptions(**options))
    a.reset(q0)
    b.reset(q0)
    sa = _run(a, q0, 60)
    sb = _run(b, q0, 60)
    for x, y in zip(sa, sb):
        for name in _FIELDS:
            assert np.array_equal(getattr(x, name), getattr(y, name)), name
    # a reset plant repeats itself exactly
    a.reset(q0)
    sc = _run(a, q0, 60)
    for x, y in zip(sa, sc):
        for name in _FIELDS:
            assert np.array_equal(getattr(x, name), getattr(y, name)), name
    # another seed: other noise, other measured states
    c = ServoPlant(model, PlantOptions(**dict(options, seed=8)))
    c.reset(q0)
    sd = _run(c, q0, 60)
    assert not np.array_equal(sa[-1].position, sd[-1].position)
    assert not np.array_equal(sa[-1].true_position, sd[-1].true_position)   # disturbances


def test_noise_changes_only_the_measurement(model, centre_pose):
    q0, _, _ = centre_pose
    clean = ServoPlant(model, PlantOptions(tool_pose=False))
    noisy = ServoPlant(model, PlantOptions(seed=3, position_noise_std=1e-6,
                                           velocity_noise_std=1e-4, tool_pose=False))
    clean.reset(q0)
    noisy.reset(q0)
    s1 = _run(clean, q0, 30)
    s2 = _run(noisy, q0, 30)
    assert np.array_equal(s1[-1].true_position, s2[-1].true_position)
    dev = np.array([s.position - s.true_position for s in s2])
    assert 0.3e-6 < dev.std() < 3e-6
    assert np.array_equal(s1[-1].position, s1[-1].true_position)


def test_encoder_quantisation(model, centre_pose):
    q0, _, _ = centre_pose
    res = np.array([1e-6, 2e-6, 5e-7, 1e-4, 1e-4])
    plant = ServoPlant(model, PlantOptions(encoder_resolution=res, tool_pose=False))
    previous = plant.reset(q0)
    for s in _run(plant, q0, 20):
        counts = s.position / res
        assert np.allclose(counts, np.round(counts), rtol=0, atol=1e-6)
        assert np.all(np.abs(s.position - s.true_position) <= 0.5 * res * (1 + 1e-9))
        # the encoder's speed: counts per period (P19), within one count of the true mean
        assert np.array_equal(s.velocity, (s.position - previous.position) / plant.T)
        true_mean = (s.true_position - previous.true_position) / plant.T
        assert np.all(np.abs(s.velocity - true_mean) <= res / plant.T * (1 + 1e-9))
        previous = s


def test_bad_commands_are_refused_and_change_nothing(model, centre_pose):
    q0, _, _ = centre_pose
    plant = ServoPlant(model, PlantOptions(tool_pose=False))
    plant.reset(q0)
    before = plant.bank().get_state()
    bad = q0.copy()
    bad[2] = np.nan
    for cmd in (PlantCommand(position_reference=bad),
                PlantCommand(position_reference=q0, velocity_feedforward=[0.0, np.inf, 0, 0, 0]),
                PlantCommand(position_reference=q0[:4]),
                PlantCommand(position_reference=q0, torque_feedforward=np.zeros(6)),
                PlantCommand(position_reference=None),
                PlantCommand(position_reference=q0, mode=7)):
        with pytest.raises(CommandError):
            plant.step(cmd)
    assert plant.step_index == 0
    assert np.array_equal(plant.bank().get_state(), before)


def test_brake_stops_every_axis_under_the_current_limit(model, centre_pose):
    q0, _, _ = centre_pose
    plant = ServoPlant(model, PlantOptions(tool_pose=False))
    plant.reset(q0)
    v = np.array([0.05, -0.04, 0.03, 0.2, -0.2])
    for k in range(300):                                   # moving at v
        plant.step(PlantCommand(position_reference=q0 + v * k * plant.T,
                                velocity_feedforward=v))
    assert np.allclose(plant.state.true_velocity, v, rtol=0.02)
    states = plant.brake_to_rest(max_time=1.0, velocity_tolerance=1e-5)
    assert states[-1].braking
    assert np.max(np.abs(states[-1].true_velocity)) < 1e-5
    limits = np.array([c.current_limit for c in plant.constants])
    assert np.all(np.abs(plant.bank().current_command()) <= limits)
    peak = np.max(np.abs([s.current for s in states]), axis=0)
    assert np.all(peak <= 1.1 * limits)
    # stopped within 50 ms to 1 % of the speed; then the heads creep through the steep
    # Coulomb zone (an over-damped 0.16 s pole of the speed PI against the friction, P11)
    assert np.all(np.abs(states[49].true_velocity) < 0.01 * np.abs(v))
    # it stays stopped, commands are ignored while the brake is latched
    rest = states[-1].true_position.copy()
    for _ in range(200):
        s = plant.step(PlantCommand(position_reference=q0))
    assert np.max(np.abs(s.true_position - rest)) < 1e-5
    assert np.max(np.abs(s.true_velocity[:3])) < 1e-9
    # the heads creep to rest through the steep Coulomb zone (a 0.16 s pole, P11)
    assert np.max(np.abs(s.true_velocity[3:])) < 1e-5


def test_hold_mode_command_brakes_for_that_period(model, centre_pose):
    q0, _, _ = centre_pose
    plant = ServoPlant(model, PlantOptions(tool_pose=False))
    plant.reset(q0)
    s = plant.step(PlantCommand(position_reference=q0 + 0.01, mode=MODE_HOLD))
    assert s.braking
    assert np.max(np.abs(s.true_position - q0)) < 1e-9          # the reference was ignored
    s = plant.step(PlantCommand(position_reference=q0))
    assert not s.braking


def test_tool_pose_is_the_forward_kinematics_of_the_true_state(model, machine, centre_pose):
    q0, _, S = centre_pose
    plant = ServoPlant(model)
    state = plant.reset(q0)
    assert np.allclose(state.tool_position, S, atol=1e-9)
    assert np.allclose(state.tool_axis, [0.0, 0.0, 1.0], atol=1e-9)
    assert np.allclose(state.tool_rotation[:, 2], state.tool_axis, atol=1e-12)
    states = _run(plant, q0, 40)
    from scipy.spatial.transform import Rotation
    for before, s in zip(states[-4:], states[-3:]):
        pose = machine.forward(s.true_position)
        assert np.allclose(s.tool_position, pose.position, atol=1e-12)
        # the twist is the tool's mean over the period (P19): the pose change over T
        assert np.allclose(s.tool_velocity, (s.tool_position - before.tool_position) / plant.T,
                           rtol=0, atol=1e-12)
        turn = Rotation.from_matrix(s.tool_rotation @ before.tool_rotation.T).as_rotvec()
        assert np.allclose(s.tool_angular_velocity, turn / plant.T, rtol=0, atol=1e-9)
        # ... which is the instantaneous velocity at mid-period to second order
        mid = [machine.tool_velocity(x.true_position, x.true_velocity) for x in (before, s)]
        v_mid = 0.5 * (mid[0].velocity + mid[1].velocity)
        w_mid = 0.5 * (mid[0].angular_velocity + mid[1].angular_velocity)
        assert np.allclose(s.tool_velocity, v_mid, rtol=0, atol=1e-3 * np.abs(v_mid).max())
        assert np.allclose(s.tool_angular_velocity, w_mid, rtol=0,
                           atol=1e-3 * np.abs(w_mid).max())


def test_step_fills_a_given_state_in_place(model, centre_pose):
    q0, _, _ = centre_pose
    plant = ServoPlant(model, PlantOptions(tool_pose=False))
    plant.reset(q0)
    out = PlantState()
    result = plant.step(PlantCommand(position_reference=q0), out=out)
    assert result is out and out.step_index == 1


def test_options_are_validated(model):
    with pytest.raises(ValueError):
        ServoPlant(model, PlantOptions(inner_steps=0))
    with pytest.raises(ValueError):
        ServoPlant(model, PlantOptions(position_noise_std=-1.0))
    with pytest.raises(ValueError):
        ServoPlant(model, PlantOptions(dynamics_update='sometimes'))
    with pytest.raises(ValueError):
        ServoPlant(model, PlantOptions(encoder_resolution=[1e-6] * 4))
    # the explicit Coulomb friction must be resolved by the inner step (P11)
    with pytest.raises(ValueError, match='too steep'):
        ServoPlant(model, PlantOptions(inner_steps=1))
    ServoPlant(model, PlantOptions(inner_steps=1, friction_velocity=5e-3))
