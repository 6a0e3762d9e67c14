"""Variable-gain cross-coupling control (strategy `vgcc`).

Koren, Y. and Lo, C.-C.: Variable-gain cross-coupling controller for contouring. CIRP
Annals 40(1), 371-374 (1991). For a circular contour of radius R the contour error is
estimated from the axis tracking errors E = (E_x, E_y) (reference minus actual) with
coupling gains computed online from the path and the errors themselves:

    eps = -C_x E_x + C_y E_y,   C_x = sin(theta) - E_x / (2 R),   C_y = cos(theta) + E_y / (2 R)

(theta the tangent angle of the reference; for a line R = inf, the fixed gains sin theta,
cos theta of Koren 1980). The cross-coupled controller's output U is sent back to the
axes with the same gains (-C_x U, C_y U).

On this robot (docs/strategies.md, assumption ST2): the axis errors are the tool's, taken
in task space from the leg errors by eq. (37) (E = D - A = -J_e^-1 E_q plus the heads'
part), the reference's Frenet frame gives theta and R = rho (eqs. 29-33) in the osculating
plane, and in that frame the gains read

    C = n + (kappa / 2) (E_t t + E_n n),   eps_n = C . E = E_n + (kappa / 2)(E_t^2 + E_n^2),

which is Koren and Lo's pair (-C_x, C_y) for a planar path (t = (cos theta, sin theta),
n = (-sin theta, cos theta)); out of the osculating plane the binormal error eps_b = b . E
is coupled with the fixed gain b. G_c is a PID per channel (cross_coupling.py), and its
output goes back through the same gains, C U_n + b U_b (world), to the legs by J_e
(eq. 43). Speed and torque feedforward are optional (off as published).
"""

from dataclasses import replace

import numpy as np

from ..controller_config import CrossCouplingGains
from ..cross_coupling import CrossCouplingController
from ..stability import check_gains
from .base import Parameter, Strategy

# G_c's gains and the feedforward switches, shared with contour_vector (ecc)
CROSS_COUPLING_PARAMETERS = (
    Parameter('kp', 2.0, 'G_c proportional gain per channel', '1', minimum=0.0, maximum=1e3),
    Parameter('ki', 20.0, 'G_c integral gain', '1/s', minimum=0.0, maximum=1e5),
    Parameter('kd', 0.0, 'G_c derivative gain', 's', minimum=0.0, maximum=10.0),
    Parameter('derivative_filter_time', 0.005, 'G_c derivative filter time constant', 's',
              minimum=0.0, maximum=1.0),
    Parameter('output_limit', 0.002, 'G_c output clamp per channel', 'm', minimum=1e-9,
              maximum=0.05),
)
FEEDFORWARD_PARAMETERS = (
    Parameter('speed_feedforward_gain', 0.0, 'K_sv of the legs (Fig. 7); 0 as published',
              '1', minimum=0.0, maximum=1.5),
    Parameter('torque_feedforward', False, 'feed the inverse dynamics of eq. (25) forward '
              '(false as published)', kind='bool'),
)


def cross_coupling_controller(parameters, period):
    """G_c (cross_coupling.CrossCouplingController) of the parameters above."""
    p = parameters
    return CrossCouplingController(p['kp'], p['ki'], p['kd'], p['derivative_filter_time'],
                                   p['output_limit'], period)


def check_linearised_loop(strategy):
    """stability.check_gains on the cross-coupled loop the strategy is at zero error:
    a Fig. 7 loop with its G_c (the estimate's linearisation there is eps = (0, E_n,
    E_b), the tangential one). Returns {'spectral_radius': ...}."""
    p, context = strategy.parameters, strategy.context
    stand_in = replace(context.config.strategy(strategy.name), cross_coupling=True,
                       cross_coupling_controller=CrossCouplingGains(
                           p['kp'], p['ki'], p['kd'], p['derivative_filter_time'],
                           p['output_limit']))
    radius = check_gains(context.model, context.config, stand_in, context.reference,
                         context.period, robot=context.robot)
    return {'spectral_radius': radius}


def apply_feedforward(strategy, sample, command):
    """The legs' speed feedforward K_sv qdot_ref and the torque feedforward (eq. 25)."""
    p = strategy.parameters
    command.velocity_feedforward[:3] = p['speed_feedforward_gain'] * sample.joint_velocity[:3]
    if p['torque_feedforward']:
        command.torque_feedforward[:3] = sample.dynamic_force


def koren_lo_gains(tangent, normal, curvature, error):
    """Koren and Lo's variable coupling gains in the osculating plane (module docstring).

    Parameters
    ----------
    tangent, normal : (3,) arrays, world, the reference's Frenet t and n
    curvature : float, 1/m, kappa = 1 / R (0 on a line)
    error : (3,) array, m, world: E = D - A, the reference minus the actual tool point

    Returns
    -------
    (3,) array, 1: C with eps_n = C . E; for a planar path (-C_x, C_y, 0)
    """
    e_t = float(error @ tangent)
    e_n = float(error @ normal)
    return normal + 0.5 * curvature * (e_t * tangent + e_n * normal)


class VariableGainCcc(Strategy):
    """Koren and Lo's variable-gain cross-coupling controller on the five-axis robot
    (module docstring): eps_n = C(E, kappa) . E, eps_b = b . E, u = G_c(eps),
    correction C u_n + b u_b mapped to the legs by J_e."""

    summary = 'variable-gain cross-coupling (coupling gains from the curvature, online)'
    citation = ('Koren, Lo: Variable-gain cross-coupling controller for contouring. CIRP '
                'Annals 40(1), 371-374 (1991)')
    parameters = CROSS_COUPLING_PARAMETERS + FEEDFORWARD_PARAMETERS

    def __init__(self, context):
        super().__init__(context)
        self.cross_coupling = cross_coupling_controller(self.parameters, context.period)
        self._eps = np.zeros(3)

    def check_stability(self):
        return check_linearised_loop(self)

    def reset(self):
        self.cross_coupling.reset()

    def step(self, sample, measured, command):
        frenet = sample.frenet
        n, b = frenet[:, 1], frenet[:, 2]
        error = -measured.tracking_error_world                 # E = D - A (world)
        gains = koren_lo_gains(frenet[:, 0], n, sample.curvature, error)
        eps = self._eps
        eps[1] = gains @ error                                 # eps_n (Koren and Lo)
        eps[2] = b @ error                                     # eps_b, fixed gain b
        u = self.cross_coupling.update(eps)
        correction = gains * u[1] + b * u[2]                   # the same gains, back
        command.compensation[:3] = sample.error_jacobian @ correction   # eq. (43)
        command.compensation_world[:] = correction
        apply_feedforward(self, sample, command)
