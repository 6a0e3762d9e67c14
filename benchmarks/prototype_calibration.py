"""Calibrate the prototype plant profile's two free numbers against the paper's figures.

    python benchmarks/prototype_calibration.py [--json docs/data/prototype_calibration.json]
        [--verify] [--profile prototype]

The prototype profile (ompr_sim_plant/config/profiles/prototype.yaml, docs/assumptions.md
P20) fixes every imperfection a priori (encoder counts, mass and friction mismatch,
command latency) except two: the stiffness of the legs' transmission after the motor
encoder (ball screw, nut, bearings, joints: N/m) and of the heads' (harmonic drive and
head: N*m/rad). The elastic deflection does not act back on the drives (quasi-static,
P17), so each of the 9 paper runs (batch mode, smooth start, A10) is simulated once with a
rigid transmission and the tool is recomputed for every pair of stiffnesses of the grid:
the forward kinematics of q - (effort - F_cal) / k (exact up to the encoder's ~10 nm
counts, which the recorded positions carry). The objective is the worst
|log(ours / paper)| of the maximum in-plane contour error of pid and ff_ccc on line, arc
and spiral (the target: all six within 30 %); ccc is reported beside. `--verify` runs the
chosen pair with the elastic plant itself and compares.
"""

import argparse
import dataclasses
import itertools
import json
import math
import os
import sys
import time

import numpy as np

# physical ranges of the two free numbers (docs/assumptions.md P20)
LEG_STIFFNESS = np.array([20e6, 30e6, 35e6, 37.5e6, 40e6, 45e6, 60e6])
HEAD_STIFFNESS = np.array([6.7e4, 8.0e4, 1.0e5, 1.2e5])
PATHS = ('line', 'arc', 'spiral')
STRATEGIES = ('pid', 'ccc', 'ff_ccc')
FITTED = ('pid', 'ff_ccc')


def _profile(name):
    from ompr_experiments.cli.prepare_run import load_parameter_file
    from ompr_sim_plant.core.profiles import profile_file
    path = profile_file(name)
    return path, load_parameter_file(str(path)).get('servo_plant', {})


def simulate_rigid(plant_parameters, paper_config):
    """{(path, strategy): RunData} of the paper runs with the profile's plant, rigid."""
    from ompr_experiments.core.batch import run_batch_parameters
    plant = dict(plant_parameters)
    plant.pop('transmission_stiffness', None)
    runs = {}
    for path in PATHS:
        planner = dict(paper_config['paths'][path].get('planner', {}))
        for strategy in STRATEGIES:
            started = time.monotonic()
            runs[(path, strategy)] = run_batch_parameters({
                'trajectory_planner': dict(planner, path=path), 'servo_plant': plant,
                'contour_controller': {'strategy': strategy}})
            print('  simulated %-6s %-6s %.1f s' % (path, strategy, time.monotonic() - started),
                  flush=True)
    return runs


def calibration_effort(plant_parameters):
    from ompr_kinematics.core.robot_model import load_robot
    from ompr_sim_plant.core.plant import PlantOptions, ServoPlant
    options = PlantOptions(transmission_stiffness=[1.0] * 5,
                           mass_scale=plant_parameters.get('mass_scale', 1.0))
    return ServoPlant(load_robot(), options, fast=False).calibration_effort


def elastic_error_mm(data, machine, compliance, calibration):
    """Max in-plane contour error (mm) of a rigid run's tool recomputed for an elastic
    transmission of the given compliance (5,)."""
    from ompr_experiments.core.metrics import contour_errors
    load = data.position - (data.effort - calibration) * compliance
    tool = machine.forward(load).position
    in_plane, _, _ = contour_errors(dataclasses.replace(data, tool_position=tool))
    return float(np.nanmax(in_plane) * 1e3)


def _compliance(k_leg, k_head):
    return np.array([1 / k_leg] * 3 + [1 / k_head] * 2)


def sweep(runs, paper, calibration, machine):
    """The grid's worst ratio over the fitted runs (pid, ff_ccc)."""
    rows = []
    for k_leg, k_head in itertools.product(LEG_STIFFNESS, HEAD_STIFFNESS):
        compliance = _compliance(k_leg, k_head)
        errors = {'%s/%s' % key: elastic_error_mm(data, machine, compliance, calibration)
                  for key, data in runs.items() if key[1] in FITTED}
        worst = max(abs(math.log(errors['%s/%s' % (p, s)] / paper[p][s]))
                    for p in PATHS for s in FITTED)
        rows.append({'leg_stiffness': float(k_leg), 'head_stiffness': float(k_head),
                     'worst_ratio': math.exp(worst), 'max_contour_error_mm': errors})
        print('  k_leg %5.1f N/um  k_head %.2e N*m/rad  worst x%.3f' % (
            k_leg * 1e-6, k_head, math.exp(worst)), flush=True)
    return rows


def verify(best, plant_parameters, paper_config):
    """The chosen pair with the elastic plant itself: {run: max contour error mm}."""
    from ompr_experiments.core.batch import run_batch_parameters
    from ompr_experiments.core.metrics import run_metrics
    plant = dict(plant_parameters, transmission_stiffness=[best['leg_stiffness']] * 3 +
                 [best['head_stiffness']] * 2)
    out = {}
    for path in PATHS:
        planner = dict(paper_config['paths'][path].get('planner', {}))
        for strategy in STRATEGIES:
            data = run_batch_parameters({'trajectory_planner': dict(planner, path=path),
                                         'servo_plant': plant,
                                         'contour_controller': {'strategy': strategy}})
            out['%s/%s' % (path, strategy)] = run_metrics(data)['max_contour_error_mm']
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--profile', default='prototype')
    parser.add_argument('--json', help='write the sweep and the choice here')
    parser.add_argument('--verify', action='store_true',
                        help='run the chosen stiffnesses with the elastic plant too')
    args = parser.parse_args(argv)
    from ompr_experiments.core.paper_results import load_paper_config
    from ompr_experiments.paper import default_config_file
    config = load_paper_config(default_config_file())
    paper = config['paper']['max_contour_error_mm']
    path, plant = _profile(args.profile)
    print('profile %s (%s); fixed: %s' % (args.profile, path, {
        k: v for k, v in plant.items() if k != 'transmission_stiffness'}))
    started = time.monotonic()
    runs = simulate_rigid(plant, config)
    calibration = calibration_effort(plant)
    from ompr_kinematics.core.robot import OmprRobot
    from ompr_kinematics.core.robot_model import load_robot
    machine = OmprRobot(load_robot())
    rows = sweep(runs, paper, calibration, machine)
    best = min(rows, key=lambda r: r['worst_ratio'])
    compliance = _compliance(best['leg_stiffness'], best['head_stiffness'])
    for key, data in runs.items():           # ccc (reported, not fitted) at the choice
        best['max_contour_error_mm'].setdefault(
            '%s/%s' % key, elastic_error_mm(data, machine, compliance, calibration))
    print('\nbest: legs %.1f N/um, heads %.3g N*m/rad, worst ratio to the paper x%.3f'
          % (best['leg_stiffness'] * 1e-6, best['head_stiffness'], best['worst_ratio']))
    print('| path | strategy | ours mm | paper mm | ours / paper |')
    print('|---|---|---|---|---|')
    for p in PATHS:
        for s in STRATEGIES:
            ours = best['max_contour_error_mm']['%s/%s' % (p, s)]
            print('| %s | %s | %.4f | %.3f | %.2f |' % (p, s, ours, paper[p][s],
                                                        ours / paper[p][s]))
    document = {'profile': args.profile, 'fixed': {k: v for k, v in plant.items()
                                                   if k != 'transmission_stiffness'},
                'free_numbers': ['leg_stiffness (N/m)', 'head_stiffness (N*m/rad)'],
                'objective': 'worst |log(ours/paper)| of max contour error, pid and ff_ccc, '
                             'line/arc/spiral',
                'calibration_effort': calibration.tolist(), 'grid': rows, 'best': best}
    if args.verify:
        checked = verify(best, plant, config)
        document['verified_with_elastic_plant'] = checked
        worst = max(abs(checked[k] / best['max_contour_error_mm'][k] - 1) for k in checked)
        print('verified with the elastic plant: worst relative difference %.2e' % worst)
    document['wall_time_s'] = round(time.monotonic() - started, 1)
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        with open(args.json, 'w', encoding='utf-8') as stream:
            json.dump(document, stream, indent=1)
    print('profile values: transmission_stiffness: [%g, %g, %g, %g, %g]' % (
        (best['leg_stiffness'],) * 3 + (best['head_stiffness'],) * 2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
