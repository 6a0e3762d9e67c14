"""The paper's strategies on the strategy interface: pid, ccc and ff_ccc (Fig. 7, eqs.
37-44; Jin, Cheng and Meng, Robotica 40, 2022) and ff_ccc_ilc (ff_ccc plus iterative
learning across passes, ilc.py).

Their gains are the gains file's `strategies:` blocks (and `ilc:`), read into a
StrategyConfig by controller_config. `step()` is the interface's numpy implementation
(what the controller runs with fast=False, the reference); `period()` runs the
controller's compiled kernel, which fuses the controller's part (reference, contour error
estimate) with G_c and the maps of eqs. (42)-(43) into one call (~3 us), the same formulas
(tests/unit/test_fast_paths.py).
"""

import numpy as np

from .. import ilc as _ilc
from ..cross_coupling import CrossCouplingController
from ..stability import check_gains
from .base import Strategy


class PaperStrategy(Strategy):
    """pid, ccc or ff_ccc (Fig. 7): per the gains file's block,

        u_q = J_e R_F G_c(eps)                  (eqs. 42-43, with cross_coupling)
        v_ff = K_sv qdot_ref (legs), K_head qdot_ref (heads)
        F_ff = M_q Lddot + C_q Ldot + G_q + actuators   (eq. 25, with torque_feedforward)

    eps the controller's contour error estimate (eq. 39), G_c the PID of
    cross_coupling.CrossCouplingController. Start-up check: stability.check_gains (the
    cross-coupled loop linearised along the reference, assumption S8).
    """

    summary = 'the paper\'s Fig. 7 strategies: three-loop servos, cross-coupling, feedforward'
    citation = ('Jin, Cheng, Meng: Feedforward combined multi-axis cross-coupling contour '
                'control compensation strategy of optical mirror processing robot. '
                'Robotica 40 (2022), Fig. 7, eqs. (37)-(44)')

    def __init__(self, context):
        super().__init__(context)
        controller = context.tables
        self.config = context.config.strategy(context.name)
        gains = self.config.cross_coupling_controller
        self.cross_coupling = CrossCouplingController(
            gains.kp, gains.ki, gains.kd, gains.derivative_filter_time, gains.output_limit,
            context.period) if self.config.cross_coupling else None
        self.velocity_gains = controller.velocity_gains
        self.learning = None

    def check_stability(self):
        spectral_radius = check_gains(self.context.model, self.context.config, self.name,
                                      self.context.reference, self.context.period,
                                      robot=self.context.robot)
        return {'spectral_radius': spectral_radius}

    def reset(self):
        if self.cross_coupling is not None:
            self.cross_coupling.reset()
        if self.learning is not None:
            self.learning.reset()

    def step(self, sample, measured, command):
        if self.cross_coupling is not None:
            eps_c = self.cross_coupling.update(measured.error_frenet)
            eps_r = sample.frenet @ eps_c                              # eq. (42)
            command.compensation[:3] = sample.error_jacobian @ eps_r   # eq. (43)
            command.compensation_world[:] = eps_r
        command.velocity_feedforward[:] = self.velocity_gains * sample.joint_velocity
        if self.config.torque_feedforward:
            command.torque_feedforward[:3] = sample.dynamic_force      # eq. (25)

    def run_period(self, controller, k, q_measured, qdot_measured):
        """The compiled kernel when the controller is fast and q is a plain (5,) array,
        else the interface's generic period around step()."""
        if controller.fast:
            q = q_measured      # the array type the kernel was compiled for, else a copy
            if type(q) is not np.ndarray or q.dtype != np.float64 or not q.flags.carray:
                q = np.array(q, dtype=float)
            if q.shape == (5,):
                return controller._step_fast(k, q)
        return controller.generic_period(self, k, q_measured, qdot_measured)


class LearningStrategy(PaperStrategy):
    """ff_ccc_ilc: its base block's Fig. 7 step on the learned reference q_ref + u plus the
    learning law delta_{j+1} = Q(delta_j + L e_j) of ilc.py across the passes. Start-up
    checks: the base's stability and the learning law's convergence condition
    (ilc.check_convergence, ContourController's check_convergence)."""

    summary = 'ff_ccc plus iterative learning control across the passes of a path'
    citation = 'beyond the paper: ff_ccc plus iterative learning (docs/ilc.md)'

    def __init__(self, context):
        super().__init__(context)
        self.learning = _ilc.IterativeLearning(context.tables, self.config.learning,
                                               context.period)

    def check_convergence(self):
        return _ilc.check_convergence(self.context.model, self.context.config, self.config,
                                      self.context.reference, self.context.period,
                                      robot=self.context.robot)

    def run_period(self, controller, k, q_measured, qdot_measured):
        """The feedback period on the learned reference (it is handed q - u, u = J_e delta
        on the legs), then u and K_sv du/dt added to the command and the outputs made
        relative to the desired reference again (ilc.py)."""
        learning = self.learning
        row = learning.row(k)
        if row is None:
            out = PaperStrategy.run_period(self, controller, k, q_measured, qdot_measured)
            learning.record(k, -out.tracking_error_world)
            return out
        u = row[0:5]
        q = np.asarray(q_measured, dtype=float)
        out = PaperStrategy.run_period(self, controller, k, q - u, qdot_measured)
        deviation = out.tracking_error_world + row[10:13]   # A - D against the desired D
        learning.record(k, -deviation)
        out.position_reference = out.position_reference + u
        out.velocity_feedforward = out.velocity_feedforward + row[5:10]
        out.leg_tracking_error = out.leg_tracking_error - u[:3]
        out.tracking_error_world = deviation
        out.error_frenet = out.error_frenet + row[13:16]
        out.error_world = out.error_world + row[16:19]
        return out
