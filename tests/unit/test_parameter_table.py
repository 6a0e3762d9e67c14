"""The parameter table machinery (ompr_kinematics.ros.parameter_table, pure): the ROS type of
a value as rclpy gives it, the rules of one parameter (type, range, choices, length), and
the check of a parameter file section naming file, node, key, value and rule."""

import array
import math

import pytest

from ompr_kinematics.ros.parameter_table import (Param, ParameterTable, ParameterValueError,
                                             check_parameter_values, parameter_problems,
                                             value_type)

TABLE = ParameterTable('demo_node', [
    Param('gain', 1.0, 'Position loop gain', unit='1/s', range=(0.0, 100.0)),
    Param('steps', 5, 'Inner steps', range=(1, 200)),
    Param('mode', 'lockstep', 'Time mode', choices=('lockstep', 'realtime')),
    Param('enabled', False, 'Switch'),
    Param('scale', [1.0] * 5, 'Per axis', length=5, range=(0.0, 10.0)),
    Param('topics', ['/a'], 'Topics'),
])


@pytest.mark.parametrize('value, kind', [
    (1.0, 'double'), (1, 'integer'), (True, 'bool'), ('x', 'string'),
    ([1.0, 2.0], 'double_array'), ([1, 2], 'integer_array'), (['a'], 'string_array'),
    ([True], 'bool_array'), ([], 'empty_array'), ([1, 2.0], None), (None, None), ({}, None),
    (array.array('d', [1.0]), 'double_array'), (array.array('q', [1]), 'integer_array'),
])
def test_value_type_follows_rclpy(value, kind):
    assert value_type(value) == kind


@pytest.mark.parametrize('name, value, expected', [
    ('gain', 'heavy', "'heavy' is a string; must be a double in [0, 100] (1/s)"),
    ('gain', 2, '2 is an integer; must be a double in [0, 100] (1/s) (write 2.0 for a double)'),
    ('gain', 100.5, '100.5 is out of range; must be a double in [0, 100] (1/s)'),
    ('gain', math.nan, 'nan is not finite'),
    ('steps', -3, '-3 is out of range; must be an integer in [1, 200]'),
    ('steps', 2.0, '2.0 is a double; must be an integer in [1, 200]'),
    ('steps', True, 'True is a bool; must be an integer'),
    ('mode', 'fast', "'fast' is not one of lockstep, realtime"),
    ('enabled', 1, '1 is an integer; must be a bool'),
    ('scale', [1.0, 1.0], '[1.0, 1.0] has 2 values; must be a list of 5 doubles in [0, 10]'),
    ('scale', [1, 1, 1, 1, 1], 'is an integer array; must be a list of 5 doubles'),
    ('scale', [1.0, 1.0, 1.0, 1.0, 11.0], 'is out of range'),
    ('topics', 'a', "'a' is a string; must be a list of strings"),
])
def test_a_bad_value_is_named_with_the_rule(name, value, expected):
    problem = TABLE[name].problem(value)
    assert problem is not None and expected in problem


@pytest.mark.parametrize('name, value', [
    ('gain', 0.0), ('gain', 100.0), ('steps', 1), ('steps', 200), ('mode', 'realtime'),
    ('enabled', True), ('scale', [0.0, 1.0, 2.0, 3.0, 10.0]), ('topics', []),
    ('topics', ['/x', '/y']), ('scale', array.array('d', [1.0] * 5)),
])
def test_a_good_value_passes(name, value):
    assert TABLE[name].problem(value) is None


def test_messages_name_file_section_key_value_and_rule():
    problems = parameter_problems(TABLE, {'gain': 'heavy', 'sead': 3, 'steps': 5},
                                  source='run.yaml')
    assert problems == [
        "run.yaml: demo_node.ros__parameters.gain: 'heavy' is a string; must be a double in "
        "[0, 100] (1/s)",
        'run.yaml: demo_node.ros__parameters.sead: unknown parameter of node demo_node (a '
        'typo? its parameters: enabled, gain, mode, scale, steps, topics)']
    shared = parameter_problems(TABLE, {'steps': 0}, source='f.yaml', sections={'steps': '/**'})
    assert shared == ['f.yaml: /**.ros__parameters.steps: 0 is out of range; must be an '
                      'integer in [1, 200]']
    # without a file: as a node reports its own overrides
    assert parameter_problems(TABLE, {'mode': 'x'}) == [
        "parameter mode of node demo_node: 'x' is not one of lockstep, realtime"]


def test_rclpy_own_parameters_are_known_and_typed():
    assert parameter_problems(TABLE, {'use_sim_time': True,
                                      'qos_overrides./x.publisher.depth': 3}) == []
    assert 'must be a bool' in parameter_problems(TABLE, {'use_sim_time': 'yes'})[0]
    assert parameter_problems(TABLE, {'sead': 1}, unknown=False) == []


def test_check_raises_with_every_problem_and_the_first_key():
    with pytest.raises(ParameterValueError) as caught:
        check_parameter_values(TABLE, {'steps': 0, 'gain': -1.0}, source='f.yaml')
    error = caught.value
    assert isinstance(error, ValueError) and len(error.problems) == 2
    assert error.parameter == 'gain' and 'out of range' in error.reason
    assert str(error).count('\n') == 1                      # one problem per line
    check_parameter_values(TABLE, TABLE.defaults())          # the defaults pass


def test_a_table_refuses_a_bad_default_or_a_name_twice():
    with pytest.raises(ValueError, match='its default'):
        Param('x', 300, 'x', range=(1, 200))
    with pytest.raises(TypeError):
        Param('x', None, 'x')
    with pytest.raises(ValueError, match='twice'):
        ParameterTable('n', [Param('a', 1, 'a'), Param('a', 2, 'b')])


def test_rule_and_description_carry_the_unit_and_range():
    assert TABLE['gain'].rule() == 'a double in [0, 100] (1/s)'
    assert TABLE['gain'].full_description() == 'Position loop gain; a double in [0, 100] (1/s)'
    assert TABLE['scale'].rule() == 'a list of 5 doubles in [0, 10]'
    assert TABLE['mode'].rule() == 'a string, one of lockstep, realtime'
    assert TABLE.names == ('gain', 'steps', 'mode', 'enabled', 'scale', 'topics')
    assert TABLE.extended([Param('z', 0, 'z')]).names[-1] == 'z'
