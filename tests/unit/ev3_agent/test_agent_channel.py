"""The agent's channel: telemetry numbering and the replay buffer (the rest runs over TCP in
tests/integration/test_ev3_link.py)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

AGENT_DIR = Path(__file__).resolve().parents[3] / "ev3_agent"
if str(AGENT_DIR) not in sys.path:
    sys.path.insert(0, str(AGENT_DIR))
import agent_channel  # noqa: E402


def test_telemetry_log_numbers_keeps_and_replays_in_order() -> None:
    log = agent_channel.TelemetryLog(capacity=3)
    assert log.oldest_aseq() == 1 and log.since(0) == []
    lines = [log.record({"type": "odom", "counts": [i, i]}) for i in range(5)]
    assert [json.loads(x)["aseq"] for x in lines] == [1, 2, 3, 4, 5]
    assert log.last_aseq == 5
    assert log.oldest_aseq() == 3  # bounded: 1 and 2 are gone
    assert log.since(3) == lines[3:]
    assert log.since(0) == lines[2:]
    assert log.since(5) == []
