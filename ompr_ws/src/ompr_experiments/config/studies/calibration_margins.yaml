# Margins of the chosen and neighbouring G_c sets with real-time latency of 0, 1, 2, 5
# periods (docs/assumptions.md C8): the margins part of the former
# benchmarks/calibration_sweep.py, as cells on the paper's arc (the linearised
# cross-coupled loop at 5 samples of the cell's reference, stability.analyse_strategy
# with the cell's command_delay; the run itself is simulated with the same delay).
#
#   ros2 run ompr_experiments study run calibration_margins --out /tmp/calibration_margins
study: calibration_margins
description: >
  G_c margins with latency (C8, 16 cells): ccc kp 1 and ff_ccc kp 2/3/4 on the arc, 0, 1,
  2, 5 periods of command delay; stability, gain and phase margins.
mode: batch
fixed:
  path: arc
  trajectory_planner.time_scaling: smooth
  trajectory_planner.ramp_time: 1.0
axes:
  - name: gain_set
    cases:
      ccc kp 1 ki 0: {strategy: ccc, gains.strategies.ccc.cross_coupling_controller.kp: 1.0, gains.strategies.ccc.cross_coupling_controller.ki: 0.0}
      ff_ccc kp 2 ki 20: {strategy: ff_ccc, gains.strategies.ff_ccc.cross_coupling_controller.kp: 2.0, gains.strategies.ff_ccc.cross_coupling_controller.ki: 20.0}
      ff_ccc kp 3 ki 30: {strategy: ff_ccc, gains.strategies.ff_ccc.cross_coupling_controller.kp: 3.0, gains.strategies.ff_ccc.cross_coupling_controller.ki: 30.0}
      ff_ccc kp 4 ki 40: {strategy: ff_ccc, gains.strategies.ff_ccc.cross_coupling_controller.kp: 4.0, gains.strategies.ff_ccc.cross_coupling_controller.ki: 40.0}
  - grid:
      command_delay: [0, 1, 2, 5]
metrics: [max_contour_error_mm]
analysis: [margins]
