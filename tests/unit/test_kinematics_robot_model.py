"""The robot description loader: defaults, servo merge, strict validation."""

import dataclasses
import copy
import math
import pathlib

import numpy as np
import pytest
import yaml

from ompr_kinematics.core import robot_model
from ompr_kinematics.core.robot_model import (AXIS_NAMES, HeadServoParams, LegServoParams,
                                              RobotConfigError, default_robot_file, load_robot,
                                              robot_from_dict)
from ompr_kinematics.core.samples import AXIS_NAMES as SAMPLES_AXIS_NAMES

SOURCE_CONFIG = (pathlib.Path(__file__).resolve().parents[2] / 'ompr_ws' / 'src' /
                 'ompr_kinematics' / 'config' / 'ompr_robot.yaml')


@pytest.fixture(scope='module')
def raw():
    return yaml.safe_load(SOURCE_CONFIG.read_text())


def write(tmp_path, data, name='robot.yaml'):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def test_axis_names_reexported():
    assert AXIS_NAMES is SAMPLES_AXIS_NAMES
    assert AXIS_NAMES == ('ups1', 'ups2', 'ups3', 'head_psi', 'head_phi')


def test_default_file_loads_and_matches_the_source_copy(raw):
    robot = load_robot()
    assert pathlib.Path(robot.source).name == 'ompr_robot.yaml'
    assert default_robot_file().is_file()
    assert robot.to_dict() == raw
    assert robot.name == raw['name']
    np.testing.assert_array_equal(robot.parallel.fixed_hinges, raw['parallel']['fixed_hinges'])
    assert robot.serial.d2 == raw['serial']['d2']
    np.testing.assert_array_equal(robot.serial.q2, [0.0, 0.0, raw['serial']['tool_length']])


def test_frames_rotation_is_rx_of_the_tilt():
    robot = load_robot()
    tilt = robot.frames.fixed_platform_tilt
    R = robot.frames.R_O_O1
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
    np.testing.assert_allclose(R[:, 2], [0.0, -math.sin(tilt), math.cos(tilt)], atol=1e-15)


def test_arrays_are_read_only_and_model_frozen():
    robot = load_robot()
    with pytest.raises(ValueError):
        robot.parallel.fixed_hinges[0, 0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        robot.name = 'other'


def test_servo_params_one_per_axis_with_every_yaml_key(raw):
    robot = load_robot()
    assert [p.axis for p in robot.servo] == list(AXIS_NAMES)
    for params in robot.servo[:3]:
        assert isinstance(params, LegServoParams)
        keys = set(params.as_dict()) - {'axis'}
        assert keys == set(raw['servo']['legs']['defaults'])
    for params in robot.servo[3:]:
        assert isinstance(params, HeadServoParams)
        assert set(params.as_dict()) - {'axis'} == set(raw['servo']['heads']['defaults'])
    assert robot.servo_by_name('ups2').K_p == raw['servo']['legs']['defaults']['K_p']


def test_per_axis_overrides_merge(raw, tmp_path):
    data = copy.deepcopy(raw)
    data['servo']['legs']['per_axis']['ups2'] = {'K_p': 55.0, 'R': 1.2}
    data['servo']['heads']['per_axis']['head_phi'] = {'gear_ratio': 80.0}
    robot = load_robot(write(tmp_path, data))
    assert robot.servo_by_name('ups2').K_p == 55.0
    assert robot.servo_by_name('ups2').R == 1.2
    assert robot.servo_by_name('ups3').K_p == raw['servo']['legs']['defaults']['K_p']
    assert robot.servo_by_name('ups1').K_p == raw['servo']['legs']['per_axis']['ups1']['K_p']
    assert robot.servo_by_name('head_phi').gear_ratio == 80.0
    assert robot.servo_by_name('head_psi').gear_ratio == \
        raw['servo']['heads']['defaults']['gear_ratio']


def _mutations():
    def set_(path, value):
        def apply(d):
            node = d
            for key in path[:-1]:
                node = node[key]
            node[path[-1]] = value
        return apply

    def delete(path):
        def apply(d):
            node = d
            for key in path[:-1]:
                node = node[key]
            del node[path[-1]]
        return apply

    return [
        # (mutation, key path in the message, words of the reason)
        (set_(['servo', 'legs', 'per_axis', 'ups2', 'K_p'], -3.0),
         'servo.legs.per_axis.ups2.K_p', 'positive'),
        (set_(['servo', 'legs', 'per_axis', 'ups2', 'K_pp'], 3.0),
         'servo.legs.per_axis.ups2.K_pp', 'unknown key'),
        (set_(['servo', 'legs', 'per_axis', 'ups4'], {}), 'servo.legs.per_axis.ups4',
         'unknown key'),
        (delete(['servo', 'heads', 'defaults', 'gear_ratio']),
         'servo.heads.defaults.gear_ratio', 'missing key'),
        (set_(['servo', 'legs', 'defaults', 'efficiency'], 1.5),
         'servo.legs.defaults.efficiency', 'exceed 1'),
        (set_(['servo', 'legs', 'defaults', 'T_w'], float('nan')),
         'servo.legs.defaults.T_w', 'finite'),
        (set_(['parallel', 'd1'], 0.0), 'parallel.d1', 'positive'),
        (set_(['parallel', 'fixed_hinges'], [[0, 0.3, 0], [0, 0, 0]]), 'parallel.fixed_hinges',
         'shape'),
        (set_(['parallel', 'platform_hinges', 1, 2], 'x'), 'parallel.platform_hinges[1,2]',
         'number'),
        (set_(['serial', 'd2'], float('inf')), 'serial.d2', 'finite'),
        (delete(['serial', 'tool_length']), 'serial.tool_length', 'missing key'),
        (set_(['limits', 'leg_length', 1], [1.0, 0.8]), 'limits.leg_length[1]', 'min < max'),
        (set_(['limits', 'head_psi'], [0.0, 7.0]), 'limits.head_psi', '2 pi'),
        (set_(['limits', 'max_jacobian_condition'], 0.5), 'limits.max_jacobian_condition',
         'exceed 1'),
        (set_(['inertia', 'moving_body', 'mass'], 0.0), 'inertia.moving_body.mass', 'positive'),
        (set_(['inertia', 'moving_body', 'inertia'], [[1, 0.5, 0], [0, 1, 0], [0, 0, 1]]),
         'inertia.moving_body.inertia', 'symmetric'),
        (set_(['inertia', 'leg_rod', 'inertia_axial'], -1e-3), 'inertia.leg_rod.inertia_axial',
         'positive'),
        (set_(['inertia', 'gravity'], [0, 0]), 'inertia.gravity', 'shape'),
        (set_(['frames', 'colour'], 'red'), 'frames.colour', 'unknown key'),
        (set_(['format_version'], 2), 'format_version', 'unsupported'),
        (delete(['inertia']), 'inertia', 'missing key'),
    ]


@pytest.mark.parametrize('mutate,key,reason', _mutations())
def test_invalid_files_name_file_key_and_reason(raw, tmp_path, mutate, key, reason):
    data = copy.deepcopy(raw)
    mutate(data)
    path = write(tmp_path, data, 'bad_robot.yaml')
    with pytest.raises(RobotConfigError) as info:
        load_robot(path)
    text = str(info.value)
    assert str(path) in text
    assert key in text
    assert reason in text
    assert info.value.key == key


def test_unreadable_and_non_yaml_files(tmp_path):
    with pytest.raises(RobotConfigError, match='cannot read'):
        load_robot(tmp_path / 'missing.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('a: [1, 2\n')
    with pytest.raises(RobotConfigError, match='not valid YAML'):
        load_robot(bad)
    listing = tmp_path / 'list.yaml'
    listing.write_text('- 1\n- 2\n')
    with pytest.raises(RobotConfigError, match='expected a mapping'):
        load_robot(listing)


def test_robot_from_dict_and_describe(raw):
    robot = robot_from_dict(copy.deepcopy(raw), source='<test>')
    assert robot.source == '<test>'
    assert 'ompr_default' in robot_model.describe(robot)
