"""Where the shared laser logs are looked for, and what a missing one says."""

from pathlib import Path

import pytest

from backend.logs.datasets import INTEL_LOG, dataset_path, datasets_dir


def test_the_environment_variable_names_the_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / INTEL_LOG).write_bytes(b"")
    monkeypatch.setenv("EV3SLAM_DATASETS", str(tmp_path))
    assert datasets_dir() == tmp_path
    assert dataset_path(INTEL_LOG) == tmp_path / INTEL_LOG


def test_without_it_the_folder_is_shared_beside_the_checkout(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv("EV3SLAM_DATASETS", raising=False)
    checkout = Path(__file__).resolve().parents[3]
    assert datasets_dir() == checkout.parent / "shared" / "datasets"


def test_a_missing_log_says_where_to_put_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("EV3SLAM_DATASETS", str(tmp_path))
    with pytest.raises(FileNotFoundError) as missing:
        dataset_path(INTEL_LOG)
    message = str(missing.value)
    assert str(tmp_path / INTEL_LOG) in message
    assert "../shared/datasets" in message and "EV3SLAM_DATASETS" in message
    assert "\n" not in message  # one line in pytest's skip summary


def test_a_test_that_needs_a_missing_log_is_skipped(
    pytester: pytest.Pytester, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The shared fixtures skip (not error) without the logs: a fresh clone passes."""
    monkeypatch.setenv("EV3SLAM_DATASETS", str(tmp_path / "nowhere"))
    conftest = Path(__file__).resolve().parents[2] / "conftest.py"
    pytester.makeconftest(conftest.read_text(encoding="utf-8"))
    pytester.makepyfile(
        test_needs_intel="""
        def test_it(intel_log):
            assert intel_log.is_file()
        """
    )
    result = pytester.runpytest("-rs", "-p", "no:cacheprovider")
    result.assert_outcomes(skipped=1)
    result.stdout.fnmatch_lines(["*intel-corrected.log.gz not found at*EV3SLAM_DATASETS*"])
