"""Stability analysis of the OMPR contour control loops (Fig. 7, Fig. 8, eqs. 36-56).
Pure numpy/scipy, no ROS.

Two levels (docs/stability.md, assumptions S1-S9):

1. The single branch of eq. (36) / Fig. 8 (`analyse_branch`, branch.py): the closed-loop
   poles of one axis's cascade (servo_model.continuous_matrices, rigid load), the gain
   and phase margins of its current, speed and position loops from the continuous model
   (scipy.signal frequency responses, each loop broken at its comparison point with the
   outer loops open), cross-checked against the exact discrete model the plant steps
   (eig(Phi_h) = exp(p h)) and the ZOH position loop at the inner step h.

2. The cross-coupled loop of Fig. 7 linearised along a path (`analyse_sample`): at a
   reference sample, the three leg servo loops coupled through the leg-space dynamics of
   eq. (25) linearised there (M_q, dtau/dLdot, dtau/dL), discretised exactly over the
   control period T with the command held (ZOH); the contour error map of eqs. (37)-(39)
   (J_e^-1, R_F^T, the estimator linearised at zero error, numerically from the
   controller's own estimator); the discrete G_c PID of cross_coupling.py at T; the
   compensation map R_F, J_e of eqs. (42)-(43) back to the position-loop inputs. The
   result is the sampled-data closed loop x[k+1] = A_cl x[k]: its eigenvalues and spectral
   radius, the margins of the loop broken at the compensation input u_q (a scalar gain
   sweep on the whole compensation, the characteristic loci of L(e^{jwT}) and the minimum
   return difference sigma_min(I + L)), and the Lyapunov equation of eq. (54) for the
   discrete closed loop and for its continuous counterpart (G_c as a continuous PID).

`check_gains` is the start-up check of ContourController: a few samples of the reference,
every single branch and the sampled closed loop; an unstable gain set raises StabilityError.

Frames and units: leg space in m (legs l1..l3), task errors in the world frame (m) and in
the Frenet frame (t, n, b) of the reference sample; frequencies in rad/s; margins as plain
ratios (gain), degrees (phase) and seconds (delay).

Modules: branch.py (the single branch), loop.py (the cross-coupled loop linearised at a
sample: LoopModel), margins.py (SISO margins, gain sweep, characteristic loci, Lyapunov),
check.py (analyse_sample, analyse_strategy, check_gains, stability_report). This package
exports their public names.
"""

from .branch import BranchAnalysis, analyse_branch, branch_loops
from .check import (SampleAnalysis, StabilityError, StrategyAnalysis, analyse_sample,
                    analyse_strategy, check_gains, stability_report)
from .loop import (N_LEGS, LoopModel, cross_coupling_state_space, error_map_jacobian,
                   leg_plant, linearise_leg_dynamics, loop_model, sample_indices)
from .margins import LyapunovResult, Margins, lyapunov, siso_margins

__all__ = ['StabilityError', 'Margins', 'BranchAnalysis', 'SampleAnalysis', 'StrategyAnalysis',
           'LyapunovResult', 'analyse_branch', 'branch_loops', 'siso_margins',
           'linearise_leg_dynamics', 'leg_plant', 'cross_coupling_state_space',
           'error_map_jacobian', 'LoopModel', 'loop_model', 'analyse_sample',
           'analyse_strategy', 'lyapunov', 'check_gains', 'sample_indices', 'stability_report',
           'N_LEGS']
