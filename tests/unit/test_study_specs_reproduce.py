"""The shipped study specs reproduce the numbers of the studies they replaced (the former
benchmarks/robustness_study.py loop, whose figures are in docs/data/robustness.json):
the same cells give the same figures. Cells of the open line (single pass: figures over
the whole run) and the loop margins of the arc, run here through the worker's own entry
point (cell_run.run_cell) without a cluster."""

import json

import pytest

from support import REPO

from ompr_experiments.study.cell_run import run_cell
from ompr_experiments.study.cells import expand
from ompr_experiments.study.engine import task_of
from ompr_experiments.study.spec import load_spec

RECORDED = json.loads((REPO / 'docs' / 'data' / 'robustness.json').read_text())


def run(spec, **values):
    cells = [c for c in expand(spec) if all(c.values.get(k) == v for k, v in values.items())]
    assert len(cells) == 1, values
    row = run_cell(task_of(spec, cells[0], '/nonexistent'))
    assert row['status'] == 'ok', row['error']
    return row


@pytest.mark.parametrize('case, strategy', [('nominal', 'pid'), ('noise', 'ccc'),
                                            ('latency 5 ms', 'ff_ccc')])
def test_robustness_spec_cells_give_the_recorded_line_figures(case, strategy):
    row = run(load_spec('robustness'), case=case, path='line', strategy=strategy)
    assert row['max_contour_error_mm'] * 1e3 == pytest.approx(
        RECORDED['cases'][case]['line/%s' % strategy], rel=1e-9)


def test_robustness_spec_margins_with_latency_are_the_recorded_ones():
    row = run(load_spec('robustness'), case='latency 5 ms', path='arc', strategy='ff_ccc')
    recorded = RECORDED['margins']['5']['ff_ccc']
    assert row['margin.gain_margin'] == pytest.approx(recorded['gain_margin'], rel=1e-9)
    assert row['margin.phase_margin_deg'] == pytest.approx(recorded['phase_margin_deg'],
                                                           rel=1e-9)
    assert row['margin.spectral_radius'] == pytest.approx(recorded['spectral_radius'],
                                                          rel=1e-9)
