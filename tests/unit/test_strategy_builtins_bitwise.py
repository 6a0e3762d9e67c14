"""The paper's strategies on the strategy interface give bit-identical tool poses to the
code before it (ac632bc, the kernel-only ContourController): sha256 of the tool position
and rotation (float64) of short batch runs of pid, ccc, ff_ccc on the line and the arc and
of a 2-pass ff_ccc_ilc arc, recorded with that code on this machine kind, on the compiled
path and on the numpy path (OMPR_DISABLE_JIT=1, in a subprocess). The same holds for the
paper matrix's 9 full runs and a full 2-pass ILC arc on both paths (recorded once,
docs/strategies.md); a CPU with other floating-point features may differ in the last bit.
"""

import hashlib
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from ompr_kinematics.core.jit import HAVE_JIT

LINE = {'line.end_x': -0.35 + 0.035, 'duration': 1.0}
ARC = {'arc.sweep': 2 * math.pi / 20, 'duration': 1.0, 'time_scaling': 'smooth',
       'ramp_time': 0.25}
CASES = ([('line', s, LINE, None) for s in ('pid', 'ccc', 'ff_ccc')]
         + [('arc', s, ARC, None) for s in ('pid', 'ccc', 'ff_ccc')]
         + [('arc', 'ff_ccc_ilc', {'arc.sweep': 2 * math.pi / 10, 'duration': 2.0,
                                   'passes': 2}, None)])

# sha256 of the poses at ac632bc (compiled kernels)
BEFORE_JIT = {
    'line_pid':
        '9a311c0b8e22128cfe833ba12cf6d0db82ea7f00fc041400d07dcdabad611340',
    'line_ccc':
        'b342e575823b3a9f43ea049915f1fb2e2b716720d6c6005e8e950318d4958cef',
    'line_ff_ccc':
        '73fb3fbb87af675368582dc87c386f40dd052261d1994d5fb2a6ee92bd34314f',
    'arc_pid':
        '570228ea8ac1a18d13e1c715ccd0e4a64ab6a06f532636db97b51ad8ec26ec1f',
    'arc_ccc':
        'cf62eb6c200dce5f4f7ac27c54d2e1355467c20df65910b0967f6aace45f26fb',
    'arc_ff_ccc':
        '086c75479f563cca3e8ac915c44a4cfc87a188b9b512a46c3718f25851ebd157',
    'arc_ff_ccc_ilc':
        '912ed666313589d5fdeec13e340a65e92287ac36b47a8ff41d1dab4ee9d04514',
}

# the same with OMPR_DISABLE_JIT=1 (the numpy reference paths)
BEFORE_NUMPY = {
    'line_pid':
        '8265c257e5e2ac4d37e77609e85003432c50ad27a4f1c1635bea4750a9281cbf',
    'line_ccc':
        '954e2eac1bd02ef9880ab9eabb3763997f84cef8809a20c59b977a750680d37c',
    'line_ff_ccc':
        '5567a311b65eea318f1d6a317f102e49050d0a26336539a7bb8c2880eb20bd6f',
    'arc_pid':
        '8323de19d78daa86aa6c32d9ee13c59d6f09b37bdc42e91ac68be5f18db95c48',
    'arc_ccc':
        'a1fa4a8a45dd516b9acab306c0a11b1910f2911e2c8f964bd126dacea34ea1dd',
    'arc_ff_ccc':
        'b781947f38614e8c290ac4a63518be19d14077f62976f8d1e1fcb5a6c796554c',
    'arc_ff_ccc_ilc':
        'cad913b6a783d3c81cd95c7759d0729d72ff06b6ba685faeedd4520f188e105e',
}


def pose_hashes():
    from ompr_experiments.core.batch import run_batch_parameters
    out = {}
    for path, strategy, planner, _ in CASES:
        data, extras = run_batch_parameters(
            {'trajectory_planner': dict(path=path, **planner),
             'contour_controller': {'strategy': strategy}}, full=True)
        K = data.tool_position.shape[0]
        pose = np.ascontiguousarray(np.hstack([data.tool_position,
                                               extras['tool_rotation'].reshape(K, 9)]))
        out['%s_%s' % (path, strategy)] = hashlib.sha256(pose.tobytes()).hexdigest()
    return out


@pytest.mark.skipif(not HAVE_JIT, reason='numba is not installed')
def test_compiled_path_poses_are_bit_identical_to_before_the_interface():
    assert pose_hashes() == BEFORE_JIT


def test_numpy_path_poses_are_bit_identical_to_before_the_interface():
    code = ('import json, sys; sys.path.insert(0, %r); import %s as t; '
            'print(json.dumps(t.pose_hashes()))' % (os.path.dirname(__file__),
                                                    os.path.splitext(os.path.basename(
                                                        __file__))[0]))
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=600, env=dict(os.environ, OMPR_DISABLE_JIT='1'))
    assert result.returncode == 0, result.stderr[-2000:]
    assert json.loads(result.stdout.strip().splitlines()[-1]) == BEFORE_NUMPY
