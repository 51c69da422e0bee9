from pathlib import Path

import numpy as np
import pytest

from backend.links.base import LinkError
from backend.links.replay_link import ReplayLink
from backend.links.sim_link import open_sim_link
from backend.logs.base import LogHeader
from backend.logs.jsonl import LogWriter
from backend.logs.open_log import open_log
from backend.sim.world import load_world

ARENA = Path(__file__).resolve().parents[3] / "sim_worlds" / "arena.yaml"


def record(path: Path, steps: int) -> list:
    link = open_sim_link(load_world(ARENA), seed=4)
    observations = []
    with path.open("w") as stream:
        writer = LogWriter(stream, LogHeader(link.sensor, link.robot, {"source": "sim"}))
        for _ in range(steps):
            observation = link.scan()
            writer.write(observation)
            observations.append(observation)
            link.move(0.03)
    return observations


def test_replays_the_logged_steps_then_runs_out(tmp_path: Path) -> None:
    recorded = record(tmp_path / "run.jsonl", 3)
    link = ReplayLink(open_log(tmp_path / "run.jsonl"))
    assert link.sensor.beam_count == 36 and link.robot.radius_m == pytest.approx(0.07)
    for expected in recorded:
        got = link.scan()
        link.move(1.0)  # ignored: the log decides where the robot goes
        link.rotate(1.0)
        assert got.t == pytest.approx(expected.t)
        np.testing.assert_allclose(got.odom, expected.odom, atol=1e-6)
        np.testing.assert_allclose(got.ranges_m, expected.ranges_m, atol=1e-6)
        assert got.truth is not None
    with pytest.raises(LinkError, match="no more steps"):
        link.scan()
    link.stop()
    link.close()
