# Plant profile "ideal" (the default; ompr_sim_plant/core/profiles.py): the plant is the
# controller's own model. Rigid transmissions, exact encoders, the nominal masses and
# friction, no command latency in lock-step: every servo_plant parameter at its default.
# This is the plant of the README's table and docs/results.md.
servo_plant:
  ros__parameters: {}
