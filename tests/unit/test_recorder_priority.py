"""The recorder's lower scheduling priority (nodes/recorder.py lower_priority): every thread
of the process, also those already running, gets at least the niceness asked for; in a
child process, so that the test session keeps its own priority."""

import subprocess
import sys

import pytest

CHILD = r'''
import os, threading, time
from ompr_experiments.nodes.recorder import lower_priority
started = threading.Event()
def worker():
    started.set()
    time.sleep(5)
for _ in range(3):
    threading.Thread(target=worker, daemon=True).start()
started.wait()
before = {int(t): os.getpriority(os.PRIO_PROCESS, int(t)) for t in os.listdir('/proc/self/task')}
changed = lower_priority(7)
after = {int(t): os.getpriority(os.PRIO_PROCESS, int(t)) for t in os.listdir('/proc/self/task')}
late = []
t = threading.Thread(target=lambda: late.append(os.getpriority(os.PRIO_PROCESS, 0)))
t.start(); t.join()
again = lower_priority(7)
print(len(before), changed, min(after.values()), late[0], again)
'''


@pytest.mark.skipif(not sys.platform.startswith('linux'), reason='per-thread niceness: Linux')
def test_lower_priority_renices_every_thread_once():
    out = subprocess.run([sys.executable, '-c', CHILD], capture_output=True, text=True,
                         timeout=60, check=True).stdout.split()
    threads, changed, lowest, late, again = map(int, out)
    assert threads >= 4 and changed == threads       # the main thread and the 3 workers
    assert lowest == 7 and late == 7                 # threads started later inherit it
    assert again == 0                                # already there: nothing to change
