"""Fixtures shared by every test folder."""

from pathlib import Path

import pytest

from backend.logs.datasets import BREEZY_EXP1, INTEL_LOG, dataset_path


def _dataset_or_skip(name: str) -> Path:
    """A shared dataset's path; without the file the test is skipped, saying where to put it.

    A fresh clone has no ``../shared/datasets`` (the logs' licences are not ours, so they
    are never copied into the repository); every other test still runs.
    """
    try:
        return dataset_path(name)
    except FileNotFoundError as missing:
        pytest.skip(str(missing))


@pytest.fixture(scope="session")
def intel_log() -> Path:
    """The Intel Research Lab CARMEN log, read in place."""
    return _dataset_or_skip(INTEL_LOG)


@pytest.fixture(scope="session")
def breezy_exp1() -> Path:
    """BreezySLAM's exp1.dat rover log, read in place."""
    return _dataset_or_skip(BREEZY_EXP1)
