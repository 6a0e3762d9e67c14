"""Single-branch stability analysis of one axis (eq. 36, Fig. 8) with a rigid load: the
closed-loop poles of the cascade (servo_model.continuous_matrices), the margins of its
current, speed and position loops from the continuous model (each loop broken at its
comparison point with the outer loops open), cross-checked against the exact discrete model
the plant steps (eig(Phi_h) = exp(p h)) and the ZOH position loop at the inner step h.
Pure numpy/scipy.
"""

import math
import warnings
from dataclasses import dataclass
from typing import Optional

import numpy as np
from scipy import optimize

from ompr_kinematics.core.servo_model import (INPUT, N_STATES, STATE, ServoAxisParams,
                                              continuous_matrices, discretise)

from .margins import (STABLE_TOL, Margins, complex_list, json_number, scipy_signal,
                      siso_margins, ss_response)

__all__ = ['branch_loops', 'BranchAnalysis', 'analyse_branch']


# ------------------------------------------------------------------------------------------
# Single branch (eq. 36, Fig. 8)
# ------------------------------------------------------------------------------------------

def branch_loops(c: ServoAxisParams, load_mass: float, load_viscous: float) -> dict:
    """Open-loop state spaces (A, B, C) of the three loops of one axis, each broken at its
    comparison point with the outer loops open (the plant's continuous_matrices, edited):

    position: K_p q / v_c with K_p = 0 (speed control; v_c enters as the speed feedforward);
    speed:    v / e_v with the speed feedback removed as well (v_c - v -> e_v);
    current:  i_f / e_i with the current feedback removed too, the speed PI input at zero.
    Every loop is negative feedback: closing it gives back the axis model.

    Parameters
    ----------
    c, load_mass, load_viscous : as servo_model.continuous_matrices

    Returns
    -------
    dict
        'current', 'speed', 'position' -> (A (7, 7), B (7, 1), C (1, 7)).
    """
    A_pos, B = continuous_matrices(c, load_mass, load_viscous, brake=True)   # K_p = 0
    b_vff = B[:, INPUT.v_ff]
    b_iff = B[:, INPUT.i_ff]
    # The speed error e_v = v_c - v enters A only through the rows that B[:, v_ff] feeds
    # (speed and current PI, inverter); adding b_vff to the v column removes "- v".
    A_speed = A_pos.copy()
    A_speed[:, STATE.v] += b_vff
    # The current error e_i = i_c - i_f enters through the rows that B[:, i_ff] feeds.
    A_current = A_speed.copy()
    A_current[:, STATE.i_f] += b_iff
    row = np.zeros((1, N_STATES))
    c_q, c_v, c_if = row.copy(), row.copy(), row.copy()
    c_q[0, STATE.q] = c.K_p
    c_v[0, STATE.v] = 1.0
    c_if[0, STATE.i_f] = 1.0
    # In the current loop the speed PI sees e_v = v_ff = 0: z_v is held (not driven by
    # i_ff), so the open current loop is i_f / e_i with the back EMF and mechanics inside.
    return {
        'current': (A_current, b_iff[:, None], c_if),
        'speed': (A_speed, b_vff[:, None], c_v),
        'position': (A_pos, b_vff[:, None], c_q),
    }


@dataclass
class BranchAnalysis:
    """One axis alone with a rigid load (Fig. 8): poles and loop margins."""

    axis: str
    load_mass: float                 # kg or kg*m^2 (the axis load besides the rotor)
    axis_inertia: float              # reflected rotor + load
    poles: np.ndarray                # continuous closed-loop poles (7,), 1/s
    transfer_function_poles: np.ndarray   # roots of the ss2tf denominator (cross-check)
    min_damping: float               # of the complex pairs (1 if none)
    slowest_pole: complex
    stable: bool
    loops: dict                      # name -> Margins (continuous)
    inner_step: float                # h of the plant's exact discretisation, s
    discrete_pole_mismatch: float    # max |sorted eig(Phi_h) - exp(p h)|
    discrete_spectral_radius: float
    discrete_position_margins: Optional[Margins] = None   # ZOH position loop at h
    dc_gain: float = math.nan        # q / r at s = 0

    def as_dict(self):
        return {
            'axis': self.axis, 'load_mass': self.load_mass, 'axis_inertia': self.axis_inertia,
            'poles': complex_list(self.poles), 'min_damping': self.min_damping,
            'slowest_pole': complex_list([self.slowest_pole])[0], 'stable': self.stable,
            'dc_gain': json_number(self.dc_gain),
            'loops': {k: v.as_dict() for k, v in self.loops.items()},
            'inner_step': self.inner_step,
            'discrete_pole_mismatch': self.discrete_pole_mismatch,
            'discrete_spectral_radius': self.discrete_spectral_radius,
            'discrete_position_margins': (self.discrete_position_margins.as_dict()
                                          if self.discrete_position_margins else None),
        }


def _min_damping(poles):
    p = np.asarray(poles)
    scale = max(np.abs(p).max(), 1e-300)
    cpx = p[np.abs(p.imag) > 1e-9 * scale]
    if cpx.size == 0:
        return 1.0
    return float(np.min(-cpx.real / np.abs(cpx)))


def _eig_mismatch(a, b):
    """Largest distance between two eigenvalue sets matched one to one (assignment)."""
    cost = np.abs(np.asarray(a)[:, None] - np.asarray(b)[None, :])
    rows, cols = optimize.linear_sum_assignment(cost)
    return float(cost[rows, cols].max())


def analyse_branch(c: ServoAxisParams, load_mass: float, load_viscous: float,
                   inner_step: float = 2e-4, margins: bool = True) -> BranchAnalysis:
    """Single-branch analysis of one axis with a rigid load (eq. 36, Fig. 8).

    The closed-loop poles of continuous_matrices (cross-checked with the roots of its
    transfer function), the margins of the three loops of branch_loops (continuous,
    1e-2 .. 1e6 rad/s), the exact discrete model over the inner step h (eig(Phi_h) against
    exp(p h)) and the margins of its ZOH position loop.

    Parameters
    ----------
    c, load_mass, load_viscous : as servo_model.continuous_matrices
        (a leg's load_mass: M_q(i, i)).
    inner_step : float, s
        h of the plant's exact discretisation.
    margins : bool
        Compute the loop margins (the slow part).

    Returns
    -------
    BranchAnalysis
    """
    A, B = continuous_matrices(c, load_mass, load_viscous)
    poles = np.linalg.eigvals(A)
    c_out = np.zeros((1, N_STATES))
    c_out[0, STATE.q] = 1.0
    signal = scipy_signal()
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', signal.BadCoefficients)   # tiny leading numerator terms
        num, den = signal.ss2tf(A, B[:, [INPUT.r]], c_out, np.zeros((1, 1)))
    tf_poles = np.roots(den)
    scale = np.abs(poles).max()
    stable = bool(np.all(poles.real < -STABLE_TOL * scale))
    dc = float(np.polyval(num[0], 0.0) / np.polyval(den, 0.0)) if den[-1] != 0 else math.nan
    slowest = poles[np.argmax(poles.real)]
    loops = {}
    if margins:
        for name, (Al, Bl, Cl) in branch_loops(c, load_mass, load_viscous).items():
            loops[name] = siso_margins(ss_response(Al, Bl, Cl), 1e-2, 1e6)
    # the exact discrete model the plant steps (ZOH over the inner step h)
    Phi, Gamma = discretise(A, B, inner_step)
    zd = np.linalg.eigvals(Phi)
    mismatch = _eig_mismatch(zd, np.exp(poles * inner_step))
    disc_margins = None
    if margins:
        Al, Bl, Cl = branch_loops(c, load_mass, load_viscous)['position']
        Pd, Gd = discretise(Al, Bl, inner_step)
        disc_margins = siso_margins(ss_response(Pd, Gd, Cl, dt=inner_step), 1e-2,
                                    0.999 * math.pi / inner_step)
    mass = c.reflected_inertia + load_mass
    return BranchAnalysis(
        axis=c.axis, load_mass=float(load_mass), axis_inertia=float(mass), poles=poles,
        transfer_function_poles=tf_poles, min_damping=_min_damping(poles),
        slowest_pole=complex(slowest), stable=stable, loops=loops,
        inner_step=float(inner_step), discrete_pole_mismatch=mismatch,
        discrete_spectral_radius=float(np.max(np.abs(zd))),
        discrete_position_margins=disc_margins, dc_gain=dc)
