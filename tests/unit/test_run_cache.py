"""core.run_cache: a study worker's per-process loading of the robot, gains, preset and
matrix files, the plans and their inverse solutions. Runs through the cache give the
uncached runs' arrays bit for bit, in any order and for cells that differ in the plant
only; an edited file is read again; the second cell of a Monte Carlo reloads nothing."""

import shutil

import numpy as np
import yaml

from ompr_contour_ctrl.core.controller_config import default_gains_file
from ompr_experiments.core.batch import run_batch
from ompr_experiments.core.run_cache import RunCache

PLANNER = {'duration': 1.0, 'time_scaling': 'smooth', 'ramp_time': 0.3,
           'arc.sweep': 0.5}
FIELDS = ('position', 'velocity', 'tool_position', 'error_world', 'compensation')


def run(cache, mass_scale, strategy='ff_ccc'):
    return run_batch('arc', strategy, seed=3, path_parameters=dict(PLANNER),
                     plant_options={'mass_scale': mass_scale, 'position_noise_std': 1e-8},
                     settle_time=0.1, cache=cache)


def test_cached_runs_equal_the_uncached_ones_bit_for_bit_in_any_order():
    plain = {m: run(None, m) for m in (0.8, 1.2)}
    cache = RunCache()
    for m in (0.8, 1.2, 0.8):
        cached = run(cache, m)
        for name in FIELDS:
            assert np.array_equal(getattr(cached, name), getattr(plain[m], name)), name
        assert cached.run == dict(plain[m].run, wall_time_s=cached.run['wall_time_s'])
    assert not np.array_equal(plain[0.8].position, plain[1.2].position)


def test_the_second_cell_of_a_plant_monte_carlo_loads_and_plans_nothing():
    cache = RunCache()
    run(cache, 0.9)
    misses = cache.misses
    assert misses >= 4             # robot, presets, plan, joints, gains
    run(cache, 1.1)
    assert cache.misses == misses and cache.hits >= 4
    run(cache, 1.1, strategy='pid')          # another strategy: same files and plan
    assert cache.misses == misses


def test_an_edited_file_is_read_again(tmp_path):
    gains = tmp_path / 'gains.yaml'
    shutil.copy(default_gains_file(), gains)
    cache = RunCache()
    first = cache.controller_config(str(gains))
    assert cache.controller_config(str(gains)) is first
    data = yaml.safe_load(gains.read_text())
    kp = data['strategies']['ccc']['cross_coupling_controller']['kp']
    data['strategies']['ccc']['cross_coupling_controller']['kp'] = kp + 0.25
    gains.write_text(yaml.safe_dump(data))
    again = cache.controller_config(str(gains))
    assert again is not first
    assert again.strategy('ccc').cross_coupling_controller.kp == kp + 0.25


def test_only_the_most_recent_plans_are_kept():
    cache = RunCache(plans_kept=2)
    plans = [cache.plan('line', {'duration': d}) for d in (0.2, 0.3, 0.4)]
    assert [round(float(p.samples.time[-1]), 6) for p in plans] == [0.2, 0.3, 0.4]
    assert cache.plan('line', {'duration': 0.4}) is plans[2]      # kept
    assert cache.plan('line', {'duration': 0.3}) is plans[1]
    again = cache.plan('line', {'duration': 0.2})                   # dropped: planned again
    assert again is not plans[0]
    assert np.array_equal(again.samples.position, plans[0].samples.position)
