"""Fixtures shared by every test folder."""

from pathlib import Path

import pytest

from backend.logs.datasets import BREEZY_EXP1, INTEL_LOG, dataset_path


@pytest.fixture(scope="session")
def intel_log() -> Path:
    """The Intel Research Lab CARMEN log, read in place (a missing file fails the test)."""
    return dataset_path(INTEL_LOG)


@pytest.fixture(scope="session")
def breezy_exp1() -> Path:
    """BreezySLAM's exp1.dat rover log, read in place (a missing file fails the test)."""
    return dataset_path(BREEZY_EXP1)
