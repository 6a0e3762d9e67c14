"""One servo axis of Fig. 8 / eq. (36): its constants, continuous model, exact
discretisation and transfer functions. Pure numpy/scipy, no ROS: what the servo plant
(ompr_sim_plant) steps and what the stability analysis and the learning law
(ompr_contour_ctrl) linearise are this one model.

Everything is expressed in *axis units*: the position loop compares axis positions q (m for a
leg, rad for a head), the speed loop axis velocities v (m/s, rad/s); the motor side is
converted by the transmission ratio n (motor rad per axis unit: 2*pi/screw_lead for a leg,
gear_ratio for a head) and the transmission efficiency eta (assumption P3):

    omega_motor = n * v
    J domega/dt = K_T i - B_1 omega - T_s          (rotor)
    F_s = eta * n * T_s                             (force/torque the screw/gear gives the axis)
    m_load dv/dt = F_s - b_load v - F_ext           (the load at the axis)
 => (eta J n^2 + m_load) dv/dt = eta n K_T i - (eta B_1 n^2 + b_load) v - F_ext

State of one axis (this order, `STATE_NAMES`; `STATE.q` ... are the indices):
    q    axis position                  v    axis velocity
    z_v  speed PI integral (A)          z_i  current PI integral (V, PWM command units)
    u_a  inverter output voltage (V)    i    armature current (A)
    i_f  filtered current feedback (A)
Inputs (`INPUT_NAMES`, indices `INPUT.F_ext` ...), held over one inner step h:
    F_ext  load force at the axis (N or N*m; gravity, Coriolis, coupling, Coulomb friction,
           disturbance: everything that is not the linear viscous friction or the axis mass)
    r      position reference (reference + cross-coupling compensation, eq. 43)
    v_ff   speed feedforward (m/s, rad/s), added to the position loop output
    i_ff   current feedforward (A), the torque feedforward / (eta n K_T), added to the
           speed loop output
    i_sat  the saturated current command (used only in the current-limited modes)
    u_sat  the saturated PWM command (used only in the voltage-limited modes)

Loop equations (Fig. 8, corrected closed loop in `closed_loop_tf`, assumption P1):
    v_c   = K_p (r - q) + v_ff                     (K_p = 0 while braking: speed control to 0)
    i_c   = K_pv (v_c - v) + z_v + i_ff,   dz_v/dt = K_pv / tau_v (v_c - v)
    u_pwm = K_pl (i_c - i_f) + z_i,        dz_i/dt = K_pl / tau_l (i_c - i_f)
    T_w du_a/dt = K_w u_pwm - u_a
    L di/dt = u_a - R i - K_e n v
    T_h di_f/dt = K_h i - i_f
Limits: |i_c| <= current_limit, |u_pwm| <= voltage_limit / K_w (so |u_a| <= voltage_limit);
a saturated PI output freezes its integrator (clamping anti-windup, assumption P4). The
linear part is discretised exactly (zero-order hold, matrix exponential of the augmented
matrix) linear and at each limit (assumption P5).
"""

import dataclasses
import math
from collections import namedtuple
from dataclasses import dataclass
from typing import Tuple

import numpy as np
from scipy.linalg import expm

__all__ = ['STATE_NAMES', 'INPUT_NAMES', 'N_STATES', 'N_INPUTS', 'STATE', 'INPUT',
           'ServoAxisParams', 'LegServoParams', 'HeadServoParams',
           'continuous_matrices', 'output_rows', 'discretise', 'discretise_foh',
           'equilibrium_state', 'block_transfer_functions', 'closed_loop_tf', 'loop_summary']

STATE_NAMES = ('q', 'v', 'z_v', 'z_i', 'u_a', 'i', 'i_f')
INPUT_NAMES = ('F_ext', 'r', 'v_ff', 'i_ff', 'i_sat', 'u_sat')
N_STATES = len(STATE_NAMES)
N_INPUTS = len(INPUT_NAMES)
STATE = namedtuple('StateIndex', STATE_NAMES)(*range(N_STATES))      # STATE.v == 1
INPUT = namedtuple('InputIndex', INPUT_NAMES)(*range(N_INPUTS))      # INPUT.r == 1


# ------------------------------------------------------------------------------------------
# The constants of one axis (the robot description's servo section)
# ------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class ServoAxisParams:
    """The Fig. 8 / eq. (36) constants of one axis, SI units (the robot YAML's `servo`
    section, defaults merged with per_axis). A leg (LegServoParams) or a head
    (HeadServoParams) adds its transmission.

    Gains: K_p (1/s), K_pv (A s/m or A s/rad), tau_v (s), K_pl (V/A), tau_l (s); inverter
    K_w, T_w (s); current feedback K_h, T_h (s); armature R (ohm), L (H); motor K_T
    (N m/A), K_e (V s/rad), J (kg m^2), B_1 (N m s/rad); transmission efficiency eta;
    limits current_limit (A), voltage_limit (V); friction at the axis coulomb_friction
    (N, N m) and viscous_friction (N s/m, N m s/rad).
    """
    axis: str
    K_p: float
    K_pv: float
    tau_v: float
    K_pl: float
    tau_l: float
    K_w: float
    T_w: float
    K_h: float
    T_h: float
    R: float
    L: float
    K_T: float
    K_e: float
    J: float
    B_1: float
    efficiency: float
    current_limit: float
    voltage_limit: float
    coulomb_friction: float
    viscous_friction: float

    @property
    def transmission(self) -> float:
        """n: motor rad per axis unit (rad/m for a leg, rad/rad for a head)."""
        raise NotImplementedError('a servo axis is a LegServoParams or a HeadServoParams')

    @property
    def load_inertia(self) -> float:
        """The fixed load of the axis besides the rotor (kg m^2 for a head; 0 for a leg,
        whose load comes from the robot's leg-space dynamics)."""
        return 0.0

    @property
    def force_constant(self) -> float:
        """eta * n * K_T: axis force (N) or torque (N*m) per ampere."""
        return self.efficiency * self.transmission * self.K_T

    @property
    def reflected_inertia(self) -> float:
        """eta * J * n^2: the rotor inertia seen at the axis (kg or kg*m^2)."""
        return self.efficiency * self.J * self.transmission ** 2

    @property
    def reflected_damping(self) -> float:
        """eta * B_1 * n^2: the motor viscous friction seen at the axis."""
        return self.efficiency * self.B_1 * self.transmission ** 2

    @property
    def pwm_limit(self) -> float:
        """The PWM command limit voltage_limit / K_w (so that |u_a| <= voltage_limit)."""
        return self.voltage_limit / self.K_w

    def scaled(self, **factors) -> 'ServoAxisParams':
        """A copy with some fields multiplied, e.g. scaled(coulomb_friction=1.2)."""
        values = dataclasses.asdict(self)
        for name, factor in factors.items():
            values[name] = values[name] * float(factor)
        return type(self)(**values)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True, eq=False)
class LegServoParams(ServoAxisParams):
    """A leg's drive: a ball screw of lead `screw_lead` (m/rev), n = 2 pi / screw_lead."""
    screw_lead: float = 0.0

    @property
    def transmission(self) -> float:
        return 2.0 * math.pi / self.screw_lead


@dataclass(frozen=True, eq=False)
class HeadServoParams(ServoAxisParams):
    """A head's drive: a gear of ratio `gear_ratio` (motor turns per head turn, n) and
    the head's load inertia `load_inertia` (kg m^2 about its axis)."""
    gear_ratio: float = 0.0
    load_inertia: float = 0.0

    @property
    def transmission(self) -> float:
        return self.gear_ratio


# ------------------------------------------------------------------------------------------
# Continuous model and its exact discretisation
# ------------------------------------------------------------------------------------------

def _speed_error_rows(c, brake):
    """e_v = v_c - v = K_p (r - q) + v_ff - v as rows over x and u (K_p = 0 braking)."""
    kp = 0.0 if brake else c.K_p
    ev_x = np.zeros(N_STATES)
    ev_u = np.zeros(N_INPUTS)
    ev_x[STATE.q] = -kp
    ev_x[STATE.v] = -1.0
    ev_u[INPUT.r] = kp
    ev_u[INPUT.v_ff] = 1.0
    return ev_x, ev_u


def _pi_stage(A, B, error_x, error_u, gain, tau, integrator, limited, limit_input,
              feedforward=None):
    """One PI stage of the cascade, gain (1 + 1 / (tau s)) on an error given as rows over x
    and u: its output's rows (with the feedforward input added), and its integrator's
    rows of A and B. Limited: the output is the saturated command `limit_input` and the
    integrator is frozen (clamping anti-windup, assumption P4)."""
    if limited:
        out_x = np.zeros(N_STATES)
        out_u = np.zeros(N_INPUTS)
        out_u[limit_input] = 1.0
        return out_x, out_u
    out_x = gain * error_x
    out_x[integrator] += 1.0
    out_u = gain * error_u
    if feedforward is not None:
        out_u[feedforward] += 1.0
    A[integrator] = gain / tau * error_x
    B[integrator] = gain / tau * error_u
    return out_x, out_u


def continuous_matrices(c: ServoAxisParams, load_mass: float, load_viscous: float,
                        current_limited: bool = False, voltage_limited: bool = False,
                        brake: bool = False) -> Tuple[np.ndarray, np.ndarray]:
    """State-space matrices of one axis, linear or at a limit: dx/dt = A x + B u.

    The loop equations of the module doc, linear in x (STATE_NAMES) and u (INPUT_NAMES):
    current-limited, i_c = i_sat and dz_v/dt = 0; voltage-limited, u_pwm = u_sat and
    dz_i/dt = 0 (clamping anti-windup, assumption P4).

    Parameters
    ----------
    c : ServoAxisParams
        The axis's drive constants.
    load_mass : float
        kg (leg) or kg*m^2 (head): the load at the axis besides the reflected rotor.
    load_viscous : float
        N*s/m or N*m*s/rad: the viscous friction at the axis besides the motor's B_1.
    current_limited : bool
        The current command is at its limit (i_sat).
    voltage_limited : bool
        The PWM command is at its limit (u_sat).
    brake : bool
        The position loop is open (K_p = 0): the drive is in speed control.

    Returns
    -------
    A : (7, 7) array, 1/s
    B : (7, 6) array
    """
    A = np.zeros((N_STATES, N_STATES))
    B = np.zeros((N_STATES, N_INPUTS))
    mass = c.reflected_inertia + load_mass
    damping = c.reflected_damping + load_viscous
    if not mass > 0.0:
        raise ValueError('axis %r: total inertia must be positive, got %r' % (c.axis, mass))
    ev_x, ev_u = _speed_error_rows(c, brake)
    ic_x, ic_u = _pi_stage(A, B, ev_x, ev_u, c.K_pv, c.tau_v, STATE.z_v, current_limited,
                           INPUT.i_sat, feedforward=INPUT.i_ff)                 # i_c
    ei_x = ic_x.copy()                                                        # e_i = i_c - i_f
    ei_x[STATE.i_f] -= 1.0
    up_x, up_u = _pi_stage(A, B, ei_x, ic_u, c.K_pl, c.tau_l, STATE.z_i, voltage_limited,
                           INPUT.u_sat)                                       # u_pwm
    # inverter
    A[STATE.u_a] = c.K_w / c.T_w * up_x
    A[STATE.u_a, STATE.u_a] -= 1.0 / c.T_w
    B[STATE.u_a] = c.K_w / c.T_w * up_u
    # armature
    A[STATE.i, STATE.u_a] = 1.0 / c.L
    A[STATE.i, STATE.i] = -c.R / c.L
    A[STATE.i, STATE.v] = -c.K_e * c.transmission / c.L
    # current feedback filter
    A[STATE.i_f, STATE.i] = c.K_h / c.T_h
    A[STATE.i_f, STATE.i_f] = -1.0 / c.T_h
    # mechanics
    A[STATE.q, STATE.v] = 1.0
    A[STATE.v, STATE.i] = c.force_constant / mass
    A[STATE.v, STATE.v] = -damping / mass
    B[STATE.v, INPUT.F_ext] = -1.0 / mass
    return A, B


def output_rows(c: ServoAxisParams,
                brake: bool = False) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The unsaturated loop outputs of one axis as rows over [x | u] (13 entries).

    Parameters
    ----------
    c : ServoAxisParams
    brake : bool
        The position loop is open (K_p = 0).

    Returns
    -------
    ic : (13,) array
        i_c (A).
    u_free : (13,) array
        u_pwm when i_c is not saturated.
    u_csat : (13,) array
        u_pwm when i_c is saturated (then i_c = i_sat).
    """
    kp = 0.0 if brake else c.K_p
    ic = np.zeros(N_STATES + N_INPUTS)
    ic[STATE.q] = -c.K_pv * kp
    ic[STATE.v] = -c.K_pv
    ic[STATE.z_v] = 1.0
    ic[N_STATES + INPUT.r] = c.K_pv * kp
    ic[N_STATES + INPUT.v_ff] = c.K_pv
    ic[N_STATES + INPUT.i_ff] = 1.0
    u_free = c.K_pl * ic
    u_free[STATE.i_f] -= c.K_pl
    u_free[STATE.z_i] += 1.0
    u_csat = np.zeros(N_STATES + N_INPUTS)
    u_csat[N_STATES + INPUT.i_sat] = c.K_pl
    u_csat[STATE.i_f] = -c.K_pl
    u_csat[STATE.z_i] = 1.0
    return ic, u_free, u_csat


def discretise(A: np.ndarray, B: np.ndarray, h: float) -> Tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation: x[k+1] = Phi x[k] + Gamma u[k].

    One matrix exponential of the augmented matrix [[A, B], [0, 0]] h (Van Loan).

    Parameters
    ----------
    A : (n, n) array, 1/s
    B : (n, m) array
    h : float
        The step, s.

    Returns
    -------
    Phi : (n, n) array
    Gamma : (n, m) array
    """
    n, m = B.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = A * h
    aug[:n, n:] = B * h
    E = expm(aug)
    return E[:n, :n].copy(), E[:n, n:].copy()


def discretise_foh(A: np.ndarray, B: np.ndarray,
                   h: float) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact discretisation for an input ramping linearly over the step.

    u(t_k + tau) = u_k + (tau / h) (u_{k+1} - u_k) gives
    x[k+1] = Phi x[k] + Gamma0 u_k + Gamma1 (u_{k+1} - u_k); one matrix exponential of
    [[A, B, 0], [0, 0, I], [0, 0, 0]] h.

    Parameters
    ----------
    A, B, h : as discretise

    Returns
    -------
    Phi : (n, n) array
    Gamma0 : (n, m) array
    Gamma1 : (n, m) array
    """
    n, m = B.shape
    aug = np.zeros((n + 2 * m, n + 2 * m))
    aug[:n, :n] = A * h
    aug[:n, n:n + m] = B * h
    aug[n:n + m, n + m:] = np.eye(m) * h
    E = expm(aug)
    return E[:n, :n].copy(), E[:n, n:n + m].copy(), E[:n, n + m:].copy() / h


def equilibrium_state(c: ServoAxisParams, load_mass: float, load_viscous: float, q: float,
                      v: float = 0.0, load_force: float = 0.0,
                      i_ff: float = 0.0) -> np.ndarray:
    """The drive state moving steadily at velocity v (0: at rest) against a load force.

    With the speed error zero (the reference moving with the axis), every derivative but
    dq/dt = v vanishes: eta n K_T i = F + b v, i_f = K_h i, i_c = i_f, z_v = i_c - i_ff,
    u_a = R i + K_e n v, z_i = u_a / K_w.

    Parameters
    ----------
    c : ServoAxisParams
    load_mass : float
        Unused (a steady state has no acceleration); kept for the signature of the model.
    load_viscous : float
        N*s/m or N*m*s/rad, the viscous friction at the axis besides the motor's.
    q, v : float
        Axis position (m, rad) and velocity (m/s, rad/s).
    load_force : float
        F_ext, N or N*m.
    i_ff : float
        The current feedforward, A.

    Returns
    -------
    x : (7,) array in STATE_NAMES order
    """
    damping = c.reflected_damping + load_viscous
    i = (load_force + damping * v) / c.force_constant
    i_f = c.K_h * i
    u_a = c.R * i + c.K_e * c.transmission * v
    x = np.zeros(N_STATES)
    x[STATE.q] = q
    x[STATE.v] = v
    x[STATE.z_v] = i_f - i_ff
    x[STATE.z_i] = u_a / c.K_w
    x[STATE.u_a] = u_a
    x[STATE.i] = i
    x[STATE.i_f] = i_f
    return x


# ------------------------------------------------------------------------------------------
# Transfer functions (the corrected eq. 36), for analysis and tests
# ------------------------------------------------------------------------------------------

def block_transfer_functions(c: ServoAxisParams, load_mass: float,
                             load_viscous: float) -> dict:
    """The blocks G1..G6 of eq. (36) in axis units, as (num, den) polynomial pairs.

    G1 = K_pv (1 + 1/(tau_v s)), G2 = K_pl (1 + 1/(tau_l s)), G3 = K_w / (T_w s + 1),
    G4 = 1 / (L s + R), G5 = eta n K_T / (M s + B) (current to axis velocity, with
    M = eta J n^2 + m_load, B = eta B_1 n^2 + b_load), G6 = K_h / (T_h s + 1); the back EMF
    gain at the axis is K_e n ('Ke').

    Parameters
    ----------
    c, load_mass, load_viscous : as continuous_matrices

    Returns
    -------
    dict
        name -> (num, den), coefficient arrays, highest power of s first.
    """
    mass = c.reflected_inertia + load_mass
    damping = c.reflected_damping + load_viscous
    return {
        'G1': (np.array([c.K_pv * c.tau_v, c.K_pv]), np.array([c.tau_v, 0.0])),
        'G2': (np.array([c.K_pl * c.tau_l, c.K_pl]), np.array([c.tau_l, 0.0])),
        'G3': (np.array([c.K_w]), np.array([c.T_w, 1.0])),
        'G4': (np.array([1.0]), np.array([c.L, c.R])),
        'G5': (np.array([c.force_constant]), np.array([mass, damping])),
        'G6': (np.array([c.K_h]), np.array([c.T_h, 1.0])),
        'Ke': (np.array([c.K_e * c.transmission]), np.array([1.0])),
    }


def closed_loop_tf(c: ServoAxisParams, load_mass: float,
                   load_viscous: float) -> Tuple[np.ndarray, np.ndarray]:
    """q / r of one axis with a rigid load: the Fig. 8 cascade closed (corrected eq. 36).

        G = G1 G2 G3 G4 G5 K_p / ((1 + G2 G3 G4 G6 + G4 G5 K_e) s + G1 G2 G3 G4 G5 s
                                  + G1 G2 G3 G4 G5 K_p)

    (The paper prints (1 - G2 G3 G4 G6)(1 - G4 G5 K_e) s - ... - ..., whose signs give
    negative feedback for none of the three loops and a DC gain of -1; assumption P1.)

    Parameters
    ----------
    c, load_mass, load_viscous : as continuous_matrices

    Returns
    -------
    num, den : arrays
        Highest power of s first, den monic.
    """
    G = block_transfer_functions(c, load_mass, load_viscous)
    pm, pa = np.polymul, np.polyadd

    def prod(*names):
        num, den = np.array([1.0]), np.array([1.0])
        for name in names:
            num = pm(num, G[name][0])
            den = pm(den, G[name][1])
        return num, den

    # Bring every term over the common denominator D = den(G1) ... den(G6).
    blocks = ('G1', 'G2', 'G3', 'G4', 'G5', 'G6')
    d_all = prod(*blocks)[1]

    def over_common(names):
        num = prod(*names)[0]
        for other in blocks:
            if other not in names:
                num = pm(num, G[other][1])
        return num

    s = np.array([1.0, 0.0])
    forward = over_common(('G1', 'G2', 'G3', 'G4', 'G5'))
    current = over_common(('G2', 'G3', 'G4', 'G6'))
    emf = over_common(('G4', 'G5', 'Ke'))
    one = d_all
    num = c.K_p * forward
    den = pa(pm(pa(pa(one, current), emf), s), pa(pm(forward, s), c.K_p * forward))
    num = np.trim_zeros(num, 'f')
    den = np.trim_zeros(den, 'f')
    lead = den[0]
    return num / lead, den / lead


def loop_summary(c: ServoAxisParams, load_mass: float, load_viscous: float) -> dict:
    """Closed-loop poles (1/s, of closed_loop_tf), the damping of the slowest complex
    pair, the current and speed loop crossovers (rad/s), K_p and the axis inertia."""
    num, den = closed_loop_tf(c, load_mass, load_viscous)
    poles = np.roots(den)
    complex_poles = poles[np.abs(poles.imag) > 1e-9 * np.abs(poles).max()]
    zeta = (-complex_poles.real / np.abs(complex_poles)) if complex_poles.size else np.array([1.0])
    mass = c.reflected_inertia + load_mass
    return {
        'poles': poles,
        'min_damping': float(zeta.min()),
        'current_crossover': c.K_pl * c.K_w * c.K_h / c.L,
        'speed_crossover': c.K_pv * c.force_constant / mass,
        'position_gain': c.K_p,
        'axis_inertia': mass,
    }
