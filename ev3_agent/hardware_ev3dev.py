"""The agent's hardware interface (hardware_base) on the real brick, through python-ev3dev2.

Built like the student project's robot: two large motors driven together with
MoveTank (moving them one after the other bent the student project's path),
their tacho counts as odometry; a medium motor turning the range sensor in 10
degree steps through a full circle and back (the student project's
get_distances); IR proximity or ultrasonic distance; an optional gyro; the
battery voltage from the power supply.

Nothing here blocks inside ev3dev2: every motion is started with block=False
and then polled, so a stop from another thread (disconnect, dead-man) is
never stuck behind a blocking call, and cancellation is checked every poll.
The turret must point forward when the agent starts: that position is zero.

Python 3.5, the standard library and ev3dev2 only; never imports the backend.
"""

import logging
import threading
import time

import hardware_base

log = logging.getLogger("ev3_agent")

POLL_S = 0.02
"""How often a running motion is checked for completion, a stall or a cancel."""
START_GRACE_S = 0.15
"""A motor that has not reached its target may take this long to report 'running'."""
TARGET_TOLERANCE_COUNTS = 4


class EV3DevHardware(hardware_base.Hardware):
    """The hardware interface on ev3dev2 devices."""

    name = "ev3dev"

    def __init__(self, config):
        from ev3dev2 import motor as ev3_motor
        from ev3dev2 import sensor as ev3_sensor
        from ev3dev2.sensor import lego

        self._motor_module = ev3_motor
        self._sensor_module = ev3_sensor
        self.config = config
        self._lock = threading.RLock()
        self._t0_s = time.monotonic()
        self.stop_times_s = []
        self.devices = {}
        self.tank = self._open(
            "drive",
            config["left_port"] + "+" + config["right_port"],
            lambda: ev3_motor.MoveTank(
                _port(ev3_motor, config["left_port"]), _port(ev3_motor, config["right_port"])
            ),
        )
        if self.tank is not None and config["drive_polarity"] != "normal":
            self.tank.set_polarity(config["drive_polarity"])
        self.turret = self._open(
            "turret_motor",
            config["turret_port"],
            lambda: ev3_motor.MediumMotor(_port(ev3_motor, config["turret_port"])),
        )
        self._turret_zero = self.turret.position if self.turret is not None else 0
        sensor_class = lego.InfraredSensor if config["sensor"] == "ir" else lego.UltrasonicSensor
        sensor_port = config.get("sensor_port")
        self.sensor = self._open(
            "sensor",
            sensor_port or "auto",
            lambda: sensor_class(_port(ev3_sensor, sensor_port) if sensor_port else None),
        )
        self.gyro = None
        if config.get("gyro"):
            gyro_port = config.get("gyro_port")
            self.gyro = self._open(
                "gyro",
                gyro_port or "auto",
                lambda: lego.GyroSensor(_port(ev3_sensor, gyro_port) if gyro_port else None),
            )

    def _open(self, role, port, factory):
        """Open a device; a missing one is reported by ``status`` instead of killing the agent."""
        try:
            device = factory()
        except Exception as error:
            log.warning("%s on %s not found: %s", role, port, error)
            self.devices[role] = {"port": port, "found": False, "error": str(error)}
            return None
        if role == "drive":
            for side, motor in (("left_motor", device.left_motor), ("right_motor", device.right_motor)):
                self.devices[side] = {"port": motor.address, "found": True, "driver": motor.driver_name}
        else:
            self.devices[role] = {"port": port, "found": True, "driver": device.driver_name}
        return device

    def _need(self, device, role):
        if device is None:
            raise RuntimeError("%s not found on %s" % (role, self.devices[role]["port"]))
        return device

    # --- state ---------------------------------------------------------------------------

    def clock_s(self):
        return time.monotonic() - self._t0_s

    def encoder_counts(self):
        tank = self._need(self.tank, "drive")
        with self._lock:
            return int(tank.left_motor.position), int(tank.right_motor.position)

    def odom_extras(self):
        if self.gyro is None:
            return {}
        try:
            with self._lock:
                return {"gyro_deg": self.gyro.angle}
        except Exception:
            return {}

    # --- driving -------------------------------------------------------------------------

    def drive(self, left_deg_per_s, right_deg_per_s):
        tank = self._need(self.tank, "drive")
        speed = self._motor_module.SpeedDPS
        with self._lock:
            tank.on(speed(left_deg_per_s), speed(right_deg_per_s))

    def stop(self):
        """Every motor off, each on its own: one failing must not keep the other running."""
        self.stop_times_s.append(time.monotonic())
        with self._lock:
            for motor in self._all_motors():
                try:
                    motor.off(brake=True)
                except Exception:
                    log.exception("stopping %s failed", motor)

    def _all_motors(self):
        motors = []
        if self.tank is not None:
            motors.extend([self.tank.left_motor, self.tank.right_motor])
        if self.turret is not None:
            motors.append(self.turret)
        return motors

    def run_for_degrees(self, left_deg_per_s, right_deg_per_s, degrees, cancelled, guard):
        """MoveTank.on_for_degrees without blocking: the faster wheel turns ``degrees``."""
        tank = self._need(self.tank, "drive")
        fastest = max(abs(left_deg_per_s), abs(right_deg_per_s))
        if degrees <= 0 or fastest == 0:
            return "completed"
        speed = self._motor_module.SpeedDPS
        with guard:
            if cancelled():
                return "cancelled"
            with self._lock:
                start = self.encoder_counts()
                tank.on_for_degrees(
                    speed(left_deg_per_s), speed(right_deg_per_s), degrees, brake=True, block=False
                )
        targets = []
        for begin, wheel_speed in zip(start, (left_deg_per_s, right_deg_per_s)):
            share = abs(wheel_speed) / fastest  # as MoveTank: the slower wheel turns less
            delta = int(round(degrees * share))
            targets.append(begin + (delta if wheel_speed >= 0 else -delta))
        expected_s = degrees / fastest
        motors = [tank.left_motor, tank.right_motor]
        return self._wait(motors, targets, cancelled, 2.0 * expected_s + 2.0)

    def _wait(self, motors, targets, cancelled, timeout_s):
        """Poll until the motors reach their targets; stop them on a cancel, stall or timeout."""
        started_s = time.monotonic()
        while True:
            if cancelled():
                self._off(motors)
                return "cancelled"
            with self._lock:
                states = [motor.state for motor in motors]
                positions = [motor.position for motor in motors]
            if any("stalled" in state for state in states):
                self._off(motors)
                return "stalled"
            running = any("running" in state for state in states)
            at_target = all(
                abs(position - target) <= TARGET_TOLERANCE_COUNTS
                for position, target in zip(positions, targets)
            )
            elapsed_s = time.monotonic() - started_s
            if not running and (at_target or elapsed_s > START_GRACE_S):
                return "completed"
            if elapsed_s > timeout_s:
                self._off(motors)
                return "timeout"
            time.sleep(POLL_S)

    def _off(self, motors):
        with self._lock:
            for motor in motors:
                try:
                    motor.off(brake=True)
                except Exception:
                    log.exception("stopping %s failed", motor)

    # --- the turret scan -----------------------------------------------------------------

    def _turret_position_for(self, angle_deg):
        ratio = float(self.config["turret_gear_ratio"]) * int(self.config["turret_direction"])
        return self._turret_zero + int(round(angle_deg * ratio))

    def _turret_angle_of(self, position):
        ratio = float(self.config["turret_gear_ratio"]) * int(self.config["turret_direction"])
        return (position - self._turret_zero) / ratio

    def _turn_turret_to(self, angle_deg, speed_deg_per_s, cancelled, guard):
        turret = self.turret
        target = self._turret_position_for(angle_deg)
        with guard:
            if cancelled():
                return "cancelled"
            with self._lock:
                start = turret.position
                if abs(start - target) <= TARGET_TOLERANCE_COUNTS:
                    return "completed"
                turret.on_to_position(
                    self._motor_module.SpeedDPS(speed_deg_per_s), target, brake=True, block=False
                )
        travel = abs(target - start)
        return self._wait([turret], [target], cancelled, 2.0 * travel / speed_deg_per_s + 2.0)

    def read_sensor(self):
        """One raw reading: IR proximity 0-100 (100: nothing in range), or centimetres."""
        sensor = self._need(self.sensor, "sensor")
        with self._lock:
            if self.config["sensor"] == "ir":
                return int(sensor.proximity)
            return float(sensor.distance_centimeters)

    def scan(self, cancelled, guard):
        """The student project's get_distances: a reading every step round the circle, then back.

        Each reading carries its nominal and its measured turret angle (from the medium
        motor's tacho) and the drive encoder counts at that moment.
        """
        self._need(self.turret, "turret_motor")
        self._need(self.sensor, "sensor")
        config = self.config
        step_speed = float(config["turret_speed_deg_per_s"])
        angles, measured, values, counts, times = [], [], [], [], []
        for i in range(int(config["turret_steps"])):
            angle_deg = round(float(config["turret_step_deg"]) * i, 6)
            result = self._turn_turret_to(angle_deg, step_speed, cancelled, guard)
            if result == "cancelled":
                return None
            if result != "completed":
                self.stop()
                raise RuntimeError("the turret %s at %g degrees" % (result, angle_deg))
            if not self._pause(float(config["settle_s"]), cancelled):
                return None
            value = self.read_sensor()
            with self._lock:
                position = self.turret.position
            angles.append(angle_deg)
            measured.append(round(self._turret_angle_of(position), 2))
            values.append(value)
            counts.append(list(self.encoder_counts()))
            times.append(self.clock_s())
        # Back the way it came, so the sensor cable does not wind up.
        result = self._turn_turret_to(
            0.0, float(config["turret_return_speed_deg_per_s"]), cancelled, guard
        )
        if result == "cancelled":
            return None
        return {
            "angles_deg": angles,
            "measured_deg": measured,
            "values": values,
            "counts": counts,
            "times": times,
        }

    def _pause(self, seconds, cancelled):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            if cancelled():
                return False
            time.sleep(min(POLL_S, max(deadline - time.monotonic(), 0.0)))
        return not cancelled()

    # --- status --------------------------------------------------------------------------

    def status(self):
        """Battery voltage, the configured devices, and everything ev3dev detected."""
        from ev3dev2.power import PowerSupply

        battery_v = None
        try:
            battery_v = round(PowerSupply().measured_volts, 3)
        except Exception as error:
            log.warning("battery voltage unavailable: %s", error)
        detected = {"motors": [], "sensors": []}
        try:
            for motor in self._motor_module.list_motors():
                detected["motors"].append({"port": motor.address, "driver": motor.driver_name})
            for sensor in self._sensor_module.list_sensors():
                detected["sensors"].append({"port": sensor.address, "driver": sensor.driver_name})
        except Exception as error:
            log.warning("device listing failed: %s", error)
        devices = dict(self.devices)
        devices["detected"] = detected
        return {"battery_v": battery_v, "devices": devices}

    def close(self):
        self.stop()


def _port(module, name):
    """outA -> the platform's OUTPUT_A ('ev3-ports:outA' on the brick), in1 -> INPUT_1."""
    if name.startswith("out"):
        return getattr(module, "OUTPUT_" + name[3:].upper())
    return getattr(module, "INPUT_" + name[2:])
