# The calibration of the servo gains (docs/assumptions.md C1-C5), batch mode: the
# decompose, verify and sensitivity parts of the former benchmarks/calibration_sweep.py.
# pid on the paper's matrix (line, arc, spiral; smooth start and stop, ramp 1 s), each
# case a change of the robot file (ompr_kinematics/config/ompr_robot.yaml) or the gains
# file. Metric: max in-plane contour error (mm), against the paper's pid figures
# 0.027 / 0.223 / 0.213 mm. ~25 s of CPU per case (the three paths).
#
#   flock /tmp/ompr_heavy.lock ros2 run ompr_experiments study run calibration_pid \
#       --out /tmp/calibration_pid
study: calibration_pid
description: >
  Servo-gain calibration (C1-C5, 54 cells): pid on the paper's three paths for the
  default gains, the decomposition of the error and the K_p candidates and sensitivities.
mode: batch
fixed:
  strategy: pid
  trajectory_planner.time_scaling: smooth
  trajectory_planner.ramp_time: 1.0
axes:
  - name: case
    cases:
      # decompose: where the pid contour error comes from (C2)
      defaults: {}
      heads without speed feedforward: {gains.heads.speed_feedforward_gain: 0.0}
      no friction (legs, heads):
        robot.servo.legs.defaults.coulomb_friction: 0.0
        robot.servo.legs.defaults.viscous_friction: 0.0
        robot.servo.heads.defaults.coulomb_friction: 0.0
        robot.servo.heads.defaults.viscous_friction: 0.0
      K_p 50 on every leg (before C3): &kp50
        robot.servo.legs.defaults.K_p: 50.0
        robot.servo.legs.per_axis.ups1.K_p: 50.0
        robot.servo.legs.per_axis.ups3.K_p: 50.0
      K_p 50 on every leg, heads no ff:
        <<: *kp50
        gains.heads.speed_feedforward_gain: 0.0
      # verify: K_p of ups1 / ups2 / ups3 from the linear lag model (C3, C4)
      K_p 55 / 50 / 50: {robot.servo.legs.per_axis.ups1.K_p: 55.0, robot.servo.legs.defaults.K_p: 50.0, robot.servo.legs.per_axis.ups3.K_p: 50.0}
      K_p 56 / 50 / 50: {robot.servo.legs.per_axis.ups1.K_p: 56.0, robot.servo.legs.defaults.K_p: 50.0, robot.servo.legs.per_axis.ups3.K_p: 50.0}
      K_p 50 / 45 / 45: {robot.servo.legs.per_axis.ups1.K_p: 50.0, robot.servo.legs.defaults.K_p: 45.0, robot.servo.legs.per_axis.ups3.K_p: 45.0}
      K_p 51 / 45 / 45: {robot.servo.legs.per_axis.ups1.K_p: 51.0, robot.servo.legs.defaults.K_p: 45.0, robot.servo.legs.per_axis.ups3.K_p: 45.0}
      K_p 48 / 42.5 / 42.5: {robot.servo.legs.per_axis.ups1.K_p: 48.0, robot.servo.legs.defaults.K_p: 42.5, robot.servo.legs.per_axis.ups3.K_p: 42.5}
      K_p 40.6 / 35 / 34.3: {robot.servo.legs.per_axis.ups1.K_p: 40.6, robot.servo.legs.defaults.K_p: 35.0, robot.servo.legs.per_axis.ups3.K_p: 34.3}
      # sensitivity of pid to one change (C5)
      heads K_p 45: {robot.servo.heads.defaults.K_p: 45.0}
      ups1 K_pv +20 %: {robot.servo.legs.per_axis.ups1.K_pv: 540.0}
      ups2 K_pv -20 %: {robot.servo.legs.per_axis.ups2.K_pv: 360.0}
      ups1 friction x2: {robot.servo.legs.per_axis.ups1.coulomb_friction: 80.0, robot.servo.legs.per_axis.ups1.viscous_friction: 300.0}
      legs friction x3: {robot.servo.legs.defaults.coulomb_friction: 120.0, robot.servo.legs.defaults.viscous_friction: 450.0}
      ups3 K_p +2 %: {robot.servo.legs.per_axis.ups3.K_p: 45.9}
  - grid:
      path: [line, arc, spiral]
metrics: [max_contour_error_mm, rms_contour_error_mm, max_velocity_error_x_mm_s,
          max_velocity_error_y_mm_s]
