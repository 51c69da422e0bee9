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


@pytest.fixture(autouse=True)
def _small_disk_reserve(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every data directory keeps a reserve file of real blocks for a full disk
    (backend.service.disk_space); hundreds of test data directories need not hold 8 MB
    each. The disk-full tests set the real size back."""
    from backend.service import disk_space

    monkeypatch.setattr(disk_space, "RESERVE_BYTES", 64 * 1024)
