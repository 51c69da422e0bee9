"""The ev3dev2 hardware layer against a fake sysfs tree, the way python-ev3dev2's own tests run.

``ev3dev2.Device.DEVICE_ROOT_PATH`` points at a tmp folder shaped like /sys/class
(tacho-motor/motorN, lego-sensor/sensorN, power_supply/...). Attribute files are
plain files there, so, as in ev3dev2's tests, every write is followed by a
newline and every read takes the first line. A tiny fake "driver" answers the
motor commands: run-to-rel-pos / run-to-abs-pos move ``position`` to the target
at once, and the IR sensor's value follows the turret position, so readings
can be matched to angles.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("FAKE_SYS", "1")  # before ev3dev2 is imported: the platform is "fake"

import ev3dev2

AGENT_DIR = Path(__file__).resolve().parents[3] / "ev3_agent"
if str(AGENT_DIR) not in sys.path:
    sys.path.insert(0, str(AGENT_DIR))
import agent_config  # noqa: E402
import hardware_ev3dev  # noqa: E402

TOKEN = "ev3dev-test-token"

MOTOR_COMMANDS = "run-forever run-to-abs-pos run-to-rel-pos run-timed run-direct stop reset"


class FakeSys:
    """The fake /sys/class tree and the log of every attribute write."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.writes: list[tuple[str, str, str]] = []  # (device, attribute, value)
        self.turret_reading: Callable[[int], int] = lambda position: 0
        self.lock = threading.Lock()

    def _write(self, device: Path, values: dict[str, Any]) -> None:
        device.mkdir(parents=True, exist_ok=True)
        for name, value in values.items():
            path = device / name
            path.write_text(f"{value}\n")
            path.chmod(0o666)  # ev3dev2 opens an attribute r+ only if group can read and write

    def add_motor(self, index: int, port: str, driver: str, max_speed: int) -> Path:
        path = self.root / "tacho-motor" / f"motor{index}"
        self._write(
            path,
            {
                "address": port,
                "driver_name": driver,
                "count_per_rot": 360,
                "max_speed": max_speed,
                "position": 0,
                "position_sp": 0,
                "speed_sp": 0,
                "speed": 0,
                "state": "",
                "command": "",
                "commands": MOTOR_COMMANDS,
                "stop_action": "coast",
                "stop_actions": "coast brake hold",
                "polarity": "normal",
                "duty_cycle_sp": 0,
                "time_sp": 0,
                "ramp_up_sp": 0,
                "ramp_down_sp": 0,
            },
        )
        return path

    def add_sensor(
        self, index: int, port: str, driver: str, mode: str, modes: str, **values: Any
    ) -> Path:
        path = self.root / "lego-sensor" / f"sensor{index}"
        attributes: dict[str, Any] = {
            "address": port,
            "driver_name": driver,
            "mode": mode,
            "modes": modes,
            "num_values": 1,
            "decimals": 0,
            "value0": 0,
            "units": "",
            "commands": "",
            "bin_data_format": "s8",
        }
        attributes.update(values)
        self._write(path, attributes)
        return path

    def add_battery(self, microvolts: int) -> None:
        self._write(
            self.root / "power_supply" / "lego-ev3-battery",
            {
                "voltage_now": microvolts,
                "voltage_max_design": 9000000,
                "voltage_min_design": 4800000,
            },
        )

    def read(self, device: str, name: str) -> str:
        text = (self.root / device / name).read_text()
        return text.split("\n", 1)[0]

    def set(self, device: str, name: str, value: Any) -> None:
        (self.root / device / name).write_text(f"{value}\n")

    def commands(self, device: str) -> list[str]:
        return [value for dev, name, value in self.writes if dev == device and name == "command"]

    def written(self, device: str, name: str) -> list[str]:
        return [value for dev, attr, value in self.writes if dev == device and attr == name]

    def driver(self, path: str, command: str) -> None:
        """What the kernel driver would do, at once: reach the target position."""
        device = Path(path)
        position = int((device / "position").read_text().split("\n", 1)[0])
        target = int((device / "position_sp").read_text().split("\n", 1)[0])
        if command == "run-to-rel-pos":
            position += target
        elif command == "run-to-abs-pos":
            position = target
        elif command == "reset":
            position = 0
        else:
            return
        (device / "position").write_text(f"{position}\n")
        if (device / "driver_name").read_text().startswith("lego-ev3-m-motor"):
            sensor = self.root / "lego-sensor" / "sensor0" / "value0"
            if sensor.exists():
                sensor.write_text(f"{self.turret_reading(position)}\n")


@pytest.fixture
def fake_sys(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[FakeSys]:
    tree = FakeSys(tmp_path)
    monkeypatch.setattr(ev3dev2.Device, "DEVICE_ROOT_PATH", str(tmp_path))
    real_set = ev3dev2.Device._set_attribute
    real_get = ev3dev2.Device._get_attribute

    def set_attribute(self: Any, attribute: Any, name: str, value: Any) -> Any:
        with tree.lock:
            attribute = real_set(self, attribute, name, value)
            attribute.write(b"\n")  # plain files keep old bytes: end the new value here
            attribute.flush()
            text = value.decode() if isinstance(value, bytes) else str(value)
            tree.writes.append((os.path.relpath(self._path, tmp_path), name, text))
            if name == "command":
                tree.driver(self._path, text)
        return attribute

    def get_attribute(self: Any, attribute: Any, name: str) -> Any:
        attribute, value = real_get(self, attribute, name)
        return attribute, value.split("\n", 1)[0]

    monkeypatch.setattr(ev3dev2.Device, "_set_attribute", set_attribute)
    monkeypatch.setattr(ev3dev2.Device, "_get_attribute", get_attribute)
    yield tree


LEFT, RIGHT, TURRET = "tacho-motor/motor0", "tacho-motor/motor1", "tacho-motor/motor2"
SENSOR = "lego-sensor/sensor0"


def student_robot(
    tree: FakeSys, *, sensor: str = "ir", turret: bool = True, gyro: bool = False
) -> None:
    tree.add_motor(0, "outA", "lego-ev3-l-motor", 1050)
    tree.add_motor(1, "outB", "lego-ev3-l-motor", 1050)
    if turret:
        tree.add_motor(2, "outC", "lego-ev3-m-motor", 1560)
    if sensor == "ir":
        tree.add_sensor(
            0, "in1", "lego-ev3-ir", "IR-PROX", "IR-PROX IR-SEEK IR-REMOTE IR-CAL", units="pct"
        )
    else:
        tree.add_sensor(
            0, "in1", "lego-ev3-us", "US-DIST-CM", "US-DIST-CM US-DIST-IN US-LISTEN",
            decimals=1, value0=1234, units="cm",
        )  # fmt: skip
    if gyro:
        tree.add_sensor(1, "in2", "lego-ev3-gyro", "GYRO-ANG", "GYRO-ANG GYRO-RATE", value0=-45)
    tree.add_battery(7_812_000)


def make_hardware(**settings: Any) -> hardware_ev3dev.EV3DevHardware:
    overrides = {"token": TOKEN, "settle_s": 0.001}
    overrides.update(settings)
    return hardware_ev3dev.EV3DevHardware(agent_config.load_config(None, overrides))


def never() -> bool:
    return False


def test_devices_are_detected_and_reported_with_the_battery(fake_sys: FakeSys) -> None:
    student_robot(fake_sys, gyro=True)
    hardware = make_hardware(gyro=True)
    status = hardware.status()
    assert status["battery_v"] == pytest.approx(7.812)
    devices = status["devices"]
    assert devices["left_motor"] == {"port": "outA", "found": True, "driver": "lego-ev3-l-motor"}
    assert devices["right_motor"]["port"] == "outB" and devices["right_motor"]["found"]
    assert devices["turret_motor"]["driver"] == "lego-ev3-m-motor"
    assert devices["sensor"]["driver"] == "lego-ev3-ir"
    assert devices["gyro"]["found"]
    detected = devices["detected"]
    assert {m["port"] for m in detected["motors"]} == {"outA", "outB", "outC"}
    assert {s["driver"] for s in detected["sensors"]} == {"lego-ev3-ir", "lego-ev3-gyro"}
    assert hardware.odom_extras() == {"gyro_deg": -45}


def test_drive_starts_both_motors_together_and_stop_stops_both(fake_sys: FakeSys) -> None:
    student_robot(fake_sys)
    hardware = make_hardware()
    fake_sys.writes.clear()
    hardware.drive(300.0, -150.0)
    # Native speed units are counts per second: max_speed 1050 for 1050 deg/s.
    assert fake_sys.read(LEFT, "speed_sp") == "300"
    assert fake_sys.read(RIGHT, "speed_sp") == "-150"
    assert fake_sys.commands(LEFT) == ["run-forever"]
    assert fake_sys.commands(RIGHT) == ["run-forever"]
    hardware.stop()
    assert fake_sys.commands(LEFT)[-1] == "stop" and fake_sys.commands(RIGHT)[-1] == "stop"
    assert fake_sys.commands(TURRET) == ["stop"]
    assert fake_sys.read(LEFT, "stop_action") == "hold"
    assert len(hardware.stop_times_s) == 1


def test_a_move_runs_both_wheels_to_their_targets_in_one_go(fake_sys: FakeSys) -> None:
    student_robot(fake_sys)
    hardware = make_hardware()
    fake_sys.writes.clear()
    assert hardware.run_for_degrees(200.0, 200.0, 360.0, never, threading.RLock()) == "completed"
    assert (
        fake_sys.read(LEFT, "position_sp") == "360" and fake_sys.read(RIGHT, "position_sp") == "360"
    )
    assert fake_sys.read(LEFT, "speed_sp") == "200"
    command_writes = [(dev, value) for dev, name, value in fake_sys.writes if name == "command"]
    # MoveTank starts the two motors back to back, with nothing in between.
    assert command_writes == [(LEFT, "run-to-rel-pos"), (RIGHT, "run-to-rel-pos")]
    assert hardware.encoder_counts() == (360, 360)

    # A turn on the spot: wheels opposite, each by the same amount.
    assert hardware.run_for_degrees(-100.0, 100.0, 180.0, never, threading.RLock()) == "completed"
    assert fake_sys.read(LEFT, "position_sp") == "-180"
    assert fake_sys.read(RIGHT, "position_sp") == "180"
    assert fake_sys.read(LEFT, "speed_sp") == "100"
    assert hardware.encoder_counts() == (180, 540)


def test_a_stalled_move_is_reported_and_stopped(
    fake_sys: FakeSys, monkeypatch: pytest.MonkeyPatch
) -> None:
    student_robot(fake_sys)
    hardware = make_hardware()
    monkeypatch.setattr(fake_sys, "driver", lambda path, command: None)  # the wheels do not turn
    fake_sys.set(LEFT, "state", "running stalled")
    assert hardware.run_for_degrees(200.0, 200.0, 720.0, never, threading.RLock()) == "stalled"
    assert fake_sys.commands(LEFT)[-1] == "stop" and fake_sys.commands(RIGHT)[-1] == "stop"


def test_a_cancelled_move_stops_within_a_poll(
    fake_sys: FakeSys, monkeypatch: pytest.MonkeyPatch
) -> None:
    student_robot(fake_sys)
    hardware = make_hardware()
    monkeypatch.setattr(fake_sys, "driver", lambda path, command: None)
    fake_sys.set(LEFT, "state", "running")
    fake_sys.set(RIGHT, "state", "running")
    cancel_at_s = time.monotonic() + 0.2
    result = hardware.run_for_degrees(
        200.0, 200.0, 3600.0, lambda: time.monotonic() > cancel_at_s, threading.RLock()
    )
    assert result == "cancelled"
    assert time.monotonic() - cancel_at_s < 0.1
    assert fake_sys.commands(LEFT)[-1] == "stop" and fake_sys.commands(RIGHT)[-1] == "stop"


def test_a_cancel_before_the_start_never_touches_the_motors(fake_sys: FakeSys) -> None:
    student_robot(fake_sys)
    hardware = make_hardware()
    fake_sys.writes.clear()
    assert (
        hardware.run_for_degrees(200.0, 200.0, 360.0, lambda: True, threading.RLock())
        == "cancelled"
    )
    assert fake_sys.commands(LEFT) == [] and fake_sys.commands(RIGHT) == []


def test_the_scan_steps_the_turret_by_10_degrees_through_the_circle_and_back(
    fake_sys: FakeSys,
) -> None:
    student_robot(fake_sys)
    fake_sys.turret_reading = lambda position: abs(position) // 10 + 20  # 20, 21, ... per step
    fake_sys.set(SENSOR, "value0", 20)  # the turret starts at 0, no command moves it there
    hardware = make_hardware()
    hardware.run_for_degrees(200.0, 200.0, 90.0, never, threading.RLock())
    fake_sys.writes.clear()
    scan = hardware.scan(never, threading.RLock())
    assert scan is not None
    assert scan["angles_deg"] == [10.0 * i for i in range(36)]
    assert scan["measured_deg"] == scan["angles_deg"]
    assert scan["values"] == [20 + i for i in range(36)]  # parsed as proximity, in angle order
    assert scan["counts"] == [[90, 90]] * 36
    assert scan["times"] == sorted(scan["times"])
    targets = [int(v) for v in fake_sys.written(TURRET, "position_sp")]
    assert targets == [10 * i for i in range(1, 36)] + [0]  # 10 degree steps, then back to 0
    assert set(fake_sys.commands(TURRET)) == {"run-to-abs-pos"}
    assert fake_sys.commands(LEFT) == []  # the drive does not move while scanning


def test_the_turret_gear_ratio_and_direction_scale_the_motor_steps(fake_sys: FakeSys) -> None:
    student_robot(fake_sys)
    hardware = make_hardware(turret_gear_ratio=3.0, turret_direction=-1, turret_steps=4)
    scan = hardware.scan(never, threading.RLock())
    assert scan is not None
    assert scan["angles_deg"] == [0.0, 10.0, 20.0, 30.0]
    assert [int(v) for v in fake_sys.written(TURRET, "position_sp")] == [-30, -60, -90, 0]
    assert scan["measured_deg"] == [0.0, 10.0, 20.0, 30.0]


def test_a_scan_cancelled_midway_returns_nothing_and_stops_the_turret(fake_sys: FakeSys) -> None:
    student_robot(fake_sys)
    hardware = make_hardware()
    steps: list[int] = []

    def reading(position: int) -> int:
        steps.append(position)
        return 50

    fake_sys.turret_reading = reading
    assert hardware.scan(lambda: len(steps) >= 5, threading.RLock()) is None
    assert len(fake_sys.written(TURRET, "position_sp")) == 5  # no step after the cancel


def test_ultrasonic_readings_are_parsed_in_centimetres(fake_sys: FakeSys) -> None:
    student_robot(fake_sys, sensor="ultrasonic")
    fake_sys.turret_reading = lambda position: 1234  # one decimal: 123.4 cm
    hardware = make_hardware(sensor="ultrasonic", turret_steps=3)
    scan = hardware.scan(never, threading.RLock())
    assert scan is not None
    assert scan["values"] == [pytest.approx(123.4)] * 3


def test_a_missing_turret_is_reported_not_fatal(fake_sys: FakeSys) -> None:
    student_robot(fake_sys, turret=False)
    hardware = make_hardware()
    status = hardware.status()
    assert status["devices"]["turret_motor"]["found"] is False
    with pytest.raises(RuntimeError, match="turret_motor not found on outC"):
        hardware.scan(never, threading.RLock())
    hardware.drive(100.0, 100.0)  # driving still works
    assert fake_sys.commands(LEFT)[-1] == "run-forever"


def test_inversed_drive_polarity_reaches_both_motors(fake_sys: FakeSys) -> None:
    student_robot(fake_sys)
    make_hardware(drive_polarity="inversed")
    assert fake_sys.read(LEFT, "polarity") == "inversed"
    assert fake_sys.read(RIGHT, "polarity") == "inversed"
    assert fake_sys.read(TURRET, "polarity") == "normal"


# --- the agent on the fake brick, through the protocol -------------------------------------------


def test_the_agent_drives_the_fake_brick_through_the_link(fake_sys: FakeSys) -> None:
    import socket

    import agent_server

    from backend.ev3.sensors import distance_from_proximity
    from backend.links.ev3_link import EV3Link

    student_robot(fake_sys)
    fake_sys.turret_reading = lambda position: 50
    fake_sys.set(SENSOR, "value0", 50)
    config = agent_config.load_config(
        None, {"token": TOKEN, "settle_s": 0.001, "host": "127.0.0.1"}
    )
    hardware = hardware_ev3dev.EV3DevHardware(config)
    agent = agent_server.Agent(hardware, config)
    port = agent.bind("127.0.0.1", 0)
    server = threading.Thread(target=agent.serve_forever, daemon=True)
    server.start()
    try:
        link = EV3Link("127.0.0.1", port, TOKEN)
        assert link.welcome["hardware"] == "ev3dev"
        link.move(0.1)  # 0.1 m / (pi * 56 mm) * 360 = 204.6 degrees of each wheel
        assert fake_sys.read(LEFT, "position_sp") == "205"
        assert fake_sys.read(RIGHT, "position_sp") == "205"
        observation = link.scan()
        assert observation.odom.x == pytest.approx(0.1, abs=0.002)
        assert observation.ranges_m == pytest.approx([float(distance_from_proximity(50))] * 36)
        assert link.status().battery_v == pytest.approx(7.812)
        link.close()

        # A controller that vanishes mid-drive: both motor command files say stop at once.
        raw = socket.create_connection(("127.0.0.1", port), timeout=2.0)
        raw.sendall(
            b'{"type": "hello", "version": 1, "token": "'
            + TOKEN.encode()
            + b'", "client_id": "raw"}\n'
        )
        raw.sendall(b'{"type": "drive", "seq": 1, "left_deg_per_s": 200, "right_deg_per_s": 200}\n')
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline and fake_sys.commands(RIGHT)[-1:] != ["run-forever"]:
            time.sleep(0.01)
        assert fake_sys.commands(LEFT)[-1] == "run-forever"
        assert fake_sys.commands(RIGHT)[-1] == "run-forever"
        raw.close()
        t_close = time.monotonic()
        while time.monotonic() < t_close + 2.0 and fake_sys.commands(RIGHT)[-1] != "stop":
            time.sleep(0.005)
        assert time.monotonic() - t_close < 0.5
        assert fake_sys.commands(LEFT)[-1] == "stop" and fake_sys.commands(RIGHT)[-1] == "stop"
    finally:
        agent.shutdown()
        server.join(timeout=5)
