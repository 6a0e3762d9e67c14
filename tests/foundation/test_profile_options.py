"""Plant profiles (ompr_sim_plant config/profiles): found by name or file, merged under the
run's values and the user's parameter file, checked like a parameter file."""

import pytest
import yaml

from ompr_experiments.cli.prepare_run import RunConfigError, load_profile, prepare, run_options
from ompr_sim_plant.core.plant import PlantOptions
from ompr_sim_plant.core.profiles import ProfileError, available_profiles, profile_file


def _options(tmp_path, **kwargs):
    return run_options('arc', 'ff_ccc', str(tmp_path / 'out'), **kwargs)


def test_shipped_profiles():
    assert {'ideal', 'prototype'} <= set(available_profiles())
    ideal, _ = load_profile('ideal')
    assert ideal == {'servo_plant': {}}                    # today's plant: every default
    prototype, path = load_profile('prototype')
    plant = prototype['servo_plant']
    assert path.endswith('profiles/prototype.yaml')
    # every value is a PlantOptions field of the right size and sign
    options = PlantOptions(**plant).validated()
    assert all(k > 0 for k in options.transmission_stiffness)
    assert options.command_latency == 1
    assert options.encoder_resolution[0] == pytest.approx(0.010 / 2 ** 20, rel=1e-12)
    with pytest.raises(ProfileError, match="unknown profile 'nope' .*prototype"):
        profile_file('nope')


def test_profile_is_a_layer_under_the_run_and_the_user_file(tmp_path):
    plant = prepare(_options(tmp_path, profile='prototype'))['run']['servo_plant']
    assert plant['mass_scale'] == 1.1 and plant['command_latency'] == 1
    assert plant['mode'] == 'lockstep' and plant['seed'] == 0      # the run's own values
    user = tmp_path / 'user.yaml'
    user.write_text(yaml.safe_dump({'servo_plant': {'ros__parameters': {'mass_scale': 1.3}}}))
    from ompr_experiments.cli.batch import batch_parameters
    merged = batch_parameters('arc', 'ff_ccc', str(tmp_path / 'b'), params=str(user),
                              profile='prototype')
    assert merged['servo_plant']['mass_scale'] == 1.3              # the user's file wins
    assert merged['servo_plant']['command_latency'] == 1            # the profile's stays
    plain = prepare(_options(tmp_path))['run']
    assert 'transmission_stiffness' not in plain['servo_plant']


def test_a_bad_profile_is_named_before_anything_runs(tmp_path):
    with pytest.raises(RunConfigError, match="--profile: unknown profile 'protoype'"):
        prepare(_options(tmp_path, profile='protoype'))
    bad = tmp_path / 'mine.yaml'
    bad.write_text(yaml.safe_dump({'servo_plant': {'ros__parameters': {'stifness': 1.0}}}))
    with pytest.raises(RunConfigError, match='mine.yaml: servo_plant.ros__parameters.stifness: '
                                             'unknown parameter of node servo_plant'):
        prepare(_options(tmp_path, profile=str(bad)))
    bad.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'seed': 1}}}))
    with pytest.raises(RunConfigError, match='a profile sets node sections only'):
        prepare(_options(tmp_path, profile=str(bad)))
    with pytest.raises(RunConfigError, match='does not exist'):
        prepare(_options(tmp_path, profile=str(tmp_path / 'missing.yaml')))
