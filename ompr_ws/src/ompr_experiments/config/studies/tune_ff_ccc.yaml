# Tuning of ff_ccc's cross-coupling controller G_c (kp, ki) and speed feedforward K_sv with
# Optuna (TPE) on the quick line and arc against a Monte Carlo set of plant mismatches,
# then validation of the default and the tuned gains on a spiral and a raster through the
# node graph (docs/studies.md has the result).
#
#   flock /tmp/ompr_heavy.lock ros2 run ompr_experiments study tune tune_ff_ccc \
#       --out /tmp/tune_ff_ccc           # 40 trials x 8 cells, then 4 graph runs
#   scripts/run_experiment.sh --path arc --strategy ff_ccc --out /tmp/arc_tuned \
#       --params /tmp/tune_ff_ccc/best_params.yaml
#
# Objective: the worst max in-plane contour error over the 8 cells of a trial (2 paths x
# 4 plants). Constraint: the worst gain margin of the linearised cross-coupled loop over
# the cells >= 2 (lock-step); gains the controller's start-up check refuses fail the trial.
study: tune_ff_ccc
description: >
  Tune ff_ccc (kp, ki, K_sv) with TPE on the quick line and arc x 4 plant mismatches (mass,
  friction, random spread, encoder noise); validate on a spiral and a raster in the graph.
mode: batch
fixed:
  strategy: ff_ccc
  seed: 1
  duration: 5.0
  trajectory_planner.time_scaling: smooth
  trajectory_planner.ramp_time: 1.0
  trajectory_planner.line.end_x: -0.175
  trajectory_planner.arc.sweep: 1.5707963267948966
  servo_plant.position_noise_std: [2.0e-8, 2.0e-8, 2.0e-8, 2.0e-7, 2.0e-7]
  servo_plant.velocity_noise_std: [2.0e-5, 2.0e-5, 2.0e-5, 2.0e-4, 2.0e-4]
axes:
  - grid:
      path: [line, arc]
  - random:
      count: 4
      seed: 11
      draws:
        servo_plant.mass_scale: {uniform: [0.8, 1.2]}
        servo_plant.friction_scale: {uniform: [0.8, 1.2]}
        servo_plant.mismatch_std: {uniform: [0.0, 0.1]}
metrics: [max_contour_error_mm, rms_contour_error_mm]
tune:
  trials: 40
  seed: 3
  parameters:
    gains.strategies.ff_ccc.cross_coupling_controller.kp: {log_uniform: [0.3, 12.0]}
    gains.strategies.ff_ccc.cross_coupling_controller.ki: {log_uniform: [1.0, 300.0]}
    gains.strategies.ff_ccc.speed_feedforward_gain: {uniform: [0.9, 1.1]}
  objective: max_contour_error_mm
  min_gain_margin: 2.0
  validate:
    mode: graph
    fixed:
      strategy: ff_ccc
      seed: 1
      trajectory_planner.time_scaling: smooth
      trajectory_planner.ramp_time: 1.0
    axes:
      - name: validation_path
        cases:
          spiral: {path: spiral, duration: 10.0, trajectory_planner.spiral.turns: 0.625}
          raster: {path: raster, trajectory_planner.mirror_diameter: 0.08}
