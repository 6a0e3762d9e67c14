# Plant profile "prototype" (ompr_sim_plant/core/profiles.py): the imperfections of a real
# OMPR prototype, each sized in docs/assumptions.md P20 with its source or reasoning.
# Chosen with --profile prototype (run_experiment.sh, run_paper_experiments.sh, the batch
# CLI, study specs). Only the two stiffnesses are calibrated (to the paper's maximum
# contour errors of pid and ff_ccc: benchmarks/prototype_calibration.py); everything else
# is fixed before any run.
servo_plant:
  ros__parameters:
    # 20-bit motor encoders (2^20 counts/rev): legs 10 mm lead / 2^20, heads 2 pi / (2^20 x 100)
    encoder_resolution: [9.5367431640625e-09, 9.5367431640625e-09, 9.5367431640625e-09,
                         5.992112452678286e-08, 5.992112452678286e-08]
    # the real moving masses exceed the controller's CAD model (cables, hoses, CCOS unit)
    mass_scale: 1.1
    # friction above the feedforward's identified model (seals, preload, temperature)
    friction_scale: [1.2, 1.2, 1.2, 1.2, 1.2]
    # one servo cycle between the controller's command and the drives (fieldbus, PMAC)
    command_latency: 1
    # transmission after the motor encoders (semi-closed loop), calibrated: legs N/m, heads N*m/rad
    transmission_stiffness: [3.75e+07, 3.75e+07, 3.75e+07, 1.0e+05, 1.0e+05]
