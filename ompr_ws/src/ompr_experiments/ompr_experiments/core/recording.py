"""The recorder's pure parts (no rclpy): what the run description and the bag's
custom_data hold, which topics a recorder subscribes to, the versions of the run, the
summary logged when the bag closes, and the recorder's lower scheduling priority.

The node (nodes/recorder.py) declares the parameters and wires these to the ROS graph;
its streams and their QoS are in ompr_experiments.recorder_streams (rclpy, no node).
"""

import datetime
import importlib
import os
import platform
import subprocess
import time

from . import bag_metadata as bm

__all__ = ['RecorderError', 'DESCRIPTION_FIELDS', 'default_output', 'read_run_texts',
           'run_custom_data', 'description_fields', 'select_topics', 'versions_yaml',
           'close_summary', 'lower_priority']

# The RunDescription fields besides its header, in message order.
DESCRIPTION_FIELDS = ('run_id', 'strategy', 'path', 'mode', 'seed', 'control_rate',
                      'robot_file', 'robot_yaml', 'gains_yaml', 'parameters_yaml',
                      'versions_yaml')


class RecorderError(RuntimeError):
    """Invalid recorder parameters or an output that cannot be written."""


def default_output():
    """rosbag2's default bag directory name: rosbag2_YYYY_MM_DD-HH_MM_SS (local time)."""
    return datetime.datetime.now().strftime('rosbag2_%Y_%m_%d-%H_%M_%S')


def read_run_texts(robot_file, gains_file, parameters_file, parameters_yaml):
    """{'robot_yaml', 'gains_yaml', 'parameters_yaml': text} of the run's files (those
    given); `parameters_yaml`, when not empty, wins over `parameters_file`.

    Raises
    ------
    RecorderError
        Naming the file that cannot be read and why.
    """
    texts = {}
    for key, filename in (('robot_yaml', robot_file), ('gains_yaml', gains_file),
                          ('parameters_yaml', parameters_file)):
        if filename:
            try:
                with open(filename, encoding='utf-8') as stream:
                    texts[key] = stream.read()
            except (OSError, UnicodeDecodeError) as error:
                raise RecorderError('cannot read %s %s: %s'
                                    % (key.replace('_yaml', ' file'), filename, error)) \
                    from None
    if parameters_yaml:
        texts['parameters_yaml'] = parameters_yaml
    return texts


def run_custom_data(run_id, values):
    """metadata.yaml's custom_data of a run: {str: str} of the run's main fields.

    Parameters
    ----------
    run_id : str
    values : dict
        The recorder's parameter values (strategy, path, mode, robot_file, gains_file,
        seed, control_rate in Hz).
    """
    custom = {'run_id': run_id}
    for key in ('strategy', 'path', 'mode', 'robot_file', 'gains_file'):
        if values[key]:
            custom[key] = values[key]
    custom['seed'] = str(values['seed'])
    if values['control_rate']:
        custom['control_rate'] = repr(float(values['control_rate']))
    custom['recorder'] = 'ompr_experiments recorder'
    custom['start_wall_time_ns'] = str(time.time_ns())   # header stamps are sim time
    return custom


def description_fields(run_id, values, texts):
    """{field: value} of the RunDescription (DESCRIPTION_FIELDS; the header stays 0: the
    run's sim time at its start, docs/bags.md)."""
    return {'run_id': run_id, 'strategy': values['strategy'], 'path': values['path'],
            'mode': values['mode'], 'seed': int(values['seed']),
            'control_rate': float(values['control_rate']),
            'robot_file': values['robot_file'], 'robot_yaml': texts.get('robot_yaml', ''),
            'gains_yaml': texts.get('gains_yaml', ''),
            'parameters_yaml': texts.get('parameters_yaml', ''),
            'versions_yaml': versions_yaml()}


def select_topics(topics, resolve, own_topic):
    """[(resolved name, given name)] of the topics to subscribe to, each once, in order.

    Parameters
    ----------
    topics : list of str
        The `topics` parameter.
    resolve : callable
        Topic name -> fully qualified name (the node's resolve_topic_name).
    own_topic : str
        The resolved topic the recorder publishes and stores itself (run description).
    """
    resolved = []
    for topic in topics:
        name = resolve(topic)
        if name == own_topic:
            continue            # published and stored by the recorder itself
        if name in (n for n, _ in resolved):
            continue
        resolved.append((name, topic))
    return resolved


def _version(distribution_names, module_name=None):
    from importlib.metadata import PackageNotFoundError, version
    for name in distribution_names:
        try:
            return version(name)
        except PackageNotFoundError:
            continue
    if module_name:
        try:
            return str(getattr(importlib.import_module(module_name), '__version__', 'unknown'))
        except ImportError:
            return 'absent'
    return 'unknown'


def _git_commit():
    repo = os.environ.get('OMPR_REPO') or os.path.dirname(os.path.abspath(__file__))
    try:
        result = subprocess.run(['git', '-C', repo, 'rev-parse', 'HEAD'], capture_output=True,
                                text=True, timeout=2.0, check=False)
    except (OSError, subprocess.SubprocessError):
        return 'unknown'
    return result.stdout.strip() if result.returncode == 0 else 'unknown'


def versions_yaml():
    """The versions of the run as YAML text (RunDescription.versions_yaml)."""
    entries = [
        ('project', _version(['ompr-experiments', 'ompr_experiments'])),
        ('git_commit', _git_commit()),
        ('python', platform.python_version()),
        ('rclpy', _version(['rclpy', 'ros-jazzy-rclpy'])),
        ('numpy', _version(['numpy'], 'numpy')),
        ('scipy', _version(['scipy'], 'scipy')),
        ('mcap', _version(['mcap'])),
        ('ros_distro', os.environ.get('ROS_DISTRO', bm.ROS_DISTRO)),
        ('rmw_implementation', os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')),
    ]
    return ''.join('%s: %s\n' % (key, bm.yaml_scalar(value)) for key, value in entries)


def close_summary(bag_dir, metadata, lost, dropped, lost_total):
    """(info lines, warning or None) the recorder logs when its bag is closed.

    Parameters
    ----------
    bag_dir : str
    metadata : BagMetadata
        What the closed bag holds (messages, topics, duration, size).
    lost : dict
        {topic: messages the middleware lost} of the topics that lost any.
    dropped : int
        Messages the recorder took but could not queue.
    lost_total : int
        Messages lost in the middleware, every topic.
    """
    from .bag_info import format_file_size
    counts = {t.name: t.message_count for t in metadata.topics}
    lines = ['closed %s: %d messages, %d topics, %.3f s, %s%s%s' % (
        bag_dir, metadata.message_count, len(counts), metadata.duration_ns * 1e-9,
        format_file_size(metadata.bag_size),
        (', %d dropped (queue full)' % dropped) if dropped else '',
        (', %d lost in the middleware' % lost_total) if lost_total else '')]
    for name in sorted(counts):
        lines.append('  %-28s %d%s' % (name, counts[name], (
            '  (%d lost)' % lost[name]) if name in lost else ''))
    warning = None
    if lost_total:
        warning = 'the bag lacks %d message(s) the middleware lost (%s)' % (
            lost_total, ', '.join('%s %d' % item for item in sorted(lost.items())))
    return lines, warning


def lower_priority(nice):
    """Raise the niceness of every thread of this process to at least `nice` (Linux: the
    niceness is per thread, so a process-wide nice() would miss the DDS and recorder
    threads already running). Returns the number of threads changed."""
    try:
        threads = [int(tid) for tid in os.listdir('/proc/self/task')]
    except OSError:                      # not Linux
        return 0
    changed = 0
    for tid in threads:
        try:
            if os.getpriority(os.PRIO_PROCESS, tid) < nice:
                os.setpriority(os.PRIO_PROCESS, tid, nice)
                changed += 1
        except OSError:                  # the thread has ended meanwhile
            pass
    return changed
