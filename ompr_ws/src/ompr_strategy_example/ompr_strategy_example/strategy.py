"""`example_pd`: a proportional-derivative cross-coupling on the contour error, plus the
legs' speed feedforward. A template: copy the package, rename the class and the entry
point, write your own step().

    u_q = J_e R_F (kp eps + kd d(eps)/dt)     (the compensation, eqs. 42-43 of the paper)
    v_ff = K_sv qdot_ref                       (the legs' speed feedforward)

eps is the controller's contour error estimate in the Frenet frame (t, n, b) of the
reference (measured.error_frenet), R_F = sample.frenet, J_e = sample.error_jacobian. The
derivative is a backward difference over the control period.
"""

import numpy as np

from ompr_contour_ctrl.core.stability import StabilityError
from ompr_contour_ctrl.core.strategies import Parameter, Strategy


class NormalPd(Strategy):
    """PD cross-coupling on the contour error with speed feedforward (module docstring)."""

    summary = 'example: PD cross-coupling on the contour error, speed feedforward'
    citation = ''                       # an original: cite your source here if it has one
    parameters = (
        Parameter('kp', 1.0, 'proportional coupling gain', '1', minimum=0.0, maximum=50.0),
        Parameter('kd', 0.0, 'derivative coupling gain', 's', minimum=0.0, maximum=1.0),
        Parameter('speed_feedforward_gain', 1.0, 'K_sv of the legs', '1', minimum=0.0,
                  maximum=1.5),
    )

    def __init__(self, context):
        super().__init__(context)
        self.period = context.period
        self.reset()

    def check_stability(self):
        # A model-based check would linearise the loop (ompr_contour_ctrl.core.stability);
        # this example only refuses a derivative gain that the sampling cannot carry.
        if self.parameters['kd'] > 20.0 * self.period:
            raise StabilityError('strategy %s: kd = %g s exceeds 20 control periods (%g s)'
                                 % (self.name, self.parameters['kd'], 20.0 * self.period),
                                 strategy=self.name)
        return {'kd_periods': self.parameters['kd'] / self.period}

    def reset(self):
        self.previous = None

    def step(self, sample, measured, command):
        eps = measured.error_frenet
        rate = np.zeros(3) if self.previous is None else (eps - self.previous) / self.period
        self.previous = eps.copy()
        correction = sample.frenet @ (self.parameters['kp'] * eps + self.parameters['kd'] * rate)
        command.compensation[:3] = sample.error_jacobian @ correction
        command.compensation_world[:] = correction
        command.velocity_feedforward[:3] = self.parameters['speed_feedforward_gain'] * \
            sample.joint_velocity[:3]
