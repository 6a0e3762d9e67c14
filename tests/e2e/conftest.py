"""Fixtures of the end-to-end tests (the shared ones are in tests/conftest.py)."""

import pytest

from support import stop_script_runs


@pytest.fixture(autouse=True)
def _stop_left_runs():
    """A test that fails while its scripts/run_experiment.sh run is going stops the run."""
    yield
    stop_script_runs()
