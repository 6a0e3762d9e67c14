#!/usr/bin/env python3
"""Benchmark of the 1 kHz closed loop's hot path (controller step + plant step), no ROS.

Prints one JSON line per figure, all measured in this run, each with the numpy reference
figure it replaces where there is one ("reference", "speedup"):
  kernel_forward_us         parallel forward kinematics, one sample, warm start
  kernel_jacobian_us        the exact J at one sample
  kernel_leg_space_terms_us M_q, C_q, G_q of eq. (25) at one sample
  kernel_tool_state_us      true tool pose + velocity (OmprRobot.forward + tool_velocity)
  controller_step_us        ContourController.step, ff_ccc, in the closed loop
  plant_step_us             ServoPlant.step (5 inner steps, dynamics, tool pose), closed loop
  closed_loop_step_us       one control period of the bare loop below (both steps + the
                            command)
  loop_rtf                  simulated s per wall s of that bare loop over the paper's arc
  batch_rtf                 simulated s per wall s of the batch mode itself
                            (ompr_experiments.core.batch.simulate, full=True: what a batch
                            run records) over the paper's whole arc (20 s + 0.5 s settle,
                            ff_ccc, 1 kHz, the default plant), its loop's own wall time
                            (run['wall_time_s']); best and median of --repeat runs; goal >= 20
  batch_step_us             that loop's wall time per control period (best run)
  fast_vs_reference_tool_m  max |tool position fast - numpy| over the reference run
  deterministic             two fast runs give bitwise identical tool trajectories (bare
                            loop and batch mode; batch_equals_loop: the batch mode's equals
                            the bare loop's over the loop's steps)
  warm_up_s                 constructing the fast plant + controller (numba cache loaded)
  jit_compile_s             (--cold) the same with an empty numba cache, in a subprocess
The bare loop is the cores' public per-step API: controller.step -> PlantCommand ->
plant.step (new state each step); the batch mode steps the same cores with less Python per
period (ContourController.step_into, ServoPlant.step(out=state), one row copy each way).
Times are the best of --repeat runs (the machine is shared: the best run is the one least
disturbed); the numpy reference loop runs --reference-steps steps (it is ~15x slower); it
is also the "reference" of loop_rtf and batch_rtf.
Usage: benchmarks/bench_hotpath.py [--repeat 3] [--reference-steps 2000] [--cold]
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np


def _emit(name, value, unit, reference=None, **extra):
    line = {'figure': name, 'value': value, 'unit': unit}
    if reference is not None:
        line['reference'] = reference
        if isinstance(value, (int, float)) and value:
            line['speedup'] = round(reference / value, 2) if unit == 'us' else \
                round(value / reference, 2)
    line.update(extra)
    print(json.dumps(line), flush=True)


def _best(fn, number, repeat):
    best = None
    for _ in range(repeat):
        start = time.perf_counter()
        for _ in range(number):
            fn()
        wall = (time.perf_counter() - start) / number
        best = wall if best is None else min(best, wall)
    return best * 1e6


def _setup(fast):
    from ompr_contour_ctrl.core.controller import ContourController
    from ompr_contour_ctrl.core.controller_config import load_controller_config
    from ompr_contour_ctrl.core.trajectories import build_trajectory
    from ompr_kinematics.core.robot import OmprRobot
    from ompr_kinematics.core.robot_model import load_robot
    from ompr_sim_plant.core.plant import PlantOptions, ServoPlant
    model = load_robot()
    task = build_trajectory('arc')
    joints = OmprRobot(model).inverse_solution(task)
    start = time.perf_counter()
    controller = ContourController(model, joints, load_controller_config(), 'ff_ccc', 1e-3,
                                   fast=fast)
    plant = ServoPlant(model, PlantOptions(control_period=1e-3, seed=1), fast=fast)
    construction = time.perf_counter() - start
    steps = int(round((joints.time[-1] - joints.time[0]) / 1e-3))
    return model, joints, controller, plant, steps, construction


def _loop(controller, plant, q0, steps, timed=False, record=None):
    """The batch mode's loop; returns (wall s, controller s, plant s)."""
    from ompr_sim_plant.core.plant import PlantCommand
    controller.reset()
    state = plant.reset(q0)
    clock = time.perf_counter
    t_ctrl = t_plant = 0.0
    start = clock()
    if timed:
        for k in range(steps):
            a = clock()
            out = controller.step(k, state.position, state.velocity)
            b = clock()
            state = plant.step(PlantCommand(out.position_reference, out.compensation,
                                            out.velocity_feedforward, out.torque_feedforward,
                                            step_index=k))
            c = clock()
            t_ctrl += b - a
            t_plant += c - b
    elif record is not None:
        for k in range(steps):
            out = controller.step(k, state.position, state.velocity)
            state = plant.step(PlantCommand(out.position_reference, out.compensation,
                                            out.velocity_feedforward, out.torque_feedforward,
                                            step_index=k))
            record[k] = state.tool_position
    else:
        for k in range(steps):
            out = controller.step(k, state.position, state.velocity)
            state = plant.step(PlantCommand(out.position_reference, out.compensation,
                                            out.velocity_feedforward, out.torque_feedforward,
                                            step_index=k))
    return clock() - start, t_ctrl, t_plant


def _batch(repeat):
    """simulate('arc', 'ff_ccc', full=True) `repeat` times: (loop wall times s, sim s, steps,
    tool trajectory of the last run)."""
    from ompr_experiments.core.batch import simulate
    simulate('arc', 'ff_ccc', path_parameters={'duration': 0.5})       # first-run costs
    walls = []
    for _ in range(repeat):
        data, extras = simulate('arc', 'ff_ccc', full=True)
        walls.append(extras['wall_time_s'])
    return walls, data.run['sim_time_s'], data.position.shape[0] - 1, data.tool_position


def _kernels(model, repeat):
    from ompr_kinematics.core.fast import FastKinematics
    from ompr_kinematics.core.robot import OmprRobot
    robot = OmprRobot(model)
    fk = FastKinematics(model)
    pm, dyn = robot.parallel, robot.dynamics
    r2 = pm.home_r2 + np.array([0.05, 0.02, 0.0])
    v = np.array([0.01, 0.02, -0.01])
    legs = pm.leg_lengths(r2)
    guess = r2 + 1e-5
    q = np.concatenate([legs, [3.0, 1.9]])
    qd = np.full(5, 0.01)
    r2o, J = np.empty(3), np.empty((3, 3))
    terms = (np.empty((3, 3)), np.empty((3, 3)), np.empty(3))
    tool = fk.tool_state(q, qd, r2)
    cases = [
        ('kernel_forward_us', lambda: pm.forward(legs, guess),
         lambda: fk.forward(legs, guess, out=r2o), 20000),
        ('kernel_jacobian_us', lambda: pm.jacobian(r2), lambda: fk.jacobian(r2, out=J), 20000),
        ('kernel_leg_space_terms_us', lambda: dyn.leg_space_terms(r2, v),
         lambda: fk.leg_space_terms(r2, v, out=terms), 2000),
        ('kernel_tool_state_us',
         lambda: (robot.forward(q, r2_guess=r2), robot.tool_velocity(q, qd, r2_guess=r2)),
         lambda: fk.tool_state(q, qd, r2, out=tool), 5000),
    ]
    for name, reference, fast, number in cases:
        ref_us = _best(reference, max(200, number // 10), repeat)
        fast_us = _best(fast, number, repeat)
        _emit(name, round(fast_us, 3), 'us', round(ref_us, 3))


def _cold_compile():
    """Construct the fast plant + controller with an empty numba cache (subprocess)."""
    code = ('import time, sys; sys.argv = ["x"]; import bench_hotpath as b; '
            't = time.perf_counter(); b._setup(True); print(time.perf_counter() - t)')
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        out = subprocess.run([sys.executable, '-c', code], env=env, check=True,
                             capture_output=True, text=True,
                             cwd=os.path.dirname(os.path.abspath(__file__)))
    return float(out.stdout.strip().splitlines()[-1])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--reference-steps', type=int, default=2000)
    parser.add_argument('--cold', action='store_true',
                        help='also measure the numba compile time with an empty cache')
    args = parser.parse_args(argv)
    from ompr_kinematics.core.jit import HAVE_JIT
    _emit('machine', platform.machine(), '', python=sys.version.split()[0],
          numpy=np.__version__, jit=HAVE_JIT, cpus=os.cpu_count(),
          load_average=[round(x, 2) for x in os.getloadavg()])
    model, joints, controller, plant, steps, construction = _setup(True)
    q0 = joints.position[0]
    _kernels(model, args.repeat)
    # reference (numpy) loop over the first reference_steps periods
    _, _, rcontroller, rplant, _, _ = _setup(False)
    nref = min(args.reference_steps, steps)
    ref_tool = np.empty((nref, 3))
    ref_wall = min(_loop(rcontroller, rplant, q0, nref)[0] for _ in range(args.repeat))
    timed = [_loop(rcontroller, rplant, q0, nref, timed=True) for _ in range(args.repeat)]
    ref_ctrl = min(t[1] for t in timed) / nref * 1e6
    ref_plant = min(t[2] for t in timed) / nref * 1e6
    _loop(rcontroller, rplant, q0, nref, record=ref_tool)
    # the fast loop over the whole arc
    walls = [_loop(controller, plant, q0, steps)[0] for _ in range(args.repeat)]
    timed = [_loop(controller, plant, q0, steps, timed=True) for _ in range(args.repeat)]
    ctrl = min(t[1] for t in timed) / steps * 1e6
    plant_us = min(t[2] for t in timed) / steps * 1e6
    wall = min(walls)
    _emit('controller_step_us', round(ctrl, 2), 'us', round(ref_ctrl, 2))
    _emit('plant_step_us', round(plant_us, 2), 'us', round(ref_plant, 2))
    _emit('closed_loop_step_us', round(wall / steps * 1e6, 2), 'us',
          round(ref_wall / nref * 1e6, 2))
    ref_rtf = round(nref * 1e-3 / ref_wall, 2)
    _emit('loop_rtf', round(steps * 1e-3 / wall, 2), 'sim_s/wall_s', ref_rtf, steps=steps,
          path='arc', strategy='ff_ccc', control_rate_hz=1000, runs=args.repeat,
          median_rtf=round(steps * 1e-3 / float(np.median(walls)), 2))
    batch_walls, sim_s, batch_steps, batch_tool = _batch(args.repeat)
    _emit('batch_rtf', round(sim_s / min(batch_walls), 2), 'sim_s/wall_s', ref_rtf, goal=20,
          steps=batch_steps, path='arc', strategy='ff_ccc', control_rate_hz=1000,
          runs=args.repeat, median_rtf=round(sim_s / float(np.median(batch_walls)), 2),
          mode='ompr_experiments.core.batch.simulate(full=True)')
    _emit('batch_step_us', round(min(batch_walls) / batch_steps * 1e6, 2), 'us',
          steps=batch_steps)
    tool_a = np.empty((steps, 3))
    tool_b = np.empty((steps, 3))
    _loop(controller, plant, q0, steps, record=tool_a)
    _loop(controller, plant, q0, steps, record=tool_b)
    _emit('fast_vs_reference_tool_m', float(np.abs(tool_a[:nref] - ref_tool).max()), 'm',
          steps=nref)
    _, _, _, batch_again = _batch(1)
    _emit('deterministic', bool(np.array_equal(tool_a, tool_b)
                                and np.array_equal(batch_tool, batch_again)), '', steps=steps,
          batch_steps=batch_steps,
          batch_equals_loop=bool(np.array_equal(batch_tool[1:steps + 1], tool_a)))
    _emit('warm_up_s', round(construction, 3), 's')
    if args.cold:
        _emit('jit_compile_s', round(_cold_compile(), 2), 's')
    return 0


if __name__ == '__main__':
    sys.exit(main())
