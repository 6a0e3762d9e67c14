"""Cross-coupling control on the estimated contour error vector (strategy `ecc`).

Yeh, S.-S. and Hsu, P.-L.: Estimation of the contouring error vector for the cross-coupled
control design. IEEE/ASME Transactions on Mechatronics 7(1), 44-51 (2002). The contour
error vector is estimated from the tracking error vector E (reference minus actual) and
the path's unit tangent t at the reference point,

    eps = E - (E . t) t,

its axis components are the "equivalent errors" each axis's own cross-coupled controller
acts on (u_i = C(z) eps_i), and the corrections are added to the axis commands. The
estimate is exact on lines and first order on curves; with it the cross-coupled design
decouples into one loop per axis.

On this robot (docs/strategies.md, assumption ST3): the axes of the estimate are the
world axes X, Y, Z of the tool point (E from the leg errors by eq. 37, heads included),
C(z) is the PID of cross_coupling.py per world axis, and the world correction goes to the
legs by J_e (eq. 43). Speed and torque feedforward are optional (off as published).
"""


from .base import Strategy
from .variable_gain import (CROSS_COUPLING_PARAMETERS, FEEDFORWARD_PARAMETERS,
                            apply_feedforward, check_linearised_loop,
                            cross_coupling_controller)


def contour_error_vector(error, tangent):
    """Yeh and Hsu's estimate: eps = E - (E . t) t (world, m) for E = D - A (world, m)
    and the unit tangent t of the reference point."""
    return error - (error @ tangent) * tangent


class ContourVectorCcc(Strategy):
    """Yeh and Hsu's contour error vector cross-coupling on the five-axis robot (module
    docstring): u = G_c(eps) per world axis, J_e u at the legs' position inputs."""

    summary = 'cross-coupling on the estimated contour error vector, one loop per axis'
    citation = ('Yeh, Hsu: Estimation of the contouring error vector for the cross-coupled '
                'control design. IEEE/ASME Trans. Mechatronics 7(1), 44-51 (2002)')
    parameters = CROSS_COUPLING_PARAMETERS + FEEDFORWARD_PARAMETERS

    def __init__(self, context):
        super().__init__(context)
        self.cross_coupling = cross_coupling_controller(self.parameters, context.period)

    def check_stability(self):
        # at zero error the estimate is (I - t t^T) E, the tangential one of Fig. 7 in
        # world axes: the same loop as a Fig. 7 G_c with equal gains per channel
        return check_linearised_loop(self)

    def reset(self):
        self.cross_coupling.reset()

    def step(self, sample, measured, command):
        eps = contour_error_vector(-measured.tracking_error_world, sample.frenet[:, 0])
        correction = self.cross_coupling.update(eps)            # per world axis
        command.compensation[:3] = sample.error_jacobian @ correction   # eq. (43)
        command.compensation_world[:] = correction
        apply_feedforward(self, sample, command)
