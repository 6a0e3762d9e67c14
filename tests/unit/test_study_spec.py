"""Study specs (ompr_experiments.study): a bad spec is refused before anything runs, naming
the file, the key and the reason; the axes expand into the cells they describe; cell keys
change with what decides a result and only with that."""

import math

import numpy as np
import pytest
import yaml

from ompr_experiments.study.cells import check_cells, expand
from ompr_experiments.study.spec import SpecError, load_spec, studies_dir


def write(tmp_path, data, name='spec.yaml'):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return str(path)


BASE = {'study': 's', 'fixed': {'path': 'arc', 'duration': 1.0}}


def spec_with(**changes):
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in BASE.items()}
    data.update(changes)
    return data


@pytest.mark.parametrize('changes, key, reason', [
    ({'sweep': []}, 'sweep', 'unknown key'),
    ({'mode': 'fast'}, 'mode', 'must be batch or graph'),
    ({'axes': [{'grid': {'servo_plant.mass_scal': [1.0]}}]},
     'axes[0].grid.servo_plant.mass_scal', 'unknown parameter of node servo_plant'),
    ({'axes': [{'grid': {'plant.mass_scale': [1.0]}}]}, 'axes[0].grid.plant.mass_scale',
     'not an address'),
    ({'axes': [{'grid': {'servo_plant.seed': [1, 2]}}]}, 'axes[0].grid.servo_plant.seed',
     'use the run option seed'),
    ({'axes': [{'zip': {'strategy': ['pid', 'ccc'], 'seed': [1]}}]}, 'axes[0].zip',
     'one length each'),
    ({'axes': [{'random': {'count': 3, 'draws': {'servo_plant.mass_scale':
                                                  {'gauss': [1, 0.1]}}}}]},
     'axes[0].random.draws.servo_plant.mass_scale', 'one of {uniform'),
    ({'axes': [{'random': {'count': 3, 'draws': {'servo_plant.mass_scale':
                                                  {'log_uniform': [0.0, 2.0]}}}}]},
     'axes[0].random.draws.servo_plant.mass_scale.log_uniform', 'low > 0'),
    ({'axes': [{'grid': {'strategy': []}}]}, 'axes[0].grid.strategy', 'non-empty list'),
    ({'axes': [{'grid': {'seed': [1]}}, {'seeds': [1, 2]}]}, 'axes[1].seeds',
     'already swept'),
    ({'axes': [{'grid': {'duration': ['long']}}]}, 'axes[0].grid.duration',
     'finite number'),
    ({'metrics': ['max_error']}, 'metrics[0]', "unknown 'max_error'"),
    ({'analysis': ['bode']}, 'analysis[0]', "unknown 'bode'"),
    ({'mode': 'graph', 'fixed': {'path': 'arc', 'command_delay': 2}}, 'fixed.command_delay',
     'batch mode only'),
    ({'base': 'missing_params.yaml'}, 'base', 'parameter file does not exist'),
])
def test_a_bad_spec_is_refused_naming_file_key_and_reason(tmp_path, changes, key, reason):
    path = write(tmp_path, spec_with(**changes))
    with pytest.raises(SpecError) as info:
        load_spec(path)
    assert info.value.source == path
    assert info.value.key == key
    assert reason in info.value.reason
    assert str(info.value).startswith('%s: %s: ' % (path, key))


@pytest.mark.parametrize('changes, key, reason', [
    # a planner parameter that the cell's path type does not have (the planner's check)
    ({'fixed': {'path': 'arc', 'trajectory_planner.arc.sweeep': 1.0}}, 'cell 0',
     'arc.sweeep: 1.0: not a parameter of path type arc'),
    # a key the gains file does not have (the controller config's own check)
    ({'fixed': {'path': 'arc'},
      'axes': [{'grid': {'gains.strategies.ff_ccc.cross_coupling_controller.kpp': [1.0]}}]},
     'cell 0', 'strategies.ff_ccc.cross_coupling_controller.kpp: unknown key'),
    # a plant option the batch loop refuses
    ({'fixed': {'path': 'arc'}, 'axes': [{'grid': {'servo_plant.mass_scale': [1.0, -1.0]}}]},
     'cell 1', 'servo_plant.mass_scale: -1.0 is out of range'),
    ({'fixed': {'path': 'arc', 'strategy': 'lqr'}}, 'cell 0', 'unknown strategy'),
    ({'fixed': {'duration': 1.0}}, 'fixed.path', 'every cell needs a path'),
    ({'fixed': {'path': 'line', 'trajectory_planner.arc.sweep': 1.0}},
     'fixed.trajectory_planner.arc.sweep', 'no cell runs that type'),
])
def test_cells_refused_by_the_batch_checks_are_named_before_anything_runs(
        tmp_path, changes, key, reason):
    path = write(tmp_path, spec_with(**changes))
    spec = load_spec(path)
    with pytest.raises(SpecError) as info:
        check_cells(spec, expand(spec))
    assert info.value.source == path
    assert info.value.key.startswith(key)
    assert reason in info.value.reason
    assert '/tmp/ompr_study_check_' not in str(info.value)     # no scratch file names


def test_grid_zip_cases_and_seeds_expand_as_a_product_in_order(tmp_path):
    spec = load_spec(write(tmp_path, spec_with(axes=[
        {'grid': {'strategy': ['pid', 'ff_ccc'], 'path': ['line', 'arc']}},
        {'zip': {'servo_plant.mass_scale': [0.8, 1.2], 'servo_plant.friction_scale': [0.9, 1.1]}},
        {'cases': {'nominal': {}, 'late': {'command_delay': 2}}, 'name': 'latency'},
        {'seeds': {'count': 2, 'start': 5}}])))
    cells = expand(spec)
    assert len(cells) == 4 * 2 * 2 * 2
    first, last = cells[0].parameters, cells[-1].parameters
    assert (first['strategy'], first['path'], first['servo_plant.mass_scale'],
            first['seed']) == ('pid', 'line', 0.8, 5)
    assert (last['strategy'], last['path'], last['servo_plant.friction_scale'],
            last['command_delay'], last['seed']) == ('ff_ccc', 'arc', 1.1, 2, 6)
    assert cells[2].values['latency'] == 'late' and 'command_delay' not in cells[0].parameters
    assert cells[0].parameters['duration'] == 1.0            # fixed values in every cell
    assert len({c.key for c in cells}) == len(cells)
    assert spec.swept() == ['strategy', 'path', 'servo_plant.mass_scale',
                            'servo_plant.friction_scale', 'latency', 'command_delay', 'seed']


def test_random_draws_follow_their_distributions_and_seed(tmp_path):
    draws = {'servo_plant.mass_scale': {'uniform': [0.8, 1.2]},
             'servo_plant.friction_scale': {'normal': [1.0, 0.05]},
             'gains.strategies.ff_ccc.cross_coupling_controller.ki': {'log_uniform': [1.0, 100.0]},
             'strategy': {'choice': ['pid', 'ccc']}}
    spec = load_spec(write(tmp_path, spec_with(axes=[{'random': {'count': 2000, 'seed': 4,
                                                                 'draws': draws}}])))
    cells = expand(spec)
    mass = np.array([c.parameters['servo_plant.mass_scale'] for c in cells])
    friction = np.array([c.parameters['servo_plant.friction_scale'] for c in cells])
    ki = np.array([c.parameters['gains.strategies.ff_ccc.cross_coupling_controller.ki']
                   for c in cells])
    strategies = [c.parameters['strategy'] for c in cells]
    assert mass.min() >= 0.8 and mass.max() <= 1.2 and abs(mass.mean() - 1.0) < 0.01
    assert abs(friction.mean() - 1.0) < 0.005 and abs(friction.std() - 0.05) < 0.005
    # log-uniform on [1, 100]: log10 uniform on [0, 2], median 10
    assert ki.min() >= 1.0 and ki.max() <= 100.0 and abs(np.median(ki) - 10.0) < 1.5
    assert set(strategies) == {'pid', 'ccc'} and 900 < strategies.count('pid') < 1100
    again = expand(load_spec(write(tmp_path, spec_with(axes=[{'random': {
        'count': 2000, 'seed': 4, 'draws': draws}}]), 'again.yaml')))
    assert [c.key for c in again] == [c.key for c in cells]
    other = expand(load_spec(write(tmp_path, spec_with(axes=[{'random': {
        'count': 2000, 'seed': 5, 'draws': draws}}]), 'other.yaml')))
    assert other[0].parameters['servo_plant.mass_scale'] != mass[0]


def test_a_cell_key_follows_its_parameters_not_the_spec_around_it(tmp_path):
    one = expand(load_spec(write(tmp_path, spec_with(
        study='a', description='x', axes=[{'grid': {'seed': [1, 2]}}]), 'a.yaml')))
    two = expand(load_spec(write(tmp_path, spec_with(
        study='a', description='y', axes=[{'grid': {'seed': [2, 3]}}]), 'b.yaml')))
    assert one[1].key == two[0].key                       # seed 2 in both: the same cell
    assert one[0].key != two[1].key
    graph = expand(load_spec(write(tmp_path, spec_with(
        mode='graph', axes=[{'grid': {'seed': [1, 2]}}]), 'c.yaml')))
    assert graph[0].key != one[0].key                     # the mode is part of the key


def test_shipped_specs_load_and_their_cells_pass_the_checks():
    names = sorted(p.stem for p in studies_dir().glob('*.yaml'))
    assert 'quick_example' in names
    for name in names:
        spec = load_spec(name)
        cells = expand(spec)
        assert cells, name
        if len(cells) <= 200:
            check_cells(spec, cells)
        assert all(math.isfinite(v) for c in cells for v in c.parameters.values()
                   if isinstance(v, float))


def test_a_profile_is_a_layer_under_the_base_file(tmp_path):
    """`profile:` (a plant profile, as run_experiment.sh --profile): its node sections
    under the base file's values; an unknown one is refused naming the key."""
    base = tmp_path / 'base.yaml'
    base.write_text(yaml.safe_dump({'servo_plant': {'ros__parameters': {'mass_scale': 1.3}}}))
    spec = load_spec(write(tmp_path, spec_with(profile='prototype', base='base.yaml')))
    assert spec.base['servo_plant']['mass_scale'] == 1.3                  # the base wins
    assert spec.base['servo_plant']['command_latency'] == 1               # the profile's
    assert load_spec(write(tmp_path, spec_with(profile='ideal'))).base == {'servo_plant': {}}
    with pytest.raises(SpecError, match="profile: --profile: unknown profile 'nope'"):
        load_spec(write(tmp_path, spec_with(profile='nope')))
