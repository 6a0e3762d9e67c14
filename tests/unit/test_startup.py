"""ompr_kinematics.ros.startup in this process: a signal raises Interrupted (a
KeyboardInterrupt) once, later ones are only recorded; one swallowed where Python ignores
exceptions (a weakref callback) comes again; the exit status rule; uninstall puts the
previous handlers back."""

import os
import signal
import sys
import time
import weakref

import pytest

from ompr_kinematics.ros import startup


@pytest.fixture
def installed():
    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    hook = sys.unraisablehook
    assert startup.install()
    assert not startup.install()                  # idempotent
    try:
        yield
    finally:
        startup.uninstall()
    assert {s: signal.getsignal(s) for s in previous} == previous
    assert sys.unraisablehook is hook


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_the_first_signal_raises_the_next_is_recorded(installed, signum):
    with pytest.raises(KeyboardInterrupt) as caught:
        os.kill(os.getpid(), signum)         # the handler runs at the next bytecode
    assert isinstance(caught.value, startup.Interrupted) and caught.value.signum == signum
    os.kill(os.getpid(), signal.SIGINT)     # while stopping: no second exception
    assert startup.received() == signum


def test_an_interrupt_swallowed_in_a_weakref_callback_comes_again(installed):
    class Thing:
        pass
    thing = Thing()

    def callback(_):
        os.kill(os.getpid(), signal.SIGINT)
        sum(range(1000))                 # the handler runs here: Python ignores its raise
    ref = weakref.ref(thing, callback)
    with pytest.raises(startup.Interrupted):
        del thing
        assert ref() is None
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            time.sleep(0.01)             # the signal comes again: raised here
    assert startup.received() == signal.SIGINT


def test_exit_status():
    assert startup.exit_status(None) == 0
    assert startup.exit_status(signal.SIGINT) == 0
    assert startup.exit_status(signal.SIGTERM) == 143
    assert startup.exit_status(signal.SIGTERM, 1) == 1        # the node's own failure stays
    assert startup.exit_status(signal.SIGINT, 2) == 2
