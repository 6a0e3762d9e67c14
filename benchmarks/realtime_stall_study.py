#!/usr/bin/env python3
"""How much late commands change a real-time run's contour error (docs/architecture.md,
"Real-time mode"), in the batch loop (deterministic, no ROS graph).

In real time the plant applies at tick k the latest command that has arrived
(docs/assumptions.md P15): on time that is command k and the run equals the lock-step one;
a stalled controller makes the plant apply the same older command for several periods.
This study replays that: the short arc of tests/e2e/test_realtime.py (R 200 mm, 1.5 s,
smooth start and stop), the batch loop's cores (core.batch), and either `stalls` random
stalls of L periods (the last command held for L periods) or each period late with a
probability p (the previous command applied). Metric: the max in-plane contour error
against the circle, |hypot(x, y) - R| of the true tool point (exact for an arc; the
reference stays within the sweep), as a ratio to the same run without late commands.

    python benchmarks/realtime_stall_study.py [--strategies pid ccc ff_ccc] > stalls.jsonl
"""

import argparse
import math
import sys

import numpy as np

ARC = {'arc.sweep': 2.0 * math.pi * 1.5 / 20.0, 'duration': 1.5, 'time_scaling': 'smooth',
       'ramp_time': 0.5}
RADIUS = 0.2
RATES = {1000: 5, 500: 5}              # control rate, Hz: plant inner steps (h = 0.2, 0.4 ms)


def max_contour_error(rate, strategy, late, seed=0):
    """Max |r - R| (m) of the run where `late(k, rng)` says whether step k applies the
    previous command instead of command k."""
    from ompr_contour_ctrl.core.controller import ContourController
    from ompr_contour_ctrl.core.controller_config import load_controller_config
    from ompr_contour_ctrl.core.trajectories import plan_trajectory
    from ompr_experiments.core.batch import run_steps
    from ompr_kinematics.core.robot import OmprRobot
    from ompr_kinematics.core.robot_model import load_robot
    from ompr_sim_plant.core.plant import PlantCommand, PlantOptions, ServoPlant
    period = round(1e9 / rate) * 1e-9
    model = load_robot()
    joints = OmprRobot(model).inverse_solution(plan_trajectory('arc', **ARC).samples)
    controller = ContourController(model, joints, load_controller_config(), strategy, period)
    plant = ServoPlant(model, PlantOptions(control_period=period, inner_steps=RATES[rate]))
    state = plant.reset(joints.position[0])
    rng = np.random.default_rng(seed)
    applied, worst = None, 0.0
    for k in range(run_steps(float(joints.time[-1] - joints.time[0]), 0.5, period)):
        out = controller.step(k, state.position.copy(), state.velocity.copy())
        command = PlantCommand(position_reference=out.position_reference.copy(),
                               compensation=out.compensation.copy(),
                               velocity_feedforward=out.velocity_feedforward.copy(),
                               torque_feedforward=out.torque_feedforward.copy())
        if applied is None or not late(k, rng):
            applied = command
        state = plant.step(applied)
        x, y = state.tool_position[0], state.tool_position[1]
        worst = max(worst, abs(math.hypot(x, y) - RADIUS))
    return worst


def stalls(count, length, steps_hint):
    """late(k, rng): `count` stalls of `length` periods at random steps."""
    chosen = {}

    def late(k, rng):
        if not chosen:
            chosen['starts'] = set(rng.integers(1, steps_hint - length, count).tolist())
            chosen['left'] = 0
        if k in chosen['starts']:
            chosen['left'] = length
        if chosen['left'] > 0:
            chosen['left'] -= 1
            return True
        return False
    return late


def main(argv=None):
    from bench_common import emit
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--strategies', nargs='+', default=['pid', 'ccc', 'ff_ccc'])
    parser.add_argument('--seeds', type=int, nargs='+', default=[1, 2])
    args = parser.parse_args(argv)
    for strategy in args.strategies:
        for rate in RATES:
            base = max_contour_error(rate, strategy, lambda k, rng: False)
            steps = int(2.0 * rate)
            for length in (3, 8, 20, 50):
                ratios = [max_contour_error(rate, strategy, stalls(3, length, steps), seed)
                          / base for seed in args.seeds]
                emit('stall_contour_error_ratio', [round(r, 2) for r in ratios], '1',
                     strategy=strategy, control_rate_hz=rate, stall_periods=length,
                     stall_ms=round(1e3 * length / rate, 1), stalls=3, seeds=args.seeds,
                     base_max_contour_error_um=round(base * 1e6, 3))
            ratios = [max_contour_error(rate, strategy,
                                        lambda k, rng: rng.random() < 0.1, seed) / base
                      for seed in args.seeds]
            emit('late_contour_error_ratio', [round(r, 2) for r in ratios], '1',
                 strategy=strategy, control_rate_hz=rate, late_share=0.1, seeds=args.seeds,
                 base_max_contour_error_um=round(base * 1e6, 3))
    return 0


if __name__ == '__main__':
    sys.exit(main())
