"""catalog: what a run can be made of: the paths, the strategies, every node's parameters.

    python -m ompr_experiments.cli.catalog                     # everything
    python -m ompr_experiments.cli.catalog paths               # presets and path types
    python -m ompr_experiments.cli.catalog strategies
    python -m ompr_experiments.cli.catalog parameters [NODE]   # type, default, unit, range
    ros2 run ompr_experiments catalog ...                      # the same

Everything listed comes from the code the nodes run: the presets file and the path types
of ompr_contour_ctrl.core.trajectories, and each node's parameter table
(ompr_kinematics.ros.parameter_table; ompr_experiments.node_parameters). A parameter file for
scripts/run_experiment.sh --params has one section per node: `NODE: {ros__parameters:
{name: value}}`, and every value is checked against these tables before any node starts.
Exit codes: 0, 2 for an unknown subcommand or node.
"""

import argparse
import sys

# node -> package of `ros2 run`, in the graph's start order; stability_report is a tool
# (its parameters are its command-line options); plant_and_controller composes two nodes.
PACKAGES = {'recorder': 'ompr_experiments', 'trajectory_planner': 'ompr_contour_ctrl',
            'serial_inverse_solver': 'ompr_kinematics', 'servo_plant': 'ompr_sim_plant',
            'contour_controller': 'ompr_contour_ctrl',
            'plant_and_controller': 'ompr_experiments',
            'stability_report': 'ompr_contour_ctrl'}


def _tables():
    """{node: [ParameterTable, ...]} of every entry of PACKAGES."""
    from ompr_contour_ctrl.nodes import stability_report
    from ompr_experiments.node_parameters import node_tables
    from ompr_experiments.nodes.plant_and_controller import PARAMETER_TABLES
    tables = {node: [table] for node, table in node_tables().items()}
    tables['plant_and_controller'] = list(PARAMETER_TABLES)
    tables['stability_report'] = [stability_report.PARAMETERS]
    return {node: tables[node] for node in PACKAGES}


def _value(value):
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, (list, tuple)):
        if len(value) > 4 and len(set(value)) == 1:
            return '[%s] x %d' % (_value(value[0]), len(value))
        if len(value) > 4:
            return '[%s, ...] (%d)' % (', '.join(_value(v) for v in value[:3]), len(value))
        return '[%s]' % ', '.join(_value(v) for v in value)
    return '%g' % value if isinstance(value, float) else str(value)


def _bounds(param):
    parts = []
    if param.range is not None:
        parts.append('[%g, %g]' % param.range)
    if param.choices:
        parts.append(' | '.join(param.choices))
    if param.length:
        parts.append('%d values' % param.length)
    return ', '.join(parts) or '-'


def _parameter_lines(params, indent='  '):
    """Two lines per parameter: name, type, default, unit, range; the description."""
    params = list(params)
    width = max([len(p.name) for p in params] + [4])
    row = '%s%-*s  %-12s %-14s %-12s %s'
    lines = [row % (indent, width, 'name', 'type', 'default', 'unit', 'range / choices')]
    for p in params:
        lines.append(row % (indent, width, p.name, p.type, _value(p.default), p.unit or '-',
                            _bounds(p)))
        lines.append('%s    %s' % (indent, p.description))
    return lines


def parameters_text(node=None):
    """The parameter listing of one node (or of every node when None)."""
    tables = _tables()
    lines = []
    for name in ([node] if node else list(tables)):
        how = 'ros2 run %s %s' % (PACKAGES[name], name)
        if name == 'stability_report':
            how += ' [--name value ...]: command-line options (--control-rate for ' \
                   'control_rate)'
        elif name == 'plant_and_controller':
            how += ': servo_plant and contour_controller composed; their sections'
        else:
            how += '; parameter file section %s' % name
        lines.append('%s (%s)' % (name, how))
        for table in tables[name]:
            if len(tables[name]) > 1:
                lines.append('  %s:' % table.node)
            lines += _parameter_lines(table, '    ' if len(tables[name]) > 1 else '  ')
        if name == 'trajectory_planner':
            lines.append('  and the parameters of the path type (`catalog paths`), '
                         'as <type>.<name>')
        lines.append('')
    return '\n'.join(lines)


def paths_text():
    """The presets of the presets file and every path type with its own parameters."""
    from ompr_contour_ctrl.core.trajectories import (PATH_TYPES, default_presets_file,
                                                     load_presets)
    from ompr_contour_ctrl.nodes.trajectory_planner import spec_param
    presets = load_presets()
    lines = ['Presets (%s; --path NAME):' % default_presets_file()]
    width = max(len(name) for name in presets)
    for name, entry in presets.items():
        lines.append('  %-*s  %-12s %s' % (width, name, entry['type'],
                                           entry.get('description', '')))
    lines += ['', 'Path types (--path TYPE, --path csv:FILE; their parameters as '
              '<type>.<name> in the trajectory_planner section):']
    for kind in PATH_TYPES.values():
        lines.append('%s: %s (default timing %s, sample period %g s)' % (
            kind.name, kind.description, kind.timing, kind.sample_period))
        params = [spec_param(spec.qualified(kind.name), spec) for spec in kind.params]
        if params:
            lines += _parameter_lines(params)
        lines.append('')
    lines.append('Every path also takes the planner\'s shared parameters (duration, timing, '
                 'passes, surface.*): `catalog parameters trajectory_planner`.')
    return '\n'.join(lines)


def strategies_text():
    """The strategies (contour_controller parameter `strategy`, --strategy)."""
    from ompr_contour_ctrl.core.controller_config import STRATEGIES
    from ompr_contour_ctrl.nodes.contour_controller import STRATEGY_DESCRIPTIONS
    lines = ['Strategies (--strategy NAME; gains in ompr_contour_ctrl config/'
             'controller_gains.yaml):']
    width = max(len(name) for name in STRATEGIES)
    from ompr_contour_ctrl.core.strategies.registry import strategy_class, strategy_origin
    for name in STRATEGIES:
        text = STRATEGY_DESCRIPTIONS.get(name) or strategy_class(name).summary
        origin = strategy_origin(name)
        lines.append('  %-*s  %s%s' % (width, name, text, '' if origin == 'ompr_contour_ctrl'
                                       else ' (from %s)' % origin))
    return '\n'.join(lines)


def build_parser():
    parser = argparse.ArgumentParser(
        prog='catalog', description=__doc__.splitlines()[0],
        epilog='nodes: ' + ', '.join(PACKAGES))
    commands = parser.add_subparsers(dest='command', metavar='command')
    commands.add_parser('paths', help='path presets and path types with their parameters')
    commands.add_parser('strategies', help='the control strategies')
    sub = commands.add_parser('parameters', help="every node's parameters (type, default, "
                              'unit, range), or one node\'s')
    sub.add_argument('node', nargs='?', help='one of: ' + ', '.join(PACKAGES))
    return parser


def main(argv=None):
    from ompr_experiments.cli.bag_tool import strip_ros_args
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    args = parser.parse_args(strip_ros_args(argv))
    if args.command == 'parameters' and args.node and args.node not in PACKAGES:
        parser.error('unknown node %r (nodes: %s)' % (args.node, ', '.join(PACKAGES)))
    if args.command == 'paths':
        text = paths_text()
    elif args.command == 'strategies':
        text = strategies_text()
    elif args.command == 'parameters':
        text = parameters_text(args.node)
    else:
        text = '\n\n'.join([paths_text(), strategies_text(), 'Parameters of the nodes:\n\n'
                            + parameters_text()])
    try:
        print(text.rstrip('\n'))
    except BrokenPipeError:                 # `catalog | head`
        sys.stderr.close()
    return 0


if __name__ == '__main__':
    sys.exit(main())
