"""Batch mode: the node graph's cores stepped in one Python loop, no ROS.

The same calls as the nodes, in the same order, on the same numbers: the planner's
plan_trajectory, the solver's OmprRobot.inverse_solution, the plant's ServoPlant (started
at rest at the first reference pose) and the controller's ContourController answering
every state k with command k (the lock-step protocol). The lock-step graph and this loop
therefore give the same tool trajectory (tests/e2e/test_determinism.py checks it to
1e-9 m for every strategy and path).

    data = run_batch('arc', 'ff_ccc')              # -> RunData
    data = run_batch_parameters(node_parameters)   # the graph's per-node parameters
    data, extras = simulate(...)                    # RunData + what a bag needs besides

`run_batch_parameters` takes the parameters the graph's nodes get ({node: {name: value}},
what ompr_experiments.cli.prepare_run validates and writes), so that batch and graph see
the same numbers; `ompr_experiments.core.batch_bag.write_bag` writes the result as the
graph's bag (docs/batch.md).
"""

import collections
import math
import time as _time

import numpy as np

from ompr_contour_ctrl.core.controller import OUTPUT_IMAGE, ContourController
from ompr_kinematics.core.robot import OmprRobot
from ompr_kinematics.core.samples import control_period_ns
from ompr_sim_plant.core.plant import (STATE_IMAGE, PlantCommand, PlantOptions, ServoPlant,
                                       state_image)

from .run_cache import DIRECT
from .run_data import RunData


# Where the loop's flat rows keep each recorded quantity (see simulate).
_STATE_START = {name: a for name, a, _ in STATE_IMAGE}
_STATE_STOP = {name: b for name, _, b in STATE_IMAGE}
_OUTPUT_START = {name: a for name, a, _ in OUTPUT_IMAGE}
_OUTPUT_STOP = {name: b for name, _, b in OUTPUT_IMAGE}
_OUTPUT_SIZE = OUTPUT_IMAGE[-1][2]
_COMMAND_FIELDS = ('position_reference', 'compensation', 'velocity_feedforward',
                   'torque_feedforward')
_RECORDED = ('position', 'velocity', 'effort', 'tool_position', 'tool_velocity')
_RECORDED_FULL = _RECORDED + ('tool_rotation', 'tool_angular_velocity')


def run_steps(reference_duration, settle_time, period):
    """Number of plant steps of a lock-step run (the servo_plant node's rule): the plant
    publishes states 0..K and applies commands 0..K-1, K = ceil((duration + settle) / T)."""
    return int(math.ceil((reference_duration + settle_time) / period - 1e-9))


# The plant parameters (servo_plant node names) that are PlantOptions fields.
PLANT_OPTION_PARAMETERS = ('inner_steps', 'dynamics_interval', 'mass_scale', 'mismatch_std',
                           'encoder_resolution', 'position_noise_std', 'velocity_noise_std',
                           'disturbance_force', 'disturbance_std', 'disturbance_amplitude',
                           'disturbance_frequency', 'friction_scale', 'friction_velocity',
                           'transmission_stiffness', 'command_latency')
# Planner parameters that are not path parameters.
_PLANNER_NON_PATH = ('path', 'presets_file', 'use_sim_time')


def run_batch(path, strategy, *, path_parameters=None, control_rate=1000.0, seed=0,
              robot_file=None, gains_file=None, plant_options=None, settle_time=0.5,
              method='closed_form', progress=None, presets_file=None, command_delay=0,
              cache=None):
    """Simulate one run; returns its RunData.

    path_parameters: planner parameter overrides (e.g. {'duration': 2.0}, node names
    such as 'arc.sweep' too); plant_options: PlantOptions fields besides control_period
    and seed; progress: optional callable(fraction) called about every 10 %;
    command_delay, cache: see simulate.
    """
    return simulate(path, strategy, path_parameters=path_parameters,
                    control_rate=control_rate, seed=seed, robot_file=robot_file,
                    gains_file=gains_file, plant_options=plant_options,
                    settle_time=settle_time, method=method, progress=progress,
                    presets_file=presets_file, full=False, command_delay=command_delay,
                    cache=cache)[0]


def batch_arguments(node_parameters):
    """run_batch keyword arguments from the graph's per-node parameters
    ({'trajectory_planner': {...}, 'servo_plant': {...}, 'contour_controller': {...},
    'serial_inverse_solver': {...}}, each node's merged values as its parameter files give
    them): the same numbers the nodes would use (defaults where a node has its own)."""
    planner = dict(node_parameters.get('trajectory_planner', {}))
    plant = dict(node_parameters.get('servo_plant', {}))
    controller = dict(node_parameters.get('contour_controller', {}))
    solver = dict(node_parameters.get('serial_inverse_solver', {}))
    if 'path' not in planner:
        raise ValueError('trajectory_planner.path is required')
    plant_rate = float(plant.get('control_rate', 1000.0))
    controller_rate = float(controller.get('control_rate', plant_rate))
    if plant_rate != controller_rate:
        raise ValueError('control_rate of servo_plant (%g) and contour_controller (%g) differ'
                         % (plant_rate, controller_rate))
    options = {}
    for name in PLANT_OPTION_PARAMETERS:
        if name in plant:
            value = plant[name]
            options[name] = [float(v) for v in value] if isinstance(value, (list, tuple)) \
                else value
    return dict(
        path=planner['path'],
        strategy=controller.get('strategy', 'ff_ccc'),
        path_parameters={k: v for k, v in planner.items() if k not in _PLANNER_NON_PATH},
        presets_file=planner.get('presets_file') or None,
        control_rate=plant_rate,
        seed=int(plant.get('seed', 0)),
        robot_file=plant.get('robot_file') or controller.get('robot_file') or None,
        gains_file=controller.get('gains_file') or None,
        plant_options=options,
        settle_time=float(plant.get('settle_time', 0.5)),
        method=solver.get('method', 'closed_form'))


def run_batch_parameters(node_parameters, progress=None, full=False, command_delay=0,
                         cache=None):
    """run_batch on the graph's per-node parameters (see batch_arguments); with
    full=True returns (RunData, extras) as simulate does."""
    data, extras = simulate(progress=progress, full=full, command_delay=command_delay,
                            cache=cache, **batch_arguments(node_parameters))
    return (data, extras) if full else data


def simulate(path, strategy, *, path_parameters=None, control_rate=1000.0, seed=0,
             robot_file=None, gains_file=None, plant_options=None, settle_time=0.5,
             method='closed_form', progress=None, presets_file=None, full=True,
             command_delay=0, cache=None):
    """The batch loop. command_delay d >= 0: the command computed from state k is applied
    at step k + d (the plant holds the first command until then), the real-time mode's
    latency in whole periods (docs/assumptions.md P15) made deterministic; 0 is the
    lock-step graph. Returns (RunData, extras); extras (full=True) holds what the bag
    needs besides RunData: tool_rotation (K, 3, 3), tool_angular_velocity (K, 3), the
    controller's error_frenet / tracking_error_world / leg_tracking_error /
    compensation_world (K-1, 3), curvature_radius (K-1,), estimator, the plan, the robot
    model and the controller config, and the loop's wall time. cache: a
    core.run_cache.RunCache (a study worker's: the robot and gains files, the plan and
    its inverse solution loaded once per process), default plain loading."""
    load = cache or DIRECT
    period_ns = control_period_ns(control_rate)
    period = period_ns * 1e-9
    model = load.robot(robot_file)
    overrides = dict(path_parameters or {})
    planned = load.plan(path, overrides, presets_file)
    task = planned.samples
    joints = load.joints(robot_file, load.plan_key(path, overrides, presets_file), method,
                         lambda: OmprRobot(model).inverse_solution(task, method=method))
    config = load.controller_config(gains_file)
    controller = ContourController(model, joints, config, strategy, period)
    options = PlantOptions(control_period=period, seed=seed, **(plant_options or {}))
    plant = ServoPlant(model, options)
    state = plant.reset(joints.position[0])
    steps = run_steps(float(joints.time[-1] - joints.time[0]), settle_time, period)
    states, outputs, rho, wall = _loop(controller, plant, state, steps, full, command_delay,
                                       progress)
    run = {'path': path, 'strategy': strategy, 'mode': 'batch', 'seed': int(seed),
           'control_rate': float(control_rate), 'robot_file': model.source,
           'gains_file': config.source, 'wall_time_s': wall,
           'sim_time_s': steps * period}
    data, extras = _results(states, outputs, rho, steps, period, run, task, joints, full)
    if full:
        extras.update({'estimator': config.estimator, 'plan': planned, 'model': model,
                       'config': config, 'wall_time_s': wall, 'period_ns': period_ns})
    return data, extras


def _loop(controller, plant, state, steps, full, command_delay, progress):
    """The steps 0..steps of the batch loop: (states (steps + 1, recorded) of the plant's
    state images, outputs (steps, _OUTPUT_SIZE) of the controller's output images,
    curvature radii (steps,), wall time s)."""
    # One row copy per step each way: the state's flat array (plant STATE_IMAGE, the
    # recorded fields first) and the controller's output image (OUTPUT_IMAGE), split into
    # the recorded arrays after the loop.
    image = state_image(state)
    if image is None:
        state = state.copy()
        image = state_image(state)
    recorded = max(_STATE_STOP[name] for name in (_RECORDED_FULL if full else _RECORDED))
    head = image[:recorded]
    states = np.empty((steps + 1, recorded))
    outputs = np.empty((steps, _OUTPUT_SIZE))
    rho = np.empty(steps)
    packed = controller.fused      # the compiled Fig. 7 period (step_into), else step()
    command = PlantCommand(position_reference=None)
    if packed:              # the command's vectors: views of the controller's output image
        output = np.empty(_OUTPUT_SIZE)
        for name in _COMMAND_FIELDS:
            setattr(command, name, output[_OUTPUT_START[name]:_OUTPUT_STOP[name]])
    delay = int(command_delay)
    if delay < 0:
        raise ValueError('command_delay must be >= 0, got %r' % command_delay)
    queue = collections.deque() if delay else None
    delayed = PlantCommand(position_reference=None)
    started = _time.monotonic()
    next_report = 0.1
    for k in range(steps + 1):
        states[k] = head
        if k == steps:
            break
        if packed:
            rho[k] = controller.step_into(k, image, output)
            outputs[k] = output
        else:
            out = controller.step(k, state.position, state.velocity)
            row = outputs[k]
            for name, a, b in OUTPUT_IMAGE:
                row[a:b] = getattr(out, name)
            rho[k] = out.curvature_radius
            command.position_reference = out.position_reference
            command.compensation = out.compensation
            command.velocity_feedforward = out.velocity_feedforward
            command.torque_feedforward = out.torque_feedforward
        command.step_index = k
        if queue is None:
            plant.step(command, out=state)      # in place: no state allocated per step
        else:                                   # FIFO of d commands, the first one held
            queue.append([getattr(command, name).copy() for name in _COMMAND_FIELDS])
            for name, value in zip(_COMMAND_FIELDS,
                                   queue.popleft() if len(queue) > delay else queue[0]):
                setattr(delayed, name, value)
            delayed.step_index = k
            plant.step(delayed, out=state)
        if progress is not None and k >= next_report * steps:
            progress(k / steps)
            next_report += 0.1
    wall = _time.monotonic() - started
    return states, outputs, rho, wall


def _results(states, outputs, rho, steps, period, run, task, joints, full):
    """(RunData, extras) of the loop's arrays; extras (full) without what the caller adds
    (estimator, plan, model, config, wall time, period)."""
    k_all = np.arange(steps + 1)

    def state_column(name):
        return states[:, _STATE_START[name]:_STATE_STOP[name]].copy()

    def output_column(name):
        return outputs[:, _OUTPUT_START[name]:_OUTPUT_STOP[name]].copy()
    position, velocity, effort, tool_position, tool_velocity = (state_column(name)
                                                                for name in _RECORDED)
    commands = [output_column(name) for name in _COMMAND_FIELDS]
    error_world = output_column('error_world')
    if full:
        tool_rotation = state_column('tool_rotation').reshape(steps + 1, 3, 3)
        tool_angular_velocity = state_column('tool_angular_velocity')
        errors = [output_column(name) for name in ('error_frenet', 'tracking_error_world',
                                                   'leg_tracking_error', 'compensation_world')]
    t = k_all * period
    data = RunData(run=run, task=task, joints=joints, time=t, position=position,
                   velocity=velocity, effort=effort, tool_time=t.copy(),
                   tool_position=tool_position, tool_velocity=tool_velocity,
                   command_time=t[:-1].copy(), position_reference=commands[0],
                   compensation=commands[1], velocity_feedforward=commands[2],
                   torque_feedforward=commands[3], error_time=t[:-1].copy(),
                   error_world=error_world,
                   error_magnitude=np.linalg.norm(error_world, axis=1))
    extras = None
    if full:
        extras = {'tool_rotation': tool_rotation,
                  'tool_angular_velocity': tool_angular_velocity,
                  'error_frenet': errors[0], 'tracking_error_world': errors[1],
                  'leg_tracking_error': errors[2], 'compensation_world': errors[3],
                  'curvature_radius': rho}
    return data, extras
