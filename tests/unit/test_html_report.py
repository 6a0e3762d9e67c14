"""The HTML report's pure parts: the min/max reduction keeps every bucket's extremes (a
loop over the buckets says which), the magnification steps, and a report whose embedded
figure data is strict JSON and whose tables hold the run's metrics (the browser test is
tests/e2e/test_viewers.py)."""

import json
import re

import numpy as np
import pytest

from ompr_experiments.core import html_report


def test_envelope_keeps_each_buckets_minimum_and_maximum():
    rng = np.random.default_rng(5)
    y = rng.normal(size=10_007)
    y[[17, 4000, 9999]] = [40.0, -35.0, 12.0]              # spikes
    y[6000:6010] = np.nan                                  # a gap
    t = np.arange(y.size) * 1e-3
    tt, yy = html_report.envelope(t, y, buckets=500)
    assert tt.size <= 1000 and np.all(np.diff(tt) > 0)
    size = -(-y.size // 500)
    kept = set(np.round(tt / 1e-3).astype(int).tolist())
    for start in range(0, y.size, size):
        chunk = y[start:start + size]
        if np.isfinite(chunk).any():
            assert start + int(np.nanargmax(chunk)) in kept
            assert start + int(np.nanargmin(chunk)) in kept
    assert {17, 4000, 9999} <= kept
    assert np.nanmax(yy) == 40.0 and np.nanmin(yy) == -35.0
    short_t, short_y = html_report.envelope(t[:50], y[:50], buckets=500)
    assert np.array_equal(short_y, y[:50])                   # short traces as they are


@pytest.mark.parametrize('extent, error, gain', [(0.4, 2e-4, 100.0), (0.7, 3e-5, 1000.0),
                                                 (0.4, 1e-5, 2000.0), (0.4, 4e-5, 500.0),
                                                 (1.0, 0.0, 1.0)])
def test_magnification_is_a_1_2_5_step_below_five_percent(extent, error, gain):
    assert html_report.nice_gain(extent, error) == gain
    if error:
        assert gain * error <= 0.05 * extent * (1 + 1e-12)


def test_report_tables_and_strict_json(tmp_path):
    from ompr_experiments.cli.batch import batch_parameters
    from ompr_experiments.core import metrics
    from ompr_experiments.core.batch import run_batch_parameters
    runs = []
    for strategy, passes in (('pid', None), ('ccc', 2)):
        params = batch_parameters('arc', strategy, str(tmp_path / strategy), duration=0.4,
                                  passes=passes, seed=1)
        runs.append(run_batch_parameters(params))
    entries = [metrics.run_metrics(run, 'bag_%d' % i) for i, run in enumerate(runs)]
    page, figures = html_report.build_report(runs, entries, plotly=('/* plotly */', '0'))
    assert [(f['kind'], f['traces']) for f in figures] == [
        ('contour', 2), ('velocity', 4), ('forces', 6), ('xy', 3)]
    data = re.search(r'<script type="application/json" id="ompr-figures">(.*?)</script>',
                     page, re.S).group(1)
    # strict JSON: NaN or Infinity would raise (a gap is null)
    decoded = json.loads(data.replace('<\\/', '</'), parse_constant=lambda c: 1 / 0)
    assert [f['id'] for f in decoded] == [f['id'] for f in figures]
    for entry in entries:                       # the results table holds each run's figure
        assert '%.4f' % entry['max_contour_error_mm'] in page
    assert 'arc / ccc: per pass' in page and page.count('<tr><td>') >= 2 + 2
