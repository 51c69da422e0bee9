import logging
from pathlib import Path
from typing import Any

import pytest
import uvicorn

from backend.cli import build_parser, main, serve


@pytest.fixture
def started(monkeypatch: pytest.MonkeyPatch) -> dict[str, Any]:
    """What `serve` would hand to uvicorn and to logging, without serving."""
    calls: dict[str, Any] = {}
    monkeypatch.setattr(uvicorn, "run", lambda app, **kwargs: calls.update(uvicorn=kwargs))
    monkeypatch.setattr(logging, "basicConfig", lambda **kwargs: calls.update(logging=kwargs))
    return calls


def test_serve_logs_one_line_per_record_at_info_by_default(
    tmp_path: Path, started: dict[str, Any]
) -> None:
    assert main(["serve", "--data-dir", str(tmp_path / "data")]) == 0
    assert started["logging"]["level"] == "INFO"
    assert all(field in started["logging"]["format"] for field in ("asctime", "levelname", "name"))
    # uvicorn gets no logging configuration of its own: its records use the one above.
    assert started["uvicorn"]["log_config"] is None
    assert started["uvicorn"]["log_level"] == "info"


def test_the_log_level_is_chosen_on_the_command_line(
    tmp_path: Path, started: dict[str, Any]
) -> None:
    assert main(["serve", "--data-dir", str(tmp_path / "data"), "--log-level", "debug"]) == 0
    assert started["logging"]["level"] == "DEBUG"
    assert started["uvicorn"]["log_level"] == "debug"


def test_an_unknown_log_level_is_refused() -> None:
    with pytest.raises(SystemExit):
        build_parser().parse_args(["serve", "--log-level", "chatty"])
    assert "debug" in serve.LOG_LEVELS


def test_the_idle_pause_is_set_on_the_command_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    served: list[Any] = []
    monkeypatch.setattr(uvicorn, "run", lambda app, **kwargs: served.append(app))
    monkeypatch.setattr(logging, "basicConfig", lambda **kwargs: None)
    assert main(["serve", "--data-dir", str(tmp_path / "data"), "--idle-pause-s", "30"]) == 0
    assert served[0].state.settings.idle_pause_s == 30.0
    assert main(["serve", "--data-dir", str(tmp_path / "data"), "--idle-pause-s", "0"]) == 0
    assert served[1].state.settings.idle_pause_s == 0.0  # never
    assert main(["serve", "--data-dir", str(tmp_path / "data")]) == 0
    assert served[2].state.settings.idle_pause_s == 600.0  # ten minutes by default
    assert main(["serve", "--data-dir", str(tmp_path / "data"), "--idle-pause-s", "-5"]) == 2
