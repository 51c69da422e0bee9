import json
import sqlite3
from pathlib import Path

import pytest

from backend.service.session_state import SessionState
from backend.service.storage import SessionRecord, Storage

ACTIVE = {"created", "running", "paused", "disconnected"}


def test_the_states_are_the_strings_the_api_and_the_database_hold() -> None:
    assert [str(state) for state in SessionState] == [
        "created",
        "running",
        "paused",
        "finished",
        "disconnected",
        "failed",
    ]
    assert json.dumps({"state": SessionState.RUNNING}) == '{"state": "running"}'
    assert f"the session is {SessionState.PAUSED}" == "the session is paused"
    assert SessionState("disconnected") is SessionState.DISCONNECTED
    with pytest.raises(ValueError):
        SessionState("sleeping")


@pytest.mark.parametrize("state", list(SessionState))
def test_a_run_goes_on_from_active_states_only(state: SessionState) -> None:
    assert state.active == (state in ACTIVE)


@pytest.mark.parametrize("state", list(SessionState))
def test_start_and_step_leave_every_active_state_but_running(state: SessionState) -> None:
    assert state.can_start == (state in {"created", "paused", "disconnected"})


def test_storage_writes_plain_strings_and_reads_states_back(tmp_path: Path) -> None:
    storage = Storage(tmp_path)
    storage.add_session(
        SessionRecord("a" * 32, "arena", None, {}, SessionState.CREATED, 0, {}, None, None, 1, 1)
    )
    storage.update_session("a" * 32, state=SessionState.DISCONNECTED)
    record = storage.get_session("a" * 32)
    assert record is not None and record.state is SessionState.DISCONNECTED
    storage.close()
    raw = sqlite3.connect(tmp_path / "ev3slam.sqlite3").execute("SELECT state FROM sessions")
    assert raw.fetchone() == ("disconnected",)
