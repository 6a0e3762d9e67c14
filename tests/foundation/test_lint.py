"""The linter is part of the test command: `ruff check` over the repository (its rules in
pyproject.toml [tool.ruff]) has no finding."""

import shutil
import subprocess
import sys
from pathlib import Path

from support import REPO


def _ruff():
    beside = Path(sys.executable).with_name('ruff')       # the venv's pinned ruff
    return str(beside) if beside.exists() else shutil.which('ruff')


def test_ruff_finds_nothing():
    ruff = _ruff()
    assert ruff, 'ruff is not installed: scripts/setup.sh installs the pinned version'
    result = subprocess.run([ruff, 'check', '--no-cache', '--output-format', 'concise', '.'],
                            cwd=REPO, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr


def test_ruff_reads_the_project_rules(tmp_path):
    """A finding the rules select (an unused import) fails: the check is not vacuous."""
    ruff = _ruff()
    bad = tmp_path / 'bad.py'
    bad.write_text('import os\n')
    result = subprocess.run([ruff, 'check', '--no-cache', '--config',
                             str(REPO / 'pyproject.toml'), str(bad)],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 1 and 'F401' in result.stdout, result.stdout
