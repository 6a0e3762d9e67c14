"""A profile's table beside the ideal's and the paper's (core.profile_results): the rows,
the ratio to the paper, and the velocity definition named closest to the paper's."""

import math

from ompr_experiments.core import profile_results as pr
from ompr_experiments.core.velocity_metrics import DEFINITIONS

PAPER = {'max_contour_error_mm': {'arc': {'pid': 0.2, 'ff_ccc': 0.02}},
         'max_velocity_error_x_mm_s': {'arc': {'pid': 0.05, 'ff_ccc': 0.01}},
         'max_velocity_error_y_mm_s': {'arc': {'pid': 0.05, 'ff_ccc': 0.01}}}


def _entry(strategy, contour, scale):
    """A run whose velocity errors are `scale` x the paper's under 'encoder_interval' and
    10 x under every other definition."""
    theirs = PAPER['max_velocity_error_x_mm_s']['arc'][strategy]
    return {'path': 'arc', 'strategy': strategy, 'max_contour_error_mm': contour,
            'encoder_max_contour_error_mm': contour / 2,
            'velocity_errors_mm_s': {name: [theirs * (scale if name == 'encoder_interval'
                                                      else 10.0)] * 2
                                     for name in DEFINITIONS}}


def test_the_table_and_the_closest_definition():
    runs = [_entry('ff_ccc', 0.025, 2.0), _entry('pid', 0.22, 0.5)]
    ideal = [_entry('pid', 0.21, 10.0), _entry('ff_ccc', 0.003, 10.0)]
    best, misfit, every = pr.best_velocity_definition(runs, PAPER)
    assert best == 'encoder_interval'
    assert misfit == math.log(2.0)                     # |log 2| and |log 0.5| alike
    assert every['true_period'] == math.log(10.0)
    text = pr.markdown('prototype', runs, ideal, PAPER)
    lines = text.splitlines()
    pid = lines.index('| arc | pid | 0.2200 | 0.2100 | 0.200 | 1.10 | 0.1100 / 0.1050 |')
    ff = lines.index('| arc | ff_ccc | 0.0250 | 0.0030 | 0.020 | 1.25 | 0.0125 / 0.0015 |')
    assert pid < ff                                    # the paper's order of strategies
    assert 'Closest to the paper (prototype): `encoder_interval`' in text
