"""One parameter table per node: name, default, type, unit, range or choices, description.

    from ompr_kinematics.ros.parameter_table import Param, ParameterTable, declare_table

    PARAMETERS = ParameterTable('my_node', [
        Param('gain', 1.0, 'Position loop gain', unit='1/s', range=(0.0, 1e4)),
        Param('mode', 'lockstep', 'Time mode', choices=('lockstep', 'realtime')),
    ])
    PARAMETER_NAMES = PARAMETERS.names

    class MyNode(Node):
        def __init__(self, **kwargs):
            super().__init__('my_node', **kwargs)
            values = declare_table(self, PARAMETERS)     # {name: value}

A table gives what rclpy's `declare_parameters` needs (default and ParameterDescriptor:
type, description with the unit and the rule, integer / floating point range, read-only),
the node's list of names, the catalog's listing (ompr_experiments.cli.catalog) and, with
`parameter_problems`, a check of a {name: value} mapping (a parameter file's section)
before any node starts: unknown key, wrong type, out of range, not one of the choices,
wrong array length. The check follows rclpy's typing of parameter values (a YAML `1` is an
integer, so not a double; `1.0` is) so that whatever passes it the node also accepts.

This module is pure (no rclpy at import; rcl_interfaces only inside `descriptor()`).
"""

import array
import math
from dataclasses import dataclass

__all__ = ['Param', 'ParameterTable', 'ParameterValueError', 'ROS_OWN_PARAMETERS',
           'unknown_parameters', 'value_type', 'parameter_problems', 'find_problems',
           'check_parameter_values', 'declare_table']

# Declared by rclpy itself (time source, type description service), or by rclpy when a
# publisher/subscription enables QoS overrides.
ROS_OWN_PARAMETERS = frozenset({'use_sim_time', 'start_type_description_service'})
_ROS_OWN_PREFIXES = ('qos_overrides.',)
_ROS_OWN_TYPES = {'use_sim_time': 'bool', 'start_type_description_service': 'bool'}

SCALAR_TYPES = ('bool', 'integer', 'double', 'string')
ARRAY_TYPES = ('bool_array', 'integer_array', 'double_array', 'string_array')
_PYTHON_TYPES = {bool: 'bool', int: 'integer', float: 'double', str: 'string'}


class ParameterValueError(ValueError):
    """Parameter values that a node's table refuses: `problems` holds every message,
    `parameter` and `reason` the first one's name and what is wrong with its value."""

    def __init__(self, problems, parameter=None, reason=None):
        self.problems = list(problems)
        self.parameter = parameter
        self.reason = reason
        super().__init__('\n  '.join(self.problems))       # one problem per line


def value_type(value):
    """The ROS 2 parameter type rclpy gives a Python / YAML value ('double', 'integer',
    'string', 'bool', '<scalar>_array', 'empty_array'), or None if it has none."""
    if type(value) in _PYTHON_TYPES:
        return _PYTHON_TYPES[type(value)]
    if isinstance(value, array.array):          # rclpy's double and integer arrays
        return 'double_array' if value.typecode in 'fd' else 'integer_array'
    if isinstance(value, (list, tuple)):
        if not value:
            return 'empty_array'
        kinds = {type(v) for v in value}
        if len(kinds) == 1 and kinds.pop() in _PYTHON_TYPES:
            return _PYTHON_TYPES[type(value[0])] + '_array'
    return None


def _kind_text(kind):
    if kind is None:
        return 'no parameter value'
    return ('an ' if kind.startswith(('integer', 'empty')) else 'a ') + kind.replace('_', ' ')


def _text(value):
    if isinstance(value, array.array):
        value = value.tolist()
    return repr(list(value)) if isinstance(value, tuple) else repr(value)


@dataclass(frozen=True)
class Param:
    """One parameter of a node.

    name: as in a parameter file; default: its value when not given (its type is the
    parameter's unless `type` says otherwise); description: what it is, one sentence;
    unit: SI unit ('' for none); range: (lo, hi) inclusive, for numbers (for arrays: each
    element); choices: the allowed strings; length: the number of array elements;
    read_only: rclpy's read-only flag (every OMPR parameter is read at start-up only).
    """

    name: str
    default: object
    description: str
    unit: str = ''
    type: str = None
    range: tuple = None
    choices: tuple = None
    length: int = None
    read_only: bool = True

    def __post_init__(self):
        kind = self.type or value_type(self.default)
        if kind not in SCALAR_TYPES + ARRAY_TYPES:
            raise TypeError('parameter %s: no ROS parameter type for default %r'
                            % (self.name, self.default))
        object.__setattr__(self, 'type', kind)
        problem = self.problem(self.default)
        if problem is not None:
            raise ValueError('parameter %s: its default %s' % (self.name, problem))

    @property
    def element_type(self):
        return self.type[:-len('_array')] if self.type.endswith('_array') else self.type

    def rule(self):
        """The rule a value must follow, in words: 'a double in [0.001, 3600] (s)'."""
        if self.type in ARRAY_TYPES:
            text = 'a list of %s%ss' % ('%d ' % self.length if self.length else '',
                                        self.element_type)
        else:
            text = '%s %s' % ('an' if self.type == 'integer' else 'a', self.type)
        if self.range is not None:
            text += ' in [%g, %g]' % self.range
        if self.choices:
            text += ', one of %s' % ', '.join(self.choices)
        if self.unit:
            text += ' (%s)' % self.unit
        return text

    def problem(self, value):
        """What is wrong with `value` for this parameter (a phrase), or None."""
        kind = value_type(value)
        if kind != self.type and not (kind == 'empty_array' and self.type in ARRAY_TYPES):
            hint = ''
            if self.element_type == 'double' and kind in ('integer', 'integer_array'):
                hint = ' (write %s for a double)' % (
                    '%r' % float(value) if kind == 'integer' else
                    '[%s]' % ', '.join('%r' % float(v) for v in value))
            return '%s is %s; must be %s%s' % (_text(value), _kind_text(kind), self.rule(),
                                                 hint)
        elements = list(value) if self.type in ARRAY_TYPES else [value]
        if self.length is not None and len(elements) != self.length:
            return '%s has %d values; must be %s' % (_text(value), len(elements), self.rule())
        for element in elements:
            if isinstance(element, float) and not math.isfinite(element):
                return '%s is not finite; must be %s' % (_text(value), self.rule())
            if self.range is not None and not self.range[0] <= element <= self.range[1]:
                return '%s is out of range; must be %s' % (_text(value), self.rule())
            if self.choices and element not in self.choices:
                return '%s is not one of %s' % (_text(value), ', '.join(self.choices))
        return None

    def full_description(self):
        """The description with unit and rule, as `ros2 param describe` shows it."""
        return '%s; %s' % (self.description, self.rule())

    def descriptor(self):
        """rcl_interfaces/ParameterDescriptor: type, description, range, read-only."""
        from rcl_interfaces.msg import (FloatingPointRange, IntegerRange,
                                        ParameterDescriptor, ParameterType)
        descriptor = ParameterDescriptor(
            name=self.name, type=getattr(ParameterType, 'PARAMETER_' + self.type.upper()),
            description=self.full_description(), read_only=self.read_only)
        if self.choices:
            descriptor.additional_constraints = 'one of %s' % ', '.join(self.choices)
        if self.range is not None and self.type == 'integer':
            descriptor.integer_range = [IntegerRange(
                from_value=int(self.range[0]), to_value=int(self.range[1]), step=1)]
        elif self.range is not None and self.type == 'double':
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=float(self.range[0]), to_value=float(self.range[1]), step=0.0)]
        return descriptor


class ParameterTable:
    """The parameters of one node, in declaration order."""

    def __init__(self, node, params):
        self.node = node
        self.params = tuple(params)
        self._by_name = {p.name: p for p in self.params}
        if len(self._by_name) != len(self.params):
            raise ValueError('%s: a parameter is listed twice' % node)

    @property
    def names(self):
        return tuple(p.name for p in self.params)

    def __iter__(self):
        return iter(self.params)

    def __contains__(self, name):
        return name in self._by_name

    def __getitem__(self, name):
        return self._by_name[name]

    def __len__(self):
        return len(self.params)

    def defaults(self):
        return {p.name: p.default for p in self.params}

    def extended(self, params, node=None):
        """A table with further parameters (the planner's of one path type)."""
        return ParameterTable(node or self.node, self.params + tuple(params))


def unknown_parameters(overrides, declared):
    """The sorted names of `overrides` that are neither in `declared` nor rclpy's own."""
    return sorted(name for name in set(overrides) - set(declared) - ROS_OWN_PARAMETERS
                  if not name.startswith(_ROS_OWN_PREFIXES))


def parameter_problems(table, values, source=None, sections=None, unknown=True):
    """Every problem of `values` ({name: value}, e.g. a node's section of a parameter
    file) against `table`, as messages naming file, node, key, value and the rule:

        'run.yaml: servo_plant.ros__parameters.mass_scale: 'heavy' is a string; must be
         a double in [0.1, 10]'

    source: the file (None: the message starts with the node); sections: {name: section}
    where a name came from another section than the node's own (e.g. '/**'); unknown:
    also report names the table does not have (rclpy's own parameters are accepted).
    Pure: no ROS needed.
    """
    return [message for _, message, _ in find_problems(table, values, source, sections,
                                                       unknown)]


def find_problems(table, values, source=None, sections=None, unknown=True):
    """(name, message, reason) of every problem parameter_problems reports."""
    sections = sections or {}
    out = []
    for name in sorted(values):
        value = values[name]
        param = table._by_name.get(name)
        if param is None:
            if name in _ROS_OWN_TYPES and value_type(value) != _ROS_OWN_TYPES[name]:
                reason = '%s is %s; must be a %s (rclpy\'s own parameter)' % (
                    _text(value), _kind_text(value_type(value)), _ROS_OWN_TYPES[name])
            elif unknown and unknown_parameters({name: value}, table.names):
                reason = 'unknown parameter of node %s (a typo? its parameters: %s)' % (
                    table.node, ', '.join(sorted(table.names)))
            else:
                continue
        else:
            reason = param.problem(value)
            if reason is None:
                continue
        section = sections.get(name, table.node)
        where = '%s.ros__parameters.%s' % (section, name) if source else \
            'parameter %s of node %s' % (name, table.node)
        if source:
            where = '%s: %s' % (source, where)
        out.append((name, '%s: %s' % (where, reason), reason))
    return out


def check_parameter_values(table, values, source=None, sections=None, unknown=True):
    """Raise ParameterValueError with every problem parameter_problems finds."""
    problems = find_problems(table, values, source, sections, unknown)
    if problems:
        raise ParameterValueError([message for _, message, _ in problems],
                                  parameter=problems[0][0], reason=problems[0][2])


def declare_table(node, table):
    """Declare every parameter of `table` on `node` (rclpy declare_parameters, with the
    descriptors) and return {name: value}. The node's overrides (parameter files, `-p`)
    are checked against the table first: a wrong type or range raises
    ParameterValueError naming node, key, value and rule (a ValueError: exit 2 through
    node_runner.run_node) instead of rclpy's exception, after destroying the node. Unknown
    names are left to node_runner.check_parameters, once the node has declared
    everything."""
    from rclpy.exceptions import ParameterException
    overrides = getattr(node, '_parameter_overrides', None) or {}
    try:
        check_parameter_values(table, {name: overrides[name].value for name in table.names
                                       if name in overrides}, unknown=False)
        node.declare_parameters('', [(p.name, p.default, p.descriptor()) for p in table])
    except (ParameterValueError, ParameterException) as error:
        # a node refused in a process that goes on (a test) must not stay in the graph
        node.destroy_node()
        if isinstance(error, ParameterValueError):
            raise
        raise ParameterValueError(['node %s: %s' % (table.node, error)],
                                  reason=str(error)) from None
    return {p.name: node.get_parameter(p.name).value for p in table}
