"""Every package declares what its modules import, and the packages depend one way.

The imports of each ament_python package's modules (ompr_ws/src/<pkg>/<pkg>/**.py, parsed
with `ast`, imports inside functions included) must be declared in its package.xml
(depend / exec_depend): a ROS package by its name, a Python library by its rosdep key
(python3-numpy, ...), a library with no rosdep key pinned in requirements/ instead. An
import guarded by `except ImportError` is optional (numba). The ompr packages' dependencies
must form no cycle, and docs/architecture.md's package list must state them.
"""

import ast
import re
import sys
import xml.etree.ElementTree as ElementTree

import pytest
from support import REPO

SRC = REPO / 'ompr_ws' / 'src'
PYTHON_PACKAGES = ('ompr_kinematics', 'ompr_contour_ctrl', 'ompr_sim_plant',
                   'ompr_experiments', 'ompr_strategy_example')
# Python libraries: import name -> rosdep key in package.xml
ROSDEP_KEYS = {'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'yaml': 'python3-yaml',
               'matplotlib': 'python3-matplotlib', 'lz4': 'python3-lz4'}
# Python libraries without a rosdep key: import name -> the requirement pinned instead
PIP_ONLY = {'mcap': 'mcap', 'mcap_ros2': 'mcap-ros2-support', 'plotly': 'plotly',
            'dask': 'dask', 'distributed': 'distributed', 'optuna': 'optuna', 'osqp': 'osqp'}
PIN_FILES = ('requirements/python.txt', 'requirements/python-apt-jazzy.txt')


def declared(package, src=SRC):
    """The run-time dependencies of a package.xml (depend, exec_depend)."""
    root = ElementTree.parse(src / package / 'package.xml').getroot()
    return {e.text.strip() for tag in ('depend', 'exec_depend') for e in root.iter(tag)}


def _optional(node, parents):
    """An import inside `try:` whose handlers catch ImportError (an optional library)."""
    while node in parents:
        parent = parents[node]
        if isinstance(parent, ast.Try) and node in parent.body:
            for handler in parent.handlers:
                names = ast.unparse(handler.type) if handler.type is not None else ''
                if 'ImportError' in names or 'ModuleNotFoundError' in names:
                    return True
        node = parent
    return False


def absolute_imports(tree):
    """(node, [module names]) of every absolute import statement of an ast tree."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield node, [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            yield node, [node.module]


def imports(package, src=SRC):
    """{top-level module: first 'file:line'} of the package's non-optional imports."""
    found = {}
    for path in sorted((src / package / package).rglob('*.py')):
        tree = ast.parse(path.read_text(encoding='utf-8'), str(path))
        parents = {child: node for node in ast.walk(tree)
                   for child in ast.iter_child_nodes(node)}
        for node, names in absolute_imports(tree):
            if _optional(node, parents):
                continue
            for name in names:
                top = name.split('.')[0]
                found.setdefault(top, '%s:%d' % (path.relative_to(src), node.lineno))
    return found


def undeclared(package, src=SRC, repo=REPO):
    """['<module> (<where>): <what is missing>'] for one package."""
    deps = declared(package, src)
    pins = '\n'.join((repo / name).read_text(encoding='utf-8') for name in PIN_FILES)
    problems = []
    for module, where in sorted(imports(package, src).items()):
        if module == package or module in sys.stdlib_module_names:
            continue
        if module in PIP_ONLY:
            if not re.search(r'^%s==' % re.escape(PIP_ONLY[module]), pins, re.M):
                problems.append('%s (%s): %s is not pinned in %s'
                                % (module, where, PIP_ONLY[module], ' and '.join(PIN_FILES)))
            continue
        key = ROSDEP_KEYS.get(module, module)
        if key not in deps:
            problems.append('%s (%s): %s/package.xml does not declare %s'
                            % (module, where, package, key))
    return problems


def ompr_dependencies(src=SRC):
    """{ompr package: the ompr packages its package.xml declares}."""
    packages = ('ompr_msgs',) + PYTHON_PACKAGES
    return {p: {d for d in declared(p, src) if d.startswith('ompr_')} for p in packages}


@pytest.mark.parametrize('package', PYTHON_PACKAGES)
def test_package_declares_every_package_its_modules_import(package):
    assert undeclared(package) == []


def test_ompr_packages_depend_one_way():
    graph = ompr_dependencies()
    order = []
    while len(order) < len(graph):                     # topological order, else a cycle
        ready = sorted(p for p, deps in graph.items() if p not in order and deps <= set(order))
        assert ready, 'dependency cycle among %s' % sorted(set(graph) - set(order))
        order.extend(ready)
    assert order[:2] == ['ompr_msgs', 'ompr_kinematics']
    assert set(order[-2:]) == {'ompr_experiments', 'ompr_strategy_example'}   # the leaves
    assert 'ompr_sim_plant' not in graph['ompr_contour_ctrl']
    assert 'ompr_contour_ctrl' not in graph['ompr_sim_plant']


def test_architecture_doc_states_the_declared_dependencies():
    text = (REPO / 'docs' / 'architecture.md').read_text(encoding='utf-8')
    section = text.split('## Packages and dependency order', 1)[1].split('\n## ', 1)[0]
    stated = {}
    for line in section.splitlines():
        match = re.match(r'(ompr_\w+)\s+<-\s+(.*)', line)
        if match:
            stated[match.group(1)] = set(re.findall(r'ompr_\w+', match.group(2)))
    graph = ompr_dependencies()
    assert stated == {p: deps for p, deps in graph.items() if deps}


def test_the_check_finds_an_undeclared_import(tmp_path):
    """The check itself: a module importing a package its package.xml lacks is named."""
    pkg = tmp_path / 'src' / 'ompr_kinematics'
    (pkg / 'ompr_kinematics').mkdir(parents=True)
    (pkg / 'package.xml').write_text(
        '<package format="3"><name>ompr_kinematics</name>'
        '<exec_depend>python3-numpy</exec_depend></package>', encoding='utf-8')
    (pkg / 'ompr_kinematics' / 'm.py').write_text(
        'import numpy\nimport os\ntry:\n    import numba\nexcept ImportError:\n    numba = None\n'
        'def f():\n    from ompr_contour_ctrl.core import stability\n    import mcap\n',
        encoding='utf-8')
    (tmp_path / 'requirements').mkdir()
    for name in PIN_FILES:
        (tmp_path / name).write_text('numpy==1.26.4\n', encoding='utf-8')
    problems = undeclared('ompr_kinematics', tmp_path / 'src', tmp_path)
    assert [p.split(' ')[0] for p in problems] == ['mcap', 'ompr_contour_ctrl']
    assert 'ompr_kinematics/ompr_kinematics/m.py:8' in problems[1]


# The three layers (docs/architecture.md, "Three layers"): what each may not import.
MESSAGE_PACKAGES = ('rclpy', 'ompr_msgs', 'sensor_msgs', 'geometry_msgs', 'nav_msgs',
                    'std_msgs', 'builtin_interfaces', 'rosgraph_msgs', 'diagnostic_msgs',
                    'visualization_msgs', 'rcl_interfaces', 'rosidl_runtime_py')


def layer_violations(src=SRC):
    """['file:line imports X'] for a core module importing ROS (rclpy, a message package,
    an adapter module of ompr_kinematics.ros, a node) and for an adapter importing a node."""
    problems = []
    for package in PYTHON_PACKAGES:
        for path in sorted((src / package / package).rglob('*.py')):
            relative = path.relative_to(src / package / package).parts
            layer = 'core' if relative[0] == 'core' else 'ros' if relative[0] == 'ros' else None
            if layer is None:
                continue
            tree = ast.parse(path.read_text(encoding='utf-8'), str(path))
            for node, names in absolute_imports(tree):
                for name in names:
                    parts = name.split('.')
                    bad = '.nodes' in '.' + '.'.join(parts[1:2]) or \
                        (layer == 'core' and (parts[0] in MESSAGE_PACKAGES or
                                              parts[1:2] == ['ros']))
                    if bad:
                        problems.append('%s:%d imports %s' % (path.relative_to(src),
                                                              node.lineno, name))
    return problems


def test_cores_import_no_ros_and_adapters_no_nodes():
    assert layer_violations() == []


def test_the_layer_check_finds_a_core_importing_rclpy(tmp_path):
    core = tmp_path / 'ompr_kinematics' / 'ompr_kinematics' / 'core'
    core.mkdir(parents=True)
    (core / 'bad.py').write_text('from rclpy.node import Node\n'
                                 'from ompr_kinematics.ros.qos import LATCHED\n')
    ros = tmp_path / 'ompr_kinematics' / 'ompr_kinematics' / 'ros'
    ros.mkdir()
    (ros / 'bad.py').write_text('def f():\n    from ompr_sim_plant.nodes import servo_plant\n')
    for package in PYTHON_PACKAGES[1:]:
        (tmp_path / package / package).mkdir(parents=True)
    assert layer_violations(tmp_path) == [
        'ompr_kinematics/ompr_kinematics/core/bad.py:1 imports rclpy.node',
        'ompr_kinematics/ompr_kinematics/core/bad.py:2 imports ompr_kinematics.ros.qos',
        'ompr_kinematics/ompr_kinematics/ros/bad.py:2 imports ompr_sim_plant.nodes']
