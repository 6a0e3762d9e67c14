"""Signals from the first moment of a node process: SIGINT and SIGTERM end it promptly and
without a traceback, whether it is importing (numpy, numba's compiled kernels, rclpy),
constructing its node, waiting for its inputs or running.

    # <pkg>/executables.py, named by setup.py's console_scripts
    from ompr_kinematics.ros.startup import run

    def servo_plant():
        return run('ompr_sim_plant.nodes.servo_plant')

`run` installs the handlers before it imports the node module, then calls its main().
A signal raises `Interrupted` (a KeyboardInterrupt) in the main thread wherever it is:
in an import, in a long callback (a controller building its compiled kernels for a new
joint reference, the solver solving a long path) or in the spin loop, so every clean-stop
path that handles Ctrl-C handles it; rclpy's own handler, installed by rclpy.init and
chaining to this one, shuts the context down as well. Only the first signal raises (a
second one during the clean-up waits); where Python swallows the exception (a weakref
callback of the import machinery) the signal is sent again. Handlers are installed even
where the parent left SIGINT ignored (a background job of a non-interactive shell, as
scripts start their nodes), which would otherwise make the node deaf to SIGINT until
rclpy.init.

Exit status (`exit_status`): 0 after SIGINT (Ctrl-C: the user's stop), 143 = 128 +
SIGTERM after SIGTERM (terminated: the run was stopped from outside, which a supervisor
or run script must not take for a completed run), unless the node had already decided a
non-zero status (a fault: 1, a configuration error: 2).

Standard library only: it runs before anything heavy is imported.
"""

import importlib
import os
import signal
import sys
import threading

__all__ = ['Interrupted', 'install', 'uninstall', 'note', 'received', 'exit_status', 'run']

_HANDLED = (signal.SIGINT, signal.SIGTERM)
# installed: the handlers install() replaced; received: the first signal; raised: whether
# its Interrupted is on its way (later signals only wait); hook: the previous
# sys.unraisablehook
_state = {'installed': False, 'received': None, 'raised': False, 'hook': None}


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived; `signum` says which."""

    def __init__(self, signum):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _handler(signum, _frame):
    if _state['raised']:
        return                      # already stopping: let the clean-up finish
    if _state['received'] is None:
        _state['received'] = signum
    _state['raised'] = True
    raise Interrupted(_state['received'])


def _unraisable(unraisable):
    """sys.unraisablehook: an Interrupted raised where Python swallows exceptions (a
    weakref callback of the import machinery, a __del__) is not lost: the signal is sent
    once more, from a thread, so that the handler raises again in the main flow."""
    if not isinstance(unraisable.exc_value, Interrupted):
        _state['hook'](unraisable)
        return
    _state['raised'] = False
    timer = threading.Timer(0.01, os.kill, (os.getpid(), unraisable.exc_value.signum))
    timer.daemon = True
    timer.start()


def install():
    """Install the SIGINT / SIGTERM handlers; True if this call installed them (False when
    they already were, or off the main thread, where Python allows no handler)."""
    if _state['installed'] is not False or threading.current_thread() is not \
            threading.main_thread():
        return False
    _state['installed'] = {signum: signal.getsignal(signum) for signum in _HANDLED}
    for signum in _HANDLED:
        signal.signal(signum, _handler)
    _state.update(received=None, raised=False, hook=sys.unraisablehook)
    sys.unraisablehook = _unraisable
    return True


def uninstall():
    """Put back the handlers install() replaced (a process that goes on: a test)."""
    previous = _state['installed']
    if previous is not False:
        for signum, handler in previous.items():
            signal.signal(signum, handler if handler is not None else signal.SIG_DFL)
        sys.unraisablehook = _state['hook']
        _state['installed'] = False


def note(signum):
    """Record that `signum` stops the process, for a node with handlers of its own (the
    recorder): run() then gives its exit status and the prompt exit."""
    if _state['received'] is None:
        _state['received'] = signum


def received():
    """The first of SIGINT / SIGTERM that arrived since install(), or None."""
    return _state['received']


def exit_status(signum, status=0):
    """The process exit status after `signum` ended a node whose own status is `status`:
    a non-zero status stays; else 0 for SIGINT, 128 + signum for SIGTERM."""
    if status:
        return status
    return 0 if signum in (None, signal.SIGINT) else 128 + int(signum)


def run(module, function='main'):
    """Console-script entry of a node: handlers first, then import `module` and return
    its `function()`'s status (adjusted by exit_status when a signal ended it)."""
    install()
    try:
        status = getattr(importlib.import_module(module), function)()
    except BaseException:
        # the signal may come out as another exception: an import of a C extension turns
        # it into "ImportError: initialization failed"
        if received() is None:
            raise
        status = 0
    status = exit_status(received(), status or 0)
    if received() is not None:
        # stopped by a signal, the node cleaned up (bag closed, entities destroyed): skip
        # the interpreter's teardown of numba, LLVM and Fast DDS (0.3-0.6 s on a busy
        # machine) so that the process ends promptly
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)
    return status


if __name__ == '__main__':          # python -m ompr_kinematics.ros.startup MODULE
    sys.exit(run(sys.argv.pop(1)))
