# Quick example: a first study to try (4 cells, well under a minute on 2 cores).
#
#   ros2 run ompr_experiments study run quick_example --out /tmp/quick_example
#   ros2 run ompr_experiments study report /tmp/quick_example
#
# pid against ff_ccc on a short line and a short arc (2 s of reference at the paper's
# speeds, smooth start and stop), batch mode. docs/studies.md explains every key.
study: quick_example
description: >
  Quick example (4 cells, < 1 min): pid and ff_ccc on 2 s of the line and the arc, batch mode.
mode: batch
fixed:
  duration: 2.0
  trajectory_planner.time_scaling: smooth
  trajectory_planner.ramp_time: 0.5
  trajectory_planner.line.end_x: -0.28       # 70 mm of the paper's line at its 35 mm/s
  trajectory_planner.arc.sweep: 0.6283185307179586   # 2 s of the paper's 20 s circle
axes:
  - grid:
      strategy: [pid, ff_ccc]
      path: [line, arc]
metrics: [max_contour_error_mm, rms_contour_error_mm, max_velocity_error_x_mm_s,
          max_velocity_error_y_mm_s]
analysis: [margins]
