# The ff_ccc_ilc part of the robustness study (docs/robustness.md): was the ILC columns of
# benchmarks/robustness_study.py. The quick arc over 4 passes (return at 0.3 m/s, dwell
# 0.5 s), the same cases as robustness.yaml, the learning law's default Q-filter cutoff
# (40 Hz) and 15 Hz (the law for a loop with 5 periods of latency, which the model's check
# refuses at 40 Hz). Metric: the max contour error of every pass (pass4.*: the last).
#
#   ros2 run ompr_experiments study run robustness_ilc --out /tmp/robustness_ilc
study: robustness_ilc
description: >
  Robustness of ff_ccc_ilc (18 cells): the quick arc over 4 passes, the robustness cases,
  Q-filter cutoff 40 and 15 Hz, with the learning law's convergence value.
mode: batch
fixed:
  path: arc
  strategy: ff_ccc_ilc
  passes: 4
  seed: 1
  duration: 5.0
  trajectory_planner.time_scaling: smooth
  trajectory_planner.ramp_time: 1.0
  trajectory_planner.arc.sweep: 1.5707963267948966
  trajectory_planner.return_speed: 0.3
axes:
  - name: case
    cases:
      nominal: {}
      mass -20%: {servo_plant.mass_scale: 0.8}
      mass +20%: {servo_plant.mass_scale: 1.2}
      friction -20%: {servo_plant.friction_scale: 0.8}
      friction +20%: {servo_plant.friction_scale: 1.2}
      mass & friction +20%: {servo_plant.mass_scale: 1.2, servo_plant.friction_scale: 1.2}
      noise:
        servo_plant.position_noise_std: [2.0e-8, 2.0e-8, 2.0e-8, 2.0e-7, 2.0e-7]
        servo_plant.velocity_noise_std: [2.0e-5, 2.0e-5, 2.0e-5, 2.0e-4, 2.0e-4]
      latency 2 ms: {command_delay: 2}
      latency 5 ms: {command_delay: 5}
  - grid:
      gains.ilc.q_filter.cutoff: [40.0, 15.0]
metrics: [max_contour_error_mm, rms_contour_error_mm]
per_pass: true
analysis: [ilc_convergence]
