"""The parameters of node `recorder` (one table: name, default, descriptor). No rclpy:
prepare_run and the catalog read the table without starting a node; nodes/recorder.py
declares it.
"""

from ompr_experiments.core.bag_writer import DEFAULT_CHUNK_SIZE
from ompr_experiments.core.recorded_topics import DEFAULT_TOPIC_NAMES
from ompr_kinematics.ros.parameter_table import Param, ParameterTable

NODE_NAME = 'recorder'
# The node's parameters (declared at once; prepare_run checks parameter files against
# the table before any node starts; ompr_experiments.cli.catalog lists it).
PARAMETERS = ParameterTable(NODE_NAME, [
    Param('output', '', 'Bag directory to create (refused if it holds anything but logs/); '
          'empty: rosbag2_YYYY_MM_DD-HH_MM_SS in the working directory'),
    Param('topics', list(DEFAULT_TOPIC_NAMES), 'Topics to record; default: every topic of '
          'docs/architecture.md. A topic outside that table is subscribed when a publisher '
          'appears (its type and QoS are then taken from the graph).'),
    Param('run_id', '', 'Unique name of the run; empty: the bag directory name'),
    Param('strategy', '', 'Control strategy of the run (pid, ccc, ff_ccc, ...)'),
    Param('path', '', 'Path preset of the run (line, arc, ..., csv:<file>)'),
    Param('mode', '', 'Time mode of the run: lockstep or realtime'),
    Param('seed', 0, 'Seed of every random generator of the run', range=(0, 2 ** 32 - 1)),
    Param('control_rate', 0.0, 'Plant/controller exchange rate', unit='Hz', range=(0.0, 1e7)),
    Param('robot_file', '', 'Robot description YAML used by the run (its text is stored in '
          'the run description)'),
    Param('gains_file', '', 'Controller gains YAML of the run (its text is stored in the run '
          'description)'),
    Param('parameters_yaml', '', 'Every parameter of every node of the run as YAML text'),
    Param('parameters_file', '', 'File with the parameters of the run (used when '
          'parameters_yaml is empty)'),
    Param('chunk_size', DEFAULT_CHUNK_SIZE, 'Bytes of messages per MCAP chunk',
          unit='bytes', range=(1024, 1 << 30)),
    Param('snapshot_period', 1.0, 'Time between chunk flushes with a metadata.yaml snapshot '
          '(what a SIGKILL can lose at most); 0 disables them', unit='s',
          range=(0.0, 3600.0)),
    Param('drain_timeout', 0.5, 'Time at most to keep taking pending messages when stopping',
          unit='s', range=(0.0, 60.0)),
    Param('capture', 'thread', "'thread': a capture thread with its own wait set takes the "
          "messages; 'executor': subscription callbacks of the executor spinning this node "
          'do', choices=('thread', 'executor')),
    Param('capture_period', 0.005, "Time the capture thread lets messages collect in the "
          "subscriptions' histories between two takes (fewer wake-ups of the recorder, the "
          'graph never waits for it; the histories hold 1000 messages per topic); 0: take '
          'each message as it comes', unit='s', range=(0.0, 0.1)),
    Param('nice', 0, 'Scheduling niceness for every thread of the recorder process (Linux, '
          'applied by main()); e.g. 10: on a busy CPU the plant and the controller run '
          'first, but a recorder starved for longer than its 1000-deep reader histories '
          'last loses the oldest messages; 0 leaves it as started', range=(0, 19)),
    Param('max_queue', 200000, 'Messages buffered between capture and writer before new '
          'ones are dropped (and counted)', range=(100, 10 ** 8)),
])
PARAMETER_NAMES = PARAMETERS.names
