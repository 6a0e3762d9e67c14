"""The parameter tables of the node graph's nodes, and the check of a parameter file
against them before any node starts.

    from ompr_experiments.node_parameters import check_parameter_file, node_tables

    node_tables(path_type)['servo_plant']['mass_scale'].rule()  # 'a double in [0.1, 10]'
    check_parameter_file(user, 'my.yaml', path_type)     # ParameterValueError naming them

Each node module holds its own table (`PARAMETERS`, ompr_kinematics.ros.parameter_table); the
planner's depends on the path type (trajectory_planner.parameter_table). Used by
ompr_experiments.cli.prepare_run (run_experiment.sh and the batch mode) and by the catalog
(ompr_experiments.cli.catalog).
"""

from ompr_kinematics.ros.parameter_table import (ParameterTable, ParameterValueError,
                                             find_problems)

ALL_SECTION = '**'            # '/**' of a parameter file (prepare_run strips the '/')


def planner_table(path_type=None):
    """The planner's table for `path_type` (a core PathType), or without any type's own
    parameters (path, presets_file, timing and surface ones) when None."""
    from ompr_contour_ctrl.nodes import trajectory_planner
    if path_type is None:
        from ompr_contour_ctrl.core.trajectories import PATH_TYPES
        table = trajectory_planner.parameter_table(PATH_TYPES['line'])
        own = {spec.qualified('line') for spec in PATH_TYPES['line'].params}
        return ParameterTable(table.node, [p for p in table if p.name not in own])
    return trajectory_planner.parameter_table(path_type)


def node_tables(path_type=None):
    """{node name: ParameterTable} of the graph's nodes, in start order (planner: see
    planner_table). The composed plant_and_controller process keeps servo_plant's and
    contour_controller's names and sections."""
    from ompr_contour_ctrl.nodes import contour_controller
    from ompr_experiments.nodes import marker_publisher, recorder
    from ompr_kinematics.nodes import serial_inverse_solver
    from ompr_sim_plant.nodes import servo_plant
    return {'recorder': recorder.PARAMETERS, 'trajectory_planner': planner_table(path_type),
            'serial_inverse_solver': serial_inverse_solver.PARAMETERS,
            'servo_plant': servo_plant.PARAMETERS,
            'contour_controller': contour_controller.PARAMETERS,
            'marker_publisher': marker_publisher.PARAMETERS}


def parameter_file_problems(user, source, path_type=None):
    """Every problem of a parameter file's sections ({section: {name: value}}, the
    section '**' for '/**') against the tables: for each node, its merged section (the
    '/**' entries, then its own) must hold only its parameters, each of its type and in
    its range. Messages name file, section, key, value and the rule."""
    problems, shared = [], set()
    for node, table in node_tables(path_type).items():
        merged = dict(user.get(ALL_SECTION, {}))
        merged.update(user.get(node, {}))
        sections = {name: '/**' for name in user.get(ALL_SECTION, {})
                    if name not in user.get(node, {})}
        for name, message, _ in find_problems(table, merged, source or 'the parameters',
                                              sections):
            if name in sections:            # a '/**' entry: named once, for the first node
                if name in shared:
                    continue
                shared.add(name)
            problems.append(message)
    return problems


def check_parameter_file(user, source, path_type=None):
    """Raise ParameterValueError with every problem parameter_file_problems finds."""
    problems = parameter_file_problems(user, source, path_type)
    if problems:
        raise ParameterValueError(problems)
