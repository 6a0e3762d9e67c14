"""`run_paper_experiments.sh --strategies`: the run plan takes the matrix's strategies by
default, every registered one but the learning strategy with `all`, or a list whose
unknown names are refused (exit 2 of the plan command, naming the strategy)."""

import subprocess
import sys

import pytest

from ompr_contour_ctrl.core.strategies import strategy_names
from ompr_experiments.paper import default_config_file, load_paper_config, plan_strategies


def test_default_all_and_a_list():
    config = load_paper_config(default_config_file())
    assert plan_strategies(None, config) == ['pid', 'ccc', 'ff_ccc']
    everything = plan_strategies('all', config)
    assert everything == [s for s in strategy_names() if s != 'ff_ccc_ilc']
    assert {'vgcc', 'ecc', 'mpcc'} <= set(everything)
    assert plan_strategies('pid,mpcc', config) == ['pid', 'mpcc']
    with pytest.raises(ValueError, match="unknown strategy 'bogus'"):
        plan_strategies('pid,bogus', config)


def test_the_plan_command_refuses_an_unknown_strategy(tmp_path):
    result = subprocess.run([sys.executable, '-m', 'ompr_experiments.paper', 'plan',
                             '--params-dir', str(tmp_path), '--strategies', 'pid,bogus'],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "unknown strategy 'bogus'" in result.stderr
    result = subprocess.run([sys.executable, '-m', 'ompr_experiments.paper', 'plan',
                             '--params-dir', str(tmp_path), '--strategies', 'all'],
                            capture_output=True, text=True, timeout=120)
    runs = [line.split()[:2] for line in result.stdout.splitlines()]
    assert ['spiral', 'mpcc'] in runs and ['arc', 'vgcc'] in runs
