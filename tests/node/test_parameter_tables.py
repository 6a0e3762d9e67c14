"""Every node's parameter table, checked against rclpy itself: a value of the wrong type
or out of range is refused by the table's check (naming file, node, key, value and rule)
and by rclpy declaring the same parameter with the table's descriptor; the defaults pass
both; an unknown key is named. The planner's table follows the path type; the check of a
whole parameter file (node_parameters) merges '/**' into each node's section."""

import pytest
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from ompr_kinematics.ros.parameter_table import ParameterValueError, parameter_problems


def _tables():
    from ompr_contour_ctrl.core.trajectories import PATH_TYPES
    from ompr_contour_ctrl.nodes import stability_report
    from ompr_experiments.node_parameters import node_tables
    tables = node_tables(PATH_TYPES['arc'])
    tables['stability_report'] = stability_report.PARAMETERS
    return tables


TABLES = _tables()
NODES = sorted(TABLES)
_WRONG = {'double': 'heavy', 'integer': 1.5, 'string': 3, 'bool': 1,
          'double_array': ['a'], 'string_array': [1, 2]}


def _wrong_type(param):
    return _WRONG[param.type]


def _out_of_range(param):
    """A value above the range (scalars only: rclpy checks no array element ranges)."""
    if param.range is None or param.type not in ('double', 'integer'):
        return None
    high = param.range[1]
    return high + 1 if param.type == 'integer' else high + max(1.0, abs(high))


def _rclpy_accepts(context, param, value):
    """Whether rclpy declares `param` (its table descriptor) with the override `value`."""
    node = Node('probe', context=context, parameter_overrides=[Parameter(param.name,
                                                                         value=value)])
    try:
        node.declare_parameter(param.name, param.default, param.descriptor())
        return True
    except (InvalidParameterTypeException, InvalidParameterValueException):
        return False
    finally:
        node.destroy_node()


@pytest.mark.parametrize('node', NODES)
def test_wrong_types_and_ranges_are_refused_by_the_table_and_by_rclpy(ros_context, node):
    table = TABLES[node]
    for param in table:
        bad = {'type': _wrong_type(param), 'range': _out_of_range(param)}
        for rule, value in bad.items():
            if value is None:
                continue
            problems = parameter_problems(table, {param.name: value}, source='bad.yaml')
            assert len(problems) == 1, (param.name, value)
            assert problems[0].startswith('bad.yaml: %s.ros__parameters.%s: %r'
                                          % (node, param.name, value)), problems
            assert param.rule() in problems[0]
            assert not _rclpy_accepts(ros_context, param, value), (node, param.name, rule)
        assert parameter_problems(table, {param.name: param.default}) == []
        assert _rclpy_accepts(ros_context, param, param.default), (node, param.name)


@pytest.mark.parametrize('node', NODES)
def test_unknown_keys_are_named(node):
    problems = parameter_problems(TABLES[node], {'sead': 3}, source='f.yaml')
    assert problems == ['f.yaml: %s.ros__parameters.sead: unknown parameter of node %s (a '
                        'typo? its parameters: %s)' % (node, node,
                                                       ', '.join(sorted(TABLES[node].names)))]


def test_every_parameter_has_a_description_and_numbers_a_range():
    for node, table in TABLES.items():
        for param in table:
            assert param.description, (node, param.name)
            if param.type in ('double', 'integer') and node != 'trajectory_planner':
                assert param.range is not None, (node, param.name)


def test_the_planner_table_follows_the_path_type():
    from ompr_contour_ctrl.core.trajectories import PATH_TYPES
    from ompr_contour_ctrl.nodes.trajectory_planner import parameter_names, parameter_table
    arc, raster = parameter_table(PATH_TYPES['arc']), parameter_table(PATH_TYPES['raster'])
    assert 'arc.sweep' in arc and 'arc.sweep' not in raster and 'pitch' in raster
    assert parameter_names(PATH_TYPES['arc']) == arc.names
    assert arc['arc.radius'].unit == 'm' and arc['duration'].unit == 's'
    assert parameter_problems(arc, {'arc.radius': 50.0})[0].endswith(
        'must be a double in [1e-05, 10] (m)')
    preset = parameter_table(PATH_TYPES['arc'], {'duration': 7})
    assert preset['duration'].default == 7.0 and preset['duration'].type == 'double'


def test_a_parameter_file_is_checked_per_node_with_its_shared_section():
    from ompr_contour_ctrl.core.trajectories import PATH_TYPES
    from ompr_experiments.node_parameters import check_parameter_file
    user = {'servo_plant': {'mass_scale': 'heavy', 'inner_steps': -3},
            'contour_controller': {'strategy': 'ff_ccc'},
            '**': {'use_sim_time': True}}
    with pytest.raises(ParameterValueError) as caught:
        check_parameter_file(user, 'run.yaml', PATH_TYPES['arc'])
    assert caught.value.problems == [
        'run.yaml: servo_plant.ros__parameters.inner_steps: -3 is out of range; must be an '
        'integer in [1, 200]',
        "run.yaml: servo_plant.ros__parameters.mass_scale: 'heavy' is a string; must be a "
        'double in [0.1, 10]']
    # a '/**' entry must suit every node; named once, in its own section
    with pytest.raises(ParameterValueError) as caught:
        check_parameter_file({'**': {'seed': 3}}, 'run.yaml', PATH_TYPES['arc'])
    assert len(caught.value.problems) == 1
    assert caught.value.problems[0].startswith(
        'run.yaml: /**.ros__parameters.seed: unknown parameter of node trajectory_planner')
    check_parameter_file({'servo_plant': {'seed': 3, 'friction_scale': [1.2] * 5}},
                         'run.yaml', PATH_TYPES['arc'])
