#!/usr/bin/env python3
"""The compute time per control period of every registered strategy, and whether the
model predictive contouring controller keeps the 1 kHz period in real-time mode.

Prints one JSON line per figure (benchmarks/run.sh runs it through bench_all.py):
  controller_step_us   per strategy: ContourController.step in the bare closed loop
                       (controller.step -> plant.step, the paper's arc from its start,
                       --steps periods, 1 kHz), the mean, p50, p99 and max; "reference":
                       ff_ccc's mean in this run (the compiled Fig. 7 kernel), "ratio"
                       the strategy's mean over it
  mpcc_solve_us        the MPCC's QP solves alone (OSQP), p50 / p99 / max
  mpcc_sustainable_hz  1 / p99 of the MPCC's step: the control rate it keeps
  mpcc_realtime        --realtime-s of the node graph in real-time mode at 1 kHz with the
                       MPCC (run_experiment.sh --mode realtime): late, missing and overrun
                       steps from the plant's summary (keeps_1khz: none of them)
Usage: benchmarks/bench_strategies.py [--steps 3000] [--realtime-s 10] [--skip-realtime]
"""

import argparse
import json
import os
import re
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))


def _emit(name, value, unit, **extra):
    line = {'figure': name, 'value': value, 'unit': unit}
    line.update(extra)
    print(json.dumps(line), flush=True)


def step_times(strategy, steps):
    """(per-step controller times in s, the controller) over the bare closed loop."""
    from ompr_contour_ctrl.core.controller import ContourController
    from ompr_contour_ctrl.core.controller_config import load_controller_config
    from ompr_contour_ctrl.core.trajectories import build_trajectory
    from ompr_kinematics.core.robot import OmprRobot
    from ompr_kinematics.core.robot_model import load_robot
    from ompr_sim_plant.core.plant import PlantCommand, PlantOptions, ServoPlant
    model = load_robot()
    joints = OmprRobot(model).inverse_solution(build_trajectory('arc'))
    controller = ContourController(model, joints, load_controller_config(), strategy, 1e-3)
    plant = ServoPlant(model, PlantOptions(control_period=1e-3, seed=1))
    state = plant.reset(joints.position[0])
    clock = time.perf_counter
    times = np.empty(steps)
    for k in range(steps):
        a = clock()
        out = controller.step(k, state.position, state.velocity)
        times[k] = clock() - a
        state = plant.step(PlantCommand(out.position_reference, out.compensation,
                                        out.velocity_feedforward, out.torque_feedforward,
                                        step_index=k))
    return times, controller


SUMMARY = re.compile(r'late (\d+), missing (\d+), stale (\d+), held (\d+), overruns (\d+); '
                     r'command latency mean ([\d.]+) ms, p50 ([\d.]+) ms, p99 ([\d.]+) ms')


def realtime(seconds):
    import bench_common
    import bench_lockstep
    from bench_all import _arc_params
    bench_common.loopback_environment()
    with tempfile.TemporaryDirectory(prefix='ompr_bench_mpcc_') as work:
        params = _arc_params(work, seconds, 'mpcc_rt.yaml')
        r = bench_lockstep.run_graph('arc', 'mpcc', None, os.path.join(work, 'rt'),
                                     params=params, mode='realtime')
    match = SUMMARY.search(r['log'])
    if not match:
        raise RuntimeError('no real-time summary in the plant log')
    late, missing, stale, held, overruns = (int(match.group(i)) for i in range(1, 6))
    _emit('mpcc_realtime', {'keeps_1khz': late + missing + overruns == 0,
                            'deadline_misses': late + missing + overruns}, '',
          control_rate_hz=1000, steps=r['steps'], late=late, missing=missing, stale=stale,
          held=held, overruns=overruns, latency_ms_p50=float(match.group(7)),
          latency_ms_p99=float(match.group(8)), load_average=list(os.getloadavg()))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--steps', type=int, default=3000)
    parser.add_argument('--realtime-s', type=float, default=10.0)
    parser.add_argument('--skip-realtime', action='store_true')
    args = parser.parse_args(argv)
    from ompr_contour_ctrl.core.strategies import strategy_names
    results = {}
    for strategy in strategy_names():
        if strategy == 'ff_ccc_ilc':
            continue                      # = ff_ccc until a pass has been learned
        times, controller = step_times(strategy, args.steps)
        results[strategy] = times
        if strategy == 'mpcc':
            solves = np.asarray(controller.implementation.solve_times) * 1e6
            _emit('mpcc_solve_us', round(float(np.percentile(solves, 50)), 1), 'us',
                  p99=round(float(np.percentile(solves, 99)), 1),
                  max=round(float(solves.max()), 1), solves=int(solves.size))
    reference = float(results['ff_ccc'].mean() * 1e6)
    for strategy, times in results.items():
        us = times * 1e6
        _emit('controller_step_us', round(float(us.mean()), 2), 'us', strategy=strategy,
              p50=round(float(np.percentile(us, 50)), 2),
              p99=round(float(np.percentile(us, 99)), 2), max=round(float(us.max()), 1),
              reference=round(reference, 2), ratio=round(float(us.mean()) / reference, 1),
              steps=args.steps, path='arc', load_average=list(os.getloadavg()))
    p99 = float(np.percentile(results['mpcc'], 99))
    _emit('mpcc_sustainable_hz', round(1.0 / p99, 1), 'Hz', step_p99_us=round(p99 * 1e6, 1),
          note='1 / p99 of the MPCC controller step (the plant runs in its own process)')
    if not args.skip_realtime:
        realtime(args.realtime_s)
    return 0


if __name__ == '__main__':
    sys.exit(main())
