"""Helpers shared by the tests (imported as `support`; tests/ is on sys.path via conftest)."""

import os
import pathlib
import subprocess
import sys
import time

import psutil

REPO = pathlib.Path(__file__).resolve().parents[1]


def socket_addresses(pid):
    """Local IP addresses of every inet socket of process `pid` (and its threads)."""
    return sorted({conn.laddr.ip for conn in psutil.Process(pid).net_connections(kind='inet')
                   if conn.laddr})


def non_loopback_addresses(pid):
    """The local addresses of `pid`'s sockets that are not 127.0.0.1 (empty = loopback only)."""
    return [ip for ip in socket_addresses(pid) if ip != '127.0.0.1']


def installed_executable(package, executable):
    """Path of an executable of the colcon workspace, as `ros2 run` would find it."""
    path = REPO / 'ompr_ws' / 'install' / package / 'lib' / package / executable
    if not path.exists():
        raise FileNotFoundError('%s not installed: run scripts/setup.sh' % path)
    return path


def kill_if_running(process):
    """SIGKILL a subprocess.Popen that is still running and reap it (a test's `finally`:
    the assertion that failed already said why; nothing may outlive the test)."""
    if process.poll() is None:
        process.kill()
        process.communicate()


def run_python(code, **kwargs):
    """Start `python -c code` in a new process with this test session's environment."""
    return subprocess.Popen([sys.executable, '-c', code], env=dict(os.environ), **kwargs)


class DomainPool:
    """Independent graph runs in the background, as many at once as there are domains: a
    run takes a free ROS domain, `function(*args, domain=d)`, and gives it back when done.

    On this project's 2-core machines a lock-step graph leaves much of the CPU idle (its
    nodes mostly wait on each other's messages; start-up and the bag report are single
    processes), so two graphs in two domains take far less than twice one graph's time.
    `submit` returns a concurrent.futures.Future; `close` waits for every run.
    """

    def __init__(self, domains):
        import concurrent.futures
        import queue
        self._free = queue.Queue()
        for domain in domains:
            self._free.put(domain)
        self._executor = concurrent.futures.ThreadPoolExecutor(max_workers=len(domains))

    def submit(self, function, *args, **kwargs):
        def job():
            domain = self._free.get()
            try:
                return function(*args, domain=domain, **kwargs)
            finally:
                self._free.put(domain)
        return self._executor.submit(job)

    def close(self):
        self._executor.shutdown(wait=True, cancel_futures=True)


RUN_EXPERIMENT = REPO / 'scripts' / 'run_experiment.sh'
LIVE_SCRIPT_RUNS = []           # stopped by tests/e2e/conftest.py after each test


class ScriptRun:
    """scripts/run_experiment.sh in the background (its own TMPDIR under `tmp`), stopped
    after the test if still running. `log(node)` reads --out/logs/<node>.log as it is
    written; `quiet=False` keeps the script's progress output."""

    SCRIPT = RUN_EXPERIMENT

    def __init__(self, tmp, *args, domain=None, stop_after_test=True, quiet=True):
        import signal  # noqa: F401  (kill_node)
        self.work = tmp / 'work'
        self.work.mkdir(exist_ok=True)
        args = [str(a) for a in args]
        self.out = pathlib.Path(args[args.index('--out') + 1]) if '--out' in args else None
        env = dict(os.environ, TMPDIR=str(self.work))
        if domain is not None:
            env['ROS_DOMAIN_ID'] = str(domain)
        self.process = subprocess.Popen([str(RUN_EXPERIMENT), *args]
                                        + (['--quiet'] if quiet else []),
                                        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                        text=True, env=env)
        if stop_after_test:
            LIVE_SCRIPT_RUNS.append(self)

    def log(self, node):
        path = self.out / 'logs' / (node + '.log') if self.out is not None else None
        if path is not None and path.exists():
            return path.read_text(errors='replace')
        return ''

    def wait_for(self, node, text, timeout=120.0):
        import time
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.log(node):
                return True
            if self.process.poll() is not None:
                return False
            time.sleep(0.05)
        return False

    def node_processes(self, node):
        """psutil.Process of every process of the run whose command line names `node`."""
        try:
            children = psutil.Process(self.process.pid).children(recursive=True)
        except psutil.NoSuchProcess:
            return []
        out = []
        for child in children:
            try:
                if any(part.endswith('/' + node) or part == node for part in child.cmdline()):
                    out.append(child)
            except psutil.NoSuchProcess:
                continue
        return out

    def kill_node(self, node):
        """SIGKILL the node's process group (what a crash of its whole process tree does)."""
        import signal
        groups = {os.getpgid(p.pid) for p in self.node_processes(node)}
        assert groups, 'no process of %s found' % node
        for group in groups:
            os.killpg(group, signal.SIGKILL)

    def finish(self, timeout=240):
        out, err = self.process.communicate(timeout=timeout)
        return self.process.returncode, out, err


def stop_script_runs():
    """Stop the ScriptRuns a test left running (SIGTERM to the script, which stops its
    nodes), so that no graph outlives its test."""
    while LIVE_SCRIPT_RUNS:
        run = LIVE_SCRIPT_RUNS.pop()
        if run.process.poll() is None:
            run.process.terminate()
            try:
                run.process.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                run.process.kill()


JS_TESTS = REPO / 'tests' / 'js'


def node_script(script, *args, timeout=120):
    """Run tests/js/<script> with node (its packages installed by scripts/setup.sh) and
    return its JSON output; AssertionError with its stderr if it fails."""
    import json
    if not (JS_TESTS / 'node_modules').is_dir():
        raise FileNotFoundError('%s/node_modules missing: run scripts/setup.sh' % JS_TESTS)
    result = subprocess.run(['node', str(JS_TESTS / script), *map(str, args)],
                            capture_output=True, text=True, timeout=timeout, cwd=JS_TESTS)
    assert result.returncode == 0, result.stderr[-4000:]
    return json.loads(result.stdout)


COLOR_STOPS = ((0.0, 0.0, 1.0), (0.0, 1.0, 1.0), (0.0, 1.0, 0.0), (1.0, 1.0, 0.0),
               (1.0, 0.0, 0.0))


def error_ramp(error, span):
    """The viewer's trace colour of a contour error by its definition (docs/visualising.md):
    blue, cyan, green, yellow, red at 0, 1/4, 1/2, 3/4 and 1 of `span`, clipped."""
    x = min(max(error / span, 0.0), 1.0) * 4.0
    i = min(int(x), 3)
    s = x - i
    return tuple(a * (1.0 - s) + b * s for a, b in zip(COLOR_STOPS[i], COLOR_STOPS[i + 1]))
def read_until(process, needle, timeout):
    """The output of `process` (text, stdout=PIPE) line by line until a line holds
    `needle`, the process closes its output or `timeout` s passed; what was read."""
    import selectors
    lines = []
    deadline = time.monotonic() + timeout
    selector = selectors.DefaultSelector()
    selector.register(process.stdout, selectors.EVENT_READ)
    try:
        while time.monotonic() < deadline:
            if not selector.select(timeout=max(0.0, deadline - time.monotonic())):
                continue
            line = process.stdout.readline()
            if not line:
                break
            lines.append(line)
            if needle in line:
                break
    finally:
        selector.close()
    return ''.join(lines)


# -- one servo axis of Fig. 8 as transfer functions, built from the block diagram alone ----
# (polynomial (num, den) pairs in s, highest power first: an independent check of
# ompr_kinematics.core.servo_model and ompr_contour_ctrl.core.stability)

LEG_LOAD_MASS = 250.0     # kg, a typical leg-space M_q(i, i) of the default robot


def servo_axis(model, name):
    """(servo constants, rigid load, viscous friction) of one axis of a RobotModel alone:
    a leg carries LEG_LOAD_MASS, a head its own load inertia."""
    c = model.servo_by_name(name)
    load = LEG_LOAD_MASS if name.startswith('ups') else c.load_inertia
    return c, load, c.viscous_friction


def tf_series(*tfs):
    """The product of transfer functions (num, den)."""
    import numpy as np
    num, den = np.array([1.0]), np.array([1.0])
    for n, d in tfs:
        num, den = np.polymul(num, n), np.polymul(den, d)
    return num, den


def tf_feedback(forward, back=((1.0,), (1.0,))):
    """forward / (1 + forward * back), negative feedback (unity by default)."""
    import numpy as np
    fn, fd = forward
    bn, bd = back
    return np.polymul(fn, bd), np.polyadd(np.polymul(fd, bd), np.polymul(fn, bn))


def servo_blocks(c, mass, viscous):
    """The blocks G1..G6 and Ke of Fig. 8 for servo constants c driving a rigid load of
    `mass` (kg or kg m^2, at the axis) with viscous friction `viscous`; G5 is current ->
    axis speed with the motor's reflected inertia and damping eta J n^2, eta B_1 n^2."""
    import numpy as np
    n = c.transmission
    M = c.efficiency * c.J * n * n + mass
    B = c.efficiency * c.B_1 * n * n + viscous
    return dict(
        G1=(np.array([c.K_pv * c.tau_v, c.K_pv]), np.array([c.tau_v, 0.0])),
        G2=(np.array([c.K_pl * c.tau_l, c.K_pl]), np.array([c.tau_l, 0.0])),
        G3=(np.array([c.K_w]), np.array([c.T_w, 1.0])),
        G4=(np.array([1.0]), np.array([c.L, c.R])),
        G5=(np.array([c.efficiency * n * c.K_T]), np.array([M, B])),
        G6=(np.array([c.K_h]), np.array([c.T_h, 1.0])),
        Ke=(np.array([c.K_e * n]), np.array([1.0])))


def servo_loops(c, mass, viscous):
    """(closed loop q/r, open position loop, open speed loop, open current loop) of the
    nested loops of Fig. 8 (servo_blocks)."""
    import numpy as np
    g = servo_blocks(c, mass, viscous)
    armature = tf_feedback(g['G4'], tf_series(g['G5'], g['Ke']))          # u_a -> i, back EMF
    current_open = tf_series(g['G2'], g['G3'], armature, g['G6'])          # e_i -> i_f
    current = tf_feedback(tf_series(g['G2'], g['G3'], armature), g['G6'])  # i_c -> i
    speed_open = tf_series(g['G1'], current, g['G5'])                      # e_v -> v
    integrator = (np.array([1.0]), np.array([1.0, 0.0]))
    position_open = tf_series((np.array([c.K_p]), np.array([1.0])), tf_feedback(speed_open),
                              integrator)
    return tf_feedback(position_open), position_open, speed_open, current_open
