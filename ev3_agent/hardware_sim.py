"""The agent's hardware interface (hardware_base) on the project's virtual EV3 (``--hardware sim``).

With it the whole path, dashboard to TCP to agent and back, runs on any
machine: the agent code is the one that runs on the brick, only the motors and
the sensor are simulated. The simulator advances in real time times
``sim_speed``; the IR sensor reports raw proximity 0-100 and the ultrasonic
sensor centimetres, as the real ones do, so the server converts them exactly
as it does for a real robot. Only here do the messages carry ``truth``, the
simulator's true pose in world coordinates, for tests and for the dashboard.

This module imports the project's ``backend`` package (numpy, scipy: not on
the brick); hardware_ev3dev must not. It records the time of every stop call
in ``stop_times_s`` (time.monotonic) so tests can check the safety bound.
"""

import math
import os
import sys
import threading
import time

import hardware_base

TICK_S = 0.02
"""Real seconds per simulation step while the wheels turn."""


def _import_backend():
    """Make the project root importable (the agent is started from it, or from its folder)."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    if root not in sys.path:
        sys.path.insert(0, root)
    import numpy
    from backend.ev3 import sensors as ev3_sensors
    from backend.sim import ev3, sensors, world
    from backend.slam import geometry

    return numpy, ev3, sensors, ev3_sensors, world, geometry


class SimHardware(hardware_base.Hardware):
    """The hardware interface over a backend.sim.ev3.VirtualEV3."""

    name = "sim"

    def __init__(self, config, world_path=None, noise=None):
        numpy, ev3_module, sensors, ev3_sensors, world_module, geometry = _import_backend()
        self._numpy = numpy
        self._ev3_sensors = ev3_sensors
        self.config = config
        self.sim_speed = float(config.get("sim_speed", 1.0))
        path = world_path or config["world"]
        world = world_module.load_world(path, robot_radius_m=config["robot_radius_m"])
        robot = geometry.RobotGeometry(
            wheel_diameter_m=config["wheel_diameter_m"],
            axle_track_m=config["axle_track_m"],
            radius_m=config["robot_radius_m"],
            encoder_counts_per_rev=config["counts_per_rev"],
        )
        angles_rad = tuple(
            math.radians(config["turret_step_deg"] * i) for i in range(config["turret_steps"])
        )
        turret = sensors.TurretTiming(
            step_speed_deg_per_s=config["turret_speed_deg_per_s"] / config["turret_gear_ratio"],
            settle_s=config["settle_s"],
            return_speed_deg_per_s=config["turret_return_speed_deg_per_s"]
            / config["turret_gear_ratio"],
        )
        sensor = sensors.make_sensor(config["sensor"], beam_angles_rad=angles_rad, turret=turret)
        self.ev3 = ev3_module.VirtualEV3(
            world, robot=robot, sensor=sensor, noise=noise, seed=int(config.get("sim_seed", 0))
        )
        self._lock = threading.RLock()
        self._speeds = (0.0, 0.0)
        self._closed = threading.Event()
        self.stop_times_s = []
        self.scan_count = 0
        self.bump_count = 0
        self._driver = threading.Thread(target=self._drive_loop, name="sim-drive")
        self._driver.daemon = True
        self._driver.start()

    # --- state ---------------------------------------------------------------------------

    def clock_s(self):
        """Simulated time: what a policy and the SLAM engine see as the robot's clock."""
        with self._lock:
            return self.ev3.time_s

    def encoder_counts(self):
        with self._lock:
            left, right = self.ev3.encoder_counts
        return int(left), int(right)

    def truth(self):
        with self._lock:
            pose = self.ev3.true_pose
        return [float(pose.x), float(pose.y), float(pose.theta)]

    def odom_extras(self):
        return {"truth": self.truth()}

    def is_moving(self):
        return self._speeds != (0.0, 0.0)

    # --- driving -------------------------------------------------------------------------

    def drive(self, left_deg_per_s, right_deg_per_s):
        self._speeds = (float(left_deg_per_s), float(right_deg_per_s))

    def stop(self):
        self._speeds = (0.0, 0.0)
        self.stop_times_s.append(time.monotonic())

    def _drive_loop(self):
        """Open-ended drive: step the simulator while speeds are set, like run-forever."""
        while not self._closed.is_set():
            time.sleep(TICK_S)
            left, right = self._speeds
            if left == 0.0 and right == 0.0:
                continue
            with self._lock:
                if self._speeds != (0.0, 0.0):
                    self.ev3.drive(left, right, TICK_S * self.sim_speed)

    def _sleep(self, sim_seconds):
        if self.sim_speed > 0 and math.isfinite(self.sim_speed):
            time.sleep(sim_seconds / self.sim_speed)

    def run_for_degrees(self, left_deg_per_s, right_deg_per_s, degrees, cancelled, guard):
        """MoveTank.on_for_degrees: the faster wheel turns ``degrees``; stops at a wall."""
        fastest = max(abs(left_deg_per_s), abs(right_deg_per_s))
        if degrees <= 0 or fastest == 0:
            return "completed"
        remaining_s = degrees / fastest
        with guard:
            if cancelled():
                return "cancelled"
            self._speeds = (0.0, 0.0)  # the open-ended drive must not step meanwhile
        chunk_s = max(TICK_S * self.sim_speed, 1e-3)
        while remaining_s > 1e-12:
            with guard:
                if cancelled():
                    return "cancelled"
                step_s = min(chunk_s, remaining_s)
                with self._lock:
                    bumped = self.ev3.drive(left_deg_per_s, right_deg_per_s, step_s)
            remaining_s -= step_s
            if bumped:
                self.bump_count += 1
                return "stalled"
            self._sleep(step_s)
        return "completed"

    # --- sensing -------------------------------------------------------------------------

    def scan(self, cancelled, guard):
        """One turret sweep: raw readings per angle, with the encoder counts at each."""
        with guard:
            if cancelled():
                return None
            with self._lock:
                t0 = self.ev3.time_s
                ranges_m = self._numpy.asarray(self.ev3.scan(), dtype=float)
                duration_s = self.ev3.time_s - t0
                counts = [int(c) for c in self.ev3.encoder_counts]
                truth = self.truth()
        # Pace the sweep in real time, and let a stop interrupt it, as on the robot.
        steps = max(len(ranges_m), 1)
        for _ in range(steps):
            if cancelled():
                return None
            self._sleep(duration_s / steps)
        if cancelled():
            return None
        self.scan_count += 1
        angles_deg = [round(self.config["turret_step_deg"] * i, 6) for i in range(len(ranges_m))]
        step_s = duration_s / steps
        return {
            "angles_deg": angles_deg,
            "measured_deg": list(angles_deg),
            "values": self._raw_values(ranges_m),
            "counts": [list(counts) for _ in angles_deg],
            "times": [t0 + step_s * i for i in range(len(angles_deg))],
            "truth": truth,
        }

    def _raw_values(self, ranges_m):
        """Metres from the sensor model back to what the EV3 reports (the model rounds to these)."""
        np = self._numpy
        if self.config["sensor"] == "ir":
            proximity = self._ev3_sensors.proximity_from_distance(ranges_m)
            return [int(v) for v in np.rint(proximity)]
        centimetres = np.where(np.isnan(ranges_m), 255.0, np.rint(ranges_m * 100.0))
        return [float(v) for v in centimetres]

    def status(self):
        return {
            "battery_v": 8.1,
            "devices": {
                "left_motor": {"port": self.config["left_port"], "found": True, "driver": "sim"},
                "right_motor": {"port": self.config["right_port"], "found": True, "driver": "sim"},
                "turret_motor": {"port": self.config["turret_port"], "found": True, "driver": "sim"},
                "sensor": {"kind": self.config["sensor"], "found": True, "driver": "sim"},
                "gyro": {"found": False},
            },
        }

    def close(self):
        self.stop()
        self._closed.set()
