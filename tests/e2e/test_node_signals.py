"""SIGINT and SIGTERM at several moments of a node's start-up (`ros2 run` processes, the
signal sent to the `ros2` process, which forwards it): every node stops promptly, without
a traceback, SIGINT with exit 0 and SIGTERM with exit 143 (ompr_kinematics.ros.startup).

Moments: `early` (the node's signal handling has just been installed, before its heavy
imports: /proc shows SIGTERM caught), `importing` (0.3 s later: numpy, numba's kernels,
rclpy, or constructing) and `waiting` (constructed: its start-up line was logged and it
waits for its inputs; the plant with startup_timeout 0 waits forever). What can go wrong:
a node whose parent ignores SIGINT (a background job of the run script) ignores it too
until rclpy.init, and a node interrupted while importing prints a traceback
(docs/architecture.md "Signals and exit status"). No timing assertion: the stop must come
before a generous deadline (STOP_DEADLINE).
"""

import concurrent.futures
import signal
import subprocess
import time

import psutil
import pytest

from support import kill_if_running, read_until

pytestmark = pytest.mark.e2e

STOP_DEADLINE = 5.0          # s after the signal
NODES = {   # node: (package, ros arguments, the line it logs once waiting)
    'servo_plant': ('ompr_sim_plant', ['-p', 'startup_timeout:=0.0'],
                    'waiting for the joint reference'),
    'contour_controller': ('ompr_contour_ctrl', [], 'waiting for the joint reference'),
    'trajectory_planner': ('ompr_contour_ctrl', ['-p', 'path:=arc'], 'published arc'),
    'serial_inverse_solver': ('ompr_kinematics', [], 'waiting for /ompr/task_reference'),
    'recorder': ('ompr_experiments', ['-p', 'output:={tmp}/bag'], 'recording'),
    'plant_and_controller': ('ompr_experiments', ['-p', 'servo_plant:startup_timeout:=0.0'],
                             '[contour_controller]: strategy'),
}
MOMENTS = ('early', 'importing', 'waiting')
SIGNALS = {'SIGINT': (signal.SIGINT, 0), 'SIGTERM': (signal.SIGTERM, 143)}


def _catches_sigterm(pid):
    """Whether process `pid` has a handler for SIGTERM (its SigCgt mask in /proc)."""
    try:
        with open('/proc/%d/status' % pid, encoding='ascii') as stream:
            for line in stream:
                if line.startswith('SigCgt:'):
                    return bool(int(line.split()[1], 16) & (1 << (signal.SIGTERM - 1)))
    except OSError:
        pass
    return False


def _node_process(wrapper, timeout=60.0):
    """The node process under the `ros2 run` wrapper once it catches SIGTERM."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and wrapper.poll() is None:
        for child in psutil.Process(wrapper.pid).children():
            if _catches_sigterm(child.pid):
                return child
        time.sleep(0.005)
    return None


def _stop_at(tmp, node, moment, signum):
    """Start the node, signal it at `moment`; (exit status, seconds to stop, output)."""
    package, arguments, ready = NODES[node]
    arguments = [a.replace('{tmp}', str(tmp)) for a in arguments]
    process = subprocess.Popen(['ros2', 'run', package, node, '--ros-args', *arguments],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        output = ''
        if moment == 'waiting':
            output = read_until(process, ready, timeout=120)
            assert ready in output, output
        else:
            assert _node_process(process) is not None, 'no node process catching SIGTERM'
            if moment == 'importing':
                time.sleep(0.3)                 # the moment to signal, not a wait
        process.send_signal(signum)
        sent = time.monotonic()
        try:
            rest, _ = process.communicate(timeout=STOP_DEADLINE)
        except subprocess.TimeoutExpired:
            return None, time.monotonic() - sent, output
        return process.returncode, time.monotonic() - sent, output + rest
    finally:
        kill_if_running(process)


@pytest.fixture(scope='module')
def stops(tmp_path_factory):
    """Every node x moment x signal, three processes at a time."""
    cases = [(node, moment, name) for node in NODES for moment in MOMENTS
             for name in SIGNALS]
    with concurrent.futures.ThreadPoolExecutor(max_workers=3) as pool:
        futures = {case: pool.submit(_stop_at, tmp_path_factory.mktemp(case[0]), case[0],
                                     case[1], SIGNALS[case[2]][0]) for case in cases}
        return {case: future.result(timeout=600) for case, future in futures.items()}


@pytest.mark.parametrize('signal_name', list(SIGNALS))
@pytest.mark.parametrize('moment', MOMENTS)
@pytest.mark.parametrize('node', list(NODES))
def test_node_stops_cleanly_on_a_signal_during_start_up(stops, node, moment, signal_name):
    status, _, output = stops[(node, moment, signal_name)]
    assert status is not None, 'still running %g s after %s: %s' % (
        STOP_DEADLINE, signal_name, output[-2000:])
    assert status == SIGNALS[signal_name][1], output[-2000:]
    assert 'Traceback' not in output, output[-3000:]
