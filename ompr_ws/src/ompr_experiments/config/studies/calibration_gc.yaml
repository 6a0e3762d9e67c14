# The G_c calibration (docs/assumptions.md C7-C9): the gc and margins parts of the former
# benchmarks/calibration_sweep.py. The cross-coupling controller's kp / ki of ccc and
# ff_ccc on the paper's three paths at the default plant, each with the linearised loop's
# margins (5 samples of the cell's reference) in lock-step; calibration_margins.yaml has
# the margins with latency. Paper: ccc 0.018 / 0.069 / 0.121 mm, ff_ccc 0.006 / 0.021 /
# 0.030 mm.
#
#   flock /tmp/ompr_heavy.lock ros2 run ompr_experiments study run calibration_gc \
#       --out /tmp/calibration_gc
study: calibration_gc
description: >
  G_c calibration (C7-C9, 39 cells): kp / ki sweeps of ccc and ff_ccc on the paper's three
  paths with the loop's margins.
mode: batch
fixed:
  trajectory_planner.time_scaling: smooth
  trajectory_planner.ramp_time: 1.0
axes:
  - name: gain_set
    cases:
      ccc kp 0.5 ki 0: {strategy: ccc, gains.strategies.ccc.cross_coupling_controller.kp: 0.5, gains.strategies.ccc.cross_coupling_controller.ki: 0.0}
      ccc kp 0.75 ki 0: {strategy: ccc, gains.strategies.ccc.cross_coupling_controller.kp: 0.75, gains.strategies.ccc.cross_coupling_controller.ki: 0.0}
      ccc kp 1 ki 0: {strategy: ccc, gains.strategies.ccc.cross_coupling_controller.kp: 1.0, gains.strategies.ccc.cross_coupling_controller.ki: 0.0}
      ccc kp 1.5 ki 0: {strategy: ccc, gains.strategies.ccc.cross_coupling_controller.kp: 1.5, gains.strategies.ccc.cross_coupling_controller.ki: 0.0}
      ccc kp 1 ki 1: {strategy: ccc, gains.strategies.ccc.cross_coupling_controller.kp: 1.0, gains.strategies.ccc.cross_coupling_controller.ki: 1.0}
      ccc kp 1 ki 2: {strategy: ccc, gains.strategies.ccc.cross_coupling_controller.kp: 1.0, gains.strategies.ccc.cross_coupling_controller.ki: 2.0}
      ccc kp 2 ki 20: {strategy: ccc, gains.strategies.ccc.cross_coupling_controller.kp: 2.0, gains.strategies.ccc.cross_coupling_controller.ki: 20.0}
      ff_ccc kp 0 ki 0: {strategy: ff_ccc, gains.strategies.ff_ccc.cross_coupling_controller.kp: 0.0, gains.strategies.ff_ccc.cross_coupling_controller.ki: 0.0}
      ff_ccc kp 2 ki 20: {strategy: ff_ccc, gains.strategies.ff_ccc.cross_coupling_controller.kp: 2.0, gains.strategies.ff_ccc.cross_coupling_controller.ki: 20.0}
      ff_ccc kp 3 ki 30: {strategy: ff_ccc, gains.strategies.ff_ccc.cross_coupling_controller.kp: 3.0, gains.strategies.ff_ccc.cross_coupling_controller.ki: 30.0}
      ff_ccc kp 2 ki 40: {strategy: ff_ccc, gains.strategies.ff_ccc.cross_coupling_controller.kp: 2.0, gains.strategies.ff_ccc.cross_coupling_controller.ki: 40.0}
      ff_ccc kp 3 ki 60: {strategy: ff_ccc, gains.strategies.ff_ccc.cross_coupling_controller.kp: 3.0, gains.strategies.ff_ccc.cross_coupling_controller.ki: 60.0}
      ff_ccc kp 4 ki 40: {strategy: ff_ccc, gains.strategies.ff_ccc.cross_coupling_controller.kp: 4.0, gains.strategies.ff_ccc.cross_coupling_controller.ki: 40.0}
  - grid:
      path: [line, arc, spiral]
metrics: [max_contour_error_mm, rms_contour_error_mm]
analysis: [margins]
