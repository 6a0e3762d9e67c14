# Robustness of the strategies to plant-model mismatch, measurement noise and command
# latency (docs/robustness.md), batch mode: was benchmarks/robustness_study.py.
#
#   ros2 run ompr_experiments study run robustness --out /tmp/robustness   # 54 cells
#   ros2 run ompr_experiments study report /tmp/robustness
#   (docs/robustness.md: the `study table` command of each of its tables)
#
# The controller always has the nominal robot model; only the simulated plant changes
# (servo_plant options, PlantOptions) or the command reaches it d periods late
# (command_delay: the real-time mode's latency in whole periods, made deterministic).
# Paths: the experiment matrix's quick variants (config/paper_experiments.yaml `quick`:
# the paper's speeds over part of the path), smooth start and stop, 1 kHz, seed 1.
# Metric: max in-plane contour error over the motion, the settle left out (A11, M11).
# robustness_ilc.yaml has the ff_ccc_ilc part.
study: robustness
description: >
  Robustness (54 cells, ~1 min on 2 cores): pid, ccc, ff_ccc on the quick line and arc
  against mass and friction mismatch, encoder-level noise and 2 / 5 periods of latency.
mode: batch
fixed:
  seed: 1
  duration: 5.0
  trajectory_planner.time_scaling: smooth
  trajectory_planner.ramp_time: 1.0
  trajectory_planner.line.end_x: -0.175                 # quick line: 175 mm in 5 s
  trajectory_planner.arc.sweep: 1.5707963267948966      # quick arc: a quarter circle in 5 s
axes:
  - name: case
    cases:
      nominal: {}
      mass -20%: {servo_plant.mass_scale: 0.8}
      mass +20%: {servo_plant.mass_scale: 1.2}
      friction -20%: {servo_plant.friction_scale: 0.8}
      friction +20%: {servo_plant.friction_scale: 1.2}
      mass & friction +20%: {servo_plant.mass_scale: 1.2, servo_plant.friction_scale: 1.2}
      # encoder-level noise on the joint states the controller reads: legs 20 nm / 20 um/s,
      # heads 0.2 urad / 0.2 mrad/s (docs/ilc.md)
      noise:
        servo_plant.position_noise_std: [2.0e-8, 2.0e-8, 2.0e-8, 2.0e-7, 2.0e-7]
        servo_plant.velocity_noise_std: [2.0e-5, 2.0e-5, 2.0e-5, 2.0e-4, 2.0e-4]
      latency 2 ms: {command_delay: 2}
      latency 5 ms: {command_delay: 5}
  - grid:
      path: [line, arc]
      strategy: [pid, ccc, ff_ccc]
metrics: [max_contour_error_mm, rms_contour_error_mm, max_contour_error_3d_mm]
analysis: [margins]            # the linearised loop with the cell's delay (5 samples)
