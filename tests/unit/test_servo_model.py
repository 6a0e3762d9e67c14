"""One servo axis of Fig. 8 alone (rigid load, no robot): the servo model of
ompr_kinematics.core.servo_model (eq. 36, state space, exact discretisation) against the
continuous closed loop built from the block diagram (support.servo_loops, scipy.signal),
and the stepped axes of ompr_sim_plant.core.servo_bank (ServoBranch, ServoBank): ramp lag
theory, limits and braking.

Tolerances (assumption P5): for inputs held over the inner step the discretisation is exact,
so a step response matches the continuous transfer function to rounding (stated: 1e-9 of
the step); a ramp sampled at the inner-step midpoints matches the continuous ramp response
to 3e-9 m (the zero-mean sawtooth of amplitude v h / 2 is filtered by the ~10 Hz loop).
"""

import numpy as np
import pytest
from scipy import signal
from support import LEG_LOAD_MASS, servo_axis, servo_loops

from ompr_kinematics.core.servo_model import (closed_loop_tf, continuous_matrices, discretise,
                                              discretise_foh)
from ompr_sim_plant.core.servo_bank import ServoBank, ServoBranch

H = 1e-4                  # inner step (1 ms / 10)


@pytest.mark.parametrize('axis', ['ups1', 'head_psi'])
def test_corrected_eq36_equals_nested_block_diagram(model, axis):
    c, mass, viscous = servo_axis(model, axis)
    num, den = closed_loop_tf(c, mass, viscous)
    nn, nd = servo_loops(c, mass, viscous)[0]
    w = np.logspace(-1, 4.5, 400)
    _, h1 = signal.freqs(num, den, worN=w)
    _, h2 = signal.freqs(nn, nd, worN=w)
    assert np.max(np.abs(h1 - h2) / np.abs(h2)) < 1e-8
    assert abs(np.polyval(num, 0.0) / np.polyval(den, 0.0) - 1.0) < 1e-12    # DC gain 1


def test_paper_eq36_signs_give_negative_dc_gain(model):
    """Eq. (36) as printed: (1 - G2G3G4G6)(1 - G4G5Ke) s - G s - G Kp in the denominator
    gives q/r(0) = -1 (P1): the signs cannot be right, the corrected form has +1."""
    c, mass, viscous = servo_axis(model, 'ups1')

    def g(s):
        G1 = c.K_pv * (1 + 1 / (c.tau_v * s))
        G2 = c.K_pl * (1 + 1 / (c.tau_l * s))
        G3 = c.K_w / (c.T_w * s + 1)
        G4 = 1 / (c.L * s + c.R)
        G5 = c.efficiency * c.transmission * c.K_T / (
            (c.reflected_inertia + mass) * s + c.reflected_damping + viscous)
        G6 = c.K_h / (c.T_h * s + 1)
        Ke = c.K_e * c.transmission
        F = G1 * G2 * G3 * G4 * G5
        paper = F * c.K_p / ((1 - G2 * G3 * G4 * G6) * (1 - G4 * G5 * Ke) * s - F * s
                             - F * c.K_p)
        ours = F * c.K_p / ((1 + G2 * G3 * G4 * G6 + G4 * G5 * Ke) * s + F * s + F * c.K_p)
        return paper, ours

    paper, ours = g(1e-6)
    assert abs(paper + 1.0) < 1e-3
    assert abs(ours - 1.0) < 1e-3


@pytest.mark.parametrize('axis', ['ups1', 'head_phi'])
def test_state_space_poles_equal_transfer_function_poles(model, axis):
    c, mass, viscous = servo_axis(model, axis)
    A, _ = continuous_matrices(c, mass, viscous)
    _, den = closed_loop_tf(c, mass, viscous)
    assert np.allclose(np.sort_complex(np.linalg.eigvals(A)), np.sort_complex(np.roots(den)),
                       rtol=1e-7)
    # well damped: every complex pair zeta >= 0.6, all poles in the left half plane
    poles = np.roots(den)
    assert np.all(poles.real < 0)
    pairs = poles[np.abs(poles.imag) > 1e-6]
    assert np.all(-pairs.real / np.abs(pairs) >= 0.6)


# -- step and ramp responses -----------------------------------------------------------------

def _simulate(c, mass, viscous, t, reference, v_ff=None):
    branch = ServoBranch(c, H, load_mass=mass, load_viscous=viscous)
    branch.reset(0.0)
    q = np.empty(t.size)
    q[0] = branch.position
    for k in range(1, t.size):
        branch.step(reference[k - 1], 0.0 if v_ff is None else v_ff[k - 1])
        q[k] = branch.position
    return q, branch


@pytest.mark.parametrize('axis,step', [('ups1', 5e-4), ('ups3', -3e-4), ('head_psi', 0.01)])
def test_step_response_matches_continuous_transfer_function(model, axis, step):
    c, mass, viscous = servo_axis(model, axis)
    t = np.arange(0, 3001) * H                      # 0.3 s
    q, branch = _simulate(c, mass, viscous, t, np.full(t.size, step))
    assert branch.bank.saturation_count[0] == 0     # the linear regime
    num, den = closed_loop_tf(c, mass, viscous)
    _, y, _ = signal.lsim((num, den), np.full(t.size, step), t)
    assert np.max(np.abs(q - y)) <= 1e-9 * abs(step)
    assert abs(q[-1] - step) < 1e-3 * abs(step)     # settled, no steady error


def test_ramp_response_matches_continuous_and_lag_theory(model):
    c, mass, viscous = servo_axis(model, 'ups2')
    v = 0.035                                        # m/s: the paper's line speed
    t = np.arange(0, 8001) * H                       # 0.8 s
    mid = v * (t + 0.5 * H)                          # the ramp at the inner-step midpoints
    q, branch = _simulate(c, mass, viscous, t, mid)
    num, den = closed_loop_tf(c, mass, viscous)
    _, y, _ = signal.lsim((num, den), v * t, t)      # the continuous ramp (exact FOH)
    assert np.max(np.abs(q - y)) < 3e-9
    # steady lag of a P position loop over a PI speed loop: v / K_p
    lag = v * t[-1] - q[-1]
    assert lag == pytest.approx(v / c.K_p, rel=1e-4)
    # with full speed feedforward (K_sv = 1) the steady lag vanishes
    q_ff, _ = _simulate(c, mass, viscous, t, mid, v_ff=np.full(t.size, v))
    assert abs(v * t[-1] - q_ff[-1]) < 1e-4 * v / c.K_p


# -- discretisation --------------------------------------------------------------------------

def test_foh_discretisation_is_exact_for_a_ramp_input(model):
    c, mass, viscous = servo_axis(model, 'ups1')
    A, B = continuous_matrices(c, mass, viscous)
    Phi, G0, G1 = discretise_foh(A, B, H)
    Phi2, G02 = discretise(A, B, H)
    assert np.allclose(Phi, Phi2, rtol=1e-12, atol=1e-14)
    assert np.allclose(G0, G02, rtol=1e-12, atol=1e-14 * np.abs(G02).max())
    # a ramp on the load force over one step, against a fine ZOH
    x0 = np.zeros(A.shape[0])
    u0 = np.zeros(B.shape[1])
    u1 = np.zeros(B.shape[1])
    u0[0], u1[0] = 10.0, 30.0
    exact = Phi @ x0 + G0 @ u0 + G1 @ (u1 - u0)
    m = 2000
    P, G = discretise(A, B, H / m)
    x = x0.copy()
    for j in range(m):
        x = P @ x + G @ (u0 + (j + 0.5) / m * (u1 - u0))
    assert np.allclose(x, exact, rtol=1e-7, atol=1e-12 * np.abs(exact).max())


# -- equilibrium, limits, brake --------------------------------------------------------------

def test_reset_at_rest_holds_a_load_without_drift(model):
    c, mass, viscous = servo_axis(model, 'ups1')
    branch = ServoBranch(c, H, load_mass=mass, load_viscous=viscous)
    branch.reset(0.8, load_force=450.0)
    branch.step(0.8, F_ext=450.0, steps=10000)                 # 1 s
    assert abs(branch.position - 0.8) < 1e-12
    assert abs(branch.velocity) < 1e-12
    assert branch.driving_force() == pytest.approx(450.0, rel=1e-9)
    assert branch.current == pytest.approx(450.0 / c.force_constant, rel=1e-9)


def test_current_limit_with_anti_windup(model):
    c, mass, viscous = servo_axis(model, 'ups1')
    branch = ServoBranch(c, H, load_mass=mass, load_viscous=viscous)
    branch.reset(0.0)
    step = 0.05                                       # 50 mm: far beyond the linear range
    currents, commands, positions, integrals = [], [], [], []
    for _ in range(8000):
        branch.step(step)
        currents.append(branch.current)
        commands.append(branch.bank.current_command()[0])
        positions.append(branch.position)
        integrals.append(branch.bank.z_v[0])
    assert branch.bank.saturation_count[0] > 100      # it did saturate
    assert np.max(np.abs(commands)) <= c.current_limit * (1 + 1e-12)
    # the armature current follows the limited command with the current loop's own small
    # overshoot (phase margin ~63 deg)
    assert np.max(np.abs(currents)) <= 1.10 * c.current_limit
    # clamped speed integrator: never beyond the current range (no windup)
    assert np.max(np.abs(integrals)) <= c.current_limit
    # the P position loop asks more deceleration than the current allows near the target:
    # an acceleration-limited overshoot (not windup), then it settles
    assert max(positions) - step < 0.25 * step
    assert abs(positions[-1] - step) < 1e-9


def test_overload_does_not_wind_up_the_integrator(model):
    c, mass, viscous = servo_axis(model, 'ups1')
    branch = ServoBranch(c, H, load_mass=mass, load_viscous=viscous)
    branch.reset(0.0)
    overload = 1.2 * c.force_constant * c.current_limit      # more than the motor can give
    integrals = []
    for _ in range(1000):                                    # 0.1 s of overload
        branch.step(0.0, F_ext=overload)
        integrals.append(branch.bank.z_v[0])
    pushed = branch.position
    assert pushed < -1e-3                                    # it was pushed back
    assert np.max(np.abs(integrals)) <= c.current_limit      # clamped, not wound up
    positions = []
    for _ in range(10000):                                   # released: recovers in 1 s
        branch.step(0.0)
        positions.append(branch.position)
    assert abs(positions[-1]) < 1e-6
    assert max(positions) < 0.5 * abs(pushed)                # no windup overshoot


def test_voltage_limit_caps_the_speed(model):
    c, mass, viscous = servo_axis(model, 'ups1')
    branch = ServoBranch(c, H, load_mass=mass, load_viscous=viscous)
    branch.reset(0.0)
    # ask for 2 m/s: the back EMF K_e n v alone would exceed the bus
    v_cmd = 2.0
    speeds, voltages = [], []
    for k in range(20000):
        branch.step(v_cmd * k * H, v_ff=v_cmd)
        speeds.append(branch.velocity)
        voltages.append(branch.bank.u_a[0])
    v_max = c.voltage_limit / (c.K_e * c.transmission)
    assert speeds[-1] < v_max                         # steady: back EMF + R i <= bus
    assert speeds[-1] > 0.8 * v_max
    assert max(speeds) < 1.05 * v_max                 # a small transient overshoot (L, J)
    assert np.max(np.abs(voltages)) <= c.voltage_limit * (1 + 1e-9)


def test_brake_stops_under_the_current_limit(model):
    c, mass, viscous = servo_axis(model, 'ups1')
    branch = ServoBranch(c, H, load_mass=mass, load_viscous=viscous)
    branch.reset(0.0)
    v = 0.2
    for k in range(5000):                             # cruise at 0.2 m/s
        branch.step(v * k * H, v_ff=v)
    assert branch.velocity == pytest.approx(v, rel=1e-3)
    branch.brake()
    speeds, currents = [], []
    for _ in range(3000):
        branch.step(0.0)
        speeds.append(branch.velocity)
        currents.append(branch.bank.current_command()[0])
    assert abs(speeds[-1]) < 1e-6
    assert np.max(np.abs(currents)) <= c.current_limit * (1 + 1e-12)
    # the deceleration is the current-limited one: it takes about M v / (k_f I_max)
    M = c.reflected_inertia + mass
    t_stop = np.argmax(np.abs(np.array(speeds)) < 0.01 * v) * H
    assert t_stop == pytest.approx(M * v / (c.force_constant * c.current_limit), rel=0.25)


def test_bank_equals_independent_branches(model):
    """The vectorised bank steps each axis exactly as a branch alone."""
    cs = list(model.servo)
    masses = [LEG_LOAD_MASS] * 3 + [c.load_inertia for c in cs[3:]]
    visc = [c.viscous_friction for c in cs]
    bank = ServoBank(cs, masses, visc, H)
    bank.reset_at_rest(np.zeros(5))
    refs = np.array([1e-3, -2e-3, 5e-4, 0.01, -0.02])
    bank.set_command(refs, np.zeros(5), np.zeros(5))
    for _ in range(500):
        bank.step()
    for a, c in enumerate(cs):
        branch = ServoBranch(c, H, load_mass=masses[a], load_viscous=visc[a])
        branch.reset(0.0)
        branch.step(refs[a], steps=500)
        assert branch.position == pytest.approx(bank.q[a], rel=1e-12, abs=1e-15)
