"""Closed loop: frontier exploration with SLAM maps the maze whose corridors are 26 cm wide."""

from backend.bench.exploration import explore_world
from backend.sim.coverage import reachable_floor
from backend.sim.world import BUNDLED_WORLDS_DIR, load_world


def test_explore_maps_the_narrow_maze() -> None:
    world = load_world(BUNDLED_WORLDS_DIR / "narrow_maze.yaml")
    run = explore_world(world, reachable_floor(world, 0.07), "explore", seed=2, max_scans=1500)
    assert run.finished
    assert run.coverage >= 0.97
    assert run.bumps <= run.scans / 100
