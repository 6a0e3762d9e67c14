# ILC study (docs/ilc.md): ff_ccc against ff_ccc_ilc over repeated passes, batch mode;
# was benchmarks/ilc_study.py. The paper presets with the experiment matrix's planner
# parameters (smooth start and stop, ramp 1 s: line 700 mm in 20 s, arc once round in
# 20 s, spiral 2.5 turns in 40 s), 1 kHz, seed 1; open paths return at 0.2 m/s, dwell
# 0.5 s. Encoder-level measurement noise on what the controller reads. ff_ccc runs 2
# passes (no learning), ff_ccc_ilc 50. Metric: the max and RMS in-plane contour error of
# every pass (pass<N>.*). Heavy: ~1000 s simulated per ILC cell.
#
#   flock /tmp/ompr_heavy.lock ros2 run ompr_experiments study run ilc_study --out /tmp/ilc
study: ilc_study
description: >
  ILC study (6 heavy cells): ff_ccc (2 passes) and ff_ccc_ilc (50 passes) on the paper's
  line, arc and spiral with encoder-level noise; the contour error of every pass.
mode: batch
fixed:
  seed: 1
  trajectory_planner.time_scaling: smooth
  trajectory_planner.ramp_time: 1.0
  trajectory_planner.return_speed: 0.2
  servo_plant.position_noise_std: [2.0e-8, 2.0e-8, 2.0e-8, 2.0e-7, 2.0e-7]
  servo_plant.velocity_noise_std: [2.0e-5, 2.0e-5, 2.0e-5, 2.0e-4, 2.0e-4]
axes:
  - name: run
    cases:
      ff_ccc: {strategy: ff_ccc, passes: 2}
      ff_ccc_ilc: {strategy: ff_ccc_ilc, passes: 50}
  - grid:
      path: [line, arc, spiral]
metrics: [max_contour_error_mm, rms_contour_error_mm, max_contour_error_3d_mm]
per_pass: true
analysis: [ilc_convergence]
