"""How fast the simulator scans: ray casting plus the sensor model, per full scan, on one core.

The aim is 2,000 scans per second or more for the student project's 36-beam IR
turret, so the simulator is never what a SLAM run waits for. Each figure is the
median over repeats of a sweep over the same poses spread through the free
space of an office-like world (the bundled ``sim_worlds/office.yaml`` when it
exists, else one generated here), after a warm-up sweep.
"""

from __future__ import annotations

import math
import statistics
import time
from pathlib import Path

import numpy as np
from scipy import ndimage

from backend.sim.raycast import RayCaster
from backend.sim.sensors import InfraredProximitySensor, Lidar, RangeSensor, UltrasonicSensor
from backend.sim.world import World
from backend.slam.geometry import RobotGeometry
from backend.slam.pose import Pose

AIM_SCANS_PER_S = 2000.0
OFFICE_YAML = Path(__file__).resolve().parents[2] / "sim_worlds" / "office.yaml"


def run(quick: bool = False) -> str:
    """Measure and return the Markdown section ``## Simulator``."""
    world, source = _office_world()
    poses = _free_poses(world, count=50 if quick else 200, seed=0)
    repeats = 3 if quick else 7
    caster = RayCaster(world)
    cases: list[tuple[str, RangeSensor]] = [
        ("IR turret (the student project's 36 readings at 10°)", InfraredProximitySensor()),
        ("ultrasonic turret (36 beams x 7-ray cone)", UltrasonicSensor()),
        ("lidar 360 beams, 8 m", Lidar(beam_count=360, max_range_m=8.0)),
    ]
    lines = [
        "## Simulator",
        "",
        f"Full scans (ray casting + sensor model) per second on one core, in {source} "
        f"({world.width_m:.2f} x {world.height_m:.2f} m at {world.resolution_m * 100:g} cm "
        f"per pixel), over {len(poses)} poses spread through its free space; median of "
        f"{repeats} sweeps after a warm-up. Aim: {AIM_SCANS_PER_S:,.0f} scans/s for the "
        "36-beam IR turret.",
        "",
        "| sensor | rays per scan | ray range | scans/s | ratio to the 2,000/s aim |",
        "|---|---:|---:|---:|---:|",
    ]
    for label, sensor in cases:
        rate = _scans_per_second(caster, sensor, poses, repeats)
        lines.append(
            f"| {label} | {sensor.ray_angles_rad.size} | {sensor.ray_max_range_m:.2f} m "
            f"| {rate:,.0f} | {rate / AIM_SCANS_PER_S:.2f} |"
        )
    return "\n".join(lines) + "\n"


def _scans_per_second(
    caster: RayCaster, sensor: RangeSensor, poses: list[Pose], repeats: int
) -> float:
    rng = np.random.Generator(np.random.PCG64(0))
    angles = sensor.ray_angles_rad
    max_range_m = sensor.ray_max_range_m

    def sweep() -> float:
        started = time.perf_counter()
        for x, y, theta in poses:
            sensor.measure(caster.cast_rays(x, y, theta + angles, max_range_m), rng)
        return time.perf_counter() - started

    sweep()  # warm-up
    return len(poses) / statistics.median(sweep() for _ in range(repeats))


def _free_poses(world: World, count: int, seed: int) -> list[Pose]:
    """Random poses where the default robot fits, so scans see what a driving robot sees."""
    clearance_m = ndimage.distance_transform_edt(~world.occupied) * world.resolution_m
    rows, cols = np.nonzero(clearance_m > RobotGeometry().radius_m + world.resolution_m)
    if rows.size == 0:
        raise ValueError(f"world {world.name!r} has no room for the robot")
    rng = np.random.default_rng(seed)
    picks = rng.integers(rows.size, size=count)
    xs, ys = world.center_of(rows[picks], cols[picks])
    thetas = rng.uniform(-math.pi, math.pi, size=count)
    return [Pose(float(x), float(y), float(t)) for x, y, t in zip(xs, ys, thetas, strict=True)]


def _office_world() -> tuple[World, str]:
    """The bundled office world if it loads, else a generated one like it."""
    try:
        from backend.sim.world import load_world

        return load_world(OFFICE_YAML), "`sim_worlds/office.yaml`"
    except (ImportError, OSError, ValueError):
        return _generated_office(), "a generated office-like world"


def _generated_office(resolution_m: float = 0.01) -> World:
    """4 x 3 m: outer walls, a 50 cm corridor, six rooms with 35 cm doorways, 2 cm walls."""
    width, height = round(4.0 / resolution_m), round(3.0 / resolution_m)
    wall = round(0.02 / resolution_m)
    door = round(0.35 / resolution_m)
    occupied = np.zeros((height, width), dtype=bool)
    occupied[:wall, :] = occupied[-wall:, :] = True
    occupied[:, :wall] = occupied[:, -wall:] = True
    corridor_top = round(1.25 / resolution_m)
    corridor_bottom = round(1.75 / resolution_m)
    occupied[corridor_top : corridor_top + wall, :] = True
    occupied[corridor_bottom : corridor_bottom + wall, :] = True
    room_width = width // 3
    for i in range(1, 3):
        x = i * room_width
        occupied[:corridor_top, x : x + wall] = True
        occupied[corridor_bottom:, x : x + wall] = True
    for i in range(3):
        door_x = i * room_width + room_width // 2 - door // 2
        occupied[corridor_top : corridor_top + wall, door_x : door_x + door] = False
        occupied[corridor_bottom : corridor_bottom + wall, door_x : door_x + door] = False
    start = Pose(0.3, (height - (corridor_top + corridor_bottom) / 2) * resolution_m, 0.0)
    return World(occupied, resolution_m, (0.0, 0.0), start, name="generated office")
