"""The agent's settings: defaults for the student project's robot, a JSON file, then flags.

One dictionary describes the robot (ports, wheel diameter, axle track, turret,
sensor) and the safety timings; the server receives the robot part in the
``welcome`` message, so the calibration lives on the brick, next to the robot.
The token is checked here too: anyone who has it can drive the robot, so a guessable
one is refused at start-up, and without one the agent makes a random one.
Python 3.5, standard library only.
"""

import base64
import json
import os

import agent_protocol

DEFAULTS = {
    "host": "0.0.0.0",  # every interface: USB, Wi-Fi or Bluetooth, whichever reaches the PC
    "port": 8765,
    "token": None,  # None: a random one per start (new_token), printed once
    "hardware": "ev3dev",  # or "sim"
    "world": None,  # sim only: a world YAML
    "sim_speed": 1.0,  # sim only: simulated seconds per real second
    "sim_seed": 0,
    # drive
    "left_port": "outA",
    "right_port": "outB",
    "drive_polarity": "normal",  # "inversed" when the motors are mounted backwards
    "wheel_diameter_m": 0.056,
    "axle_track_m": 0.12,
    "robot_radius_m": 0.07,
    "counts_per_rev": 360,
    "max_wheel_speed_deg_per_s": 900.0,
    "move_speed_m_per_s": 0.1,
    "rotate_speed_deg_per_s": 57.3,
    # turret and range sensor
    "turret_port": "outC",
    "turret_gear_ratio": 1.0,  # motor degrees per turret degree
    "turret_direction": 1,  # -1 when a positive motor turn moves the sensor clockwise
    "turret_step_deg": 10.0,
    "turret_steps": 36,
    "turret_speed_deg_per_s": 180.0,  # motor speed while stepping
    "turret_return_speed_deg_per_s": 360.0,
    "settle_s": 0.05,
    "sensor": "ir",  # or "ultrasonic"
    "sensor_port": None,  # None: the first sensor of that kind
    "gyro": False,
    "gyro_port": None,
    # safety and telemetry
    "deadman_s": 1.0,
    "idle_timeout_s": 10.0,
    "handshake_timeout_s": 5.0,
    "telemetry_hz": 20.0,
    "telemetry_buffer": 2000,
}

PORT_NAMES = ("outA", "outB", "outC", "outD", "in1", "in2", "in3", "in4")

MIN_TOKEN_CHARS = 12
"""Shorter tokens are refused: the token is all that stands between the network and the motors."""
TOKEN_BYTES = 18
"""Random bytes in a token the agent makes: 144 bits, 24 URL-safe characters."""
MAKE_A_TOKEN = (
    "python3 -c 'import base64, os; print(base64.urlsafe_b64encode(os.urandom(%d)).decode())'"
    % TOKEN_BYTES
)
"""The command the error messages give for making a token (Python 3.5 has no secrets module)."""
MEDIUM_MOTOR_MAX_SPEED_DEG_PER_S = 1560.0
"""The EV3 medium motor's top speed (ev3dev's max_speed): the turret settings may not exceed it."""


class ConfigError(ValueError):
    """A setting the agent cannot run with; the message names it."""


def load_config(path=None, overrides=None):
    """Defaults, updated from the JSON file at ``path`` and then from ``overrides`` (not None)."""
    config = dict(DEFAULTS)
    if path:
        with open(path, "r") as handle:
            try:
                data = json.loads(handle.read())
            except ValueError as error:
                raise ConfigError("%s is not valid JSON: %s" % (path, error))
        if not isinstance(data, dict):
            raise ConfigError("%s must hold a JSON object" % path)
        unknown = sorted(set(data) - set(DEFAULTS))
        if unknown:
            raise ConfigError("%s: unknown settings %s" % (path, ", ".join(unknown)))
        config.update(data)
    for key, value in (overrides or {}).items():
        if value is not None:
            config[key] = value
    check_config(config)
    return config


def check_config(config):
    """Raise ConfigError for values that would make the robot misbehave."""
    positive = (
        "wheel_diameter_m",
        "axle_track_m",
        "robot_radius_m",
        "counts_per_rev",
        "max_wheel_speed_deg_per_s",
        "move_speed_m_per_s",
        "rotate_speed_deg_per_s",
        "turret_gear_ratio",
        "turret_step_deg",
        "turret_speed_deg_per_s",
        "turret_return_speed_deg_per_s",
        "deadman_s",
        "idle_timeout_s",
        "handshake_timeout_s",
        "telemetry_hz",
    )
    for key in positive:
        value = config.get(key)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
            raise ConfigError("%s must be a positive number, not %r" % (key, value))
    if not isinstance(config["turret_steps"], int) or config["turret_steps"] < 1:
        raise ConfigError("turret_steps must be a positive integer")
    if config["turret_direction"] not in (1, -1):
        raise ConfigError("turret_direction must be 1 or -1")
    if config["sensor"] not in ("ir", "ultrasonic"):
        raise ConfigError("sensor must be 'ir' or 'ultrasonic', not %r" % (config["sensor"],))
    if config["hardware"] not in ("ev3dev", "sim"):
        raise ConfigError("hardware must be 'ev3dev' or 'sim'")
    if config["drive_polarity"] not in ("normal", "inversed"):
        raise ConfigError("drive_polarity must be 'normal' or 'inversed'")
    for key in ("left_port", "right_port", "turret_port"):
        if config[key] not in PORT_NAMES[:4]:
            raise ConfigError("%s must be one of outA..outD, not %r" % (key, config[key]))
    for key in ("sensor_port", "gyro_port"):
        if config[key] is not None and config[key] not in PORT_NAMES[4:]:
            raise ConfigError("%s must be one of in1..in4 or null" % key)
    check_token(config["token"])
    if config["max_wheel_speed_deg_per_s"] > agent_protocol.MOTOR_MAX_SPEED_DEG_PER_S:
        raise ConfigError(
            "max_wheel_speed_deg_per_s must be at most %g, the large motor's top speed"
            % agent_protocol.MOTOR_MAX_SPEED_DEG_PER_S
        )
    for key in ("turret_speed_deg_per_s", "turret_return_speed_deg_per_s"):
        if config[key] > MEDIUM_MOTOR_MAX_SPEED_DEG_PER_S:
            raise ConfigError(
                "%s must be at most %g, the medium motor's top speed"
                % (key, MEDIUM_MOTOR_MAX_SPEED_DEG_PER_S)
            )
    for key, largest in (
        ("move_speed_m_per_s", agent_protocol.MAX_MOVE_SPEED_M_PER_S),
        ("rotate_speed_deg_per_s", agent_protocol.MAX_TURN_SPEED_DEG_PER_S),
    ):
        if config[key] > largest:
            raise ConfigError("%s must be at most %g" % (key, largest))
    if not isinstance(config["host"], str) or not config["host"]:
        raise ConfigError("host must be an address to listen on, such as 0.0.0.0 or 127.0.0.1")
    if config["hardware"] == "sim" and not config.get("world"):
        raise ConfigError("--hardware sim needs --world WORLD.yaml")
    if not isinstance(config["telemetry_buffer"], int) or config["telemetry_buffer"] < 10:
        raise ConfigError("telemetry_buffer must be an integer of at least 10")


def check_token(token):
    """Raise ConfigError, saying how to make a good one, for a token that is easy to guess.

    None is allowed: the agent then makes one at start-up (new_token).
    """
    if token is None:
        return
    if not isinstance(token, str):
        raise ConfigError("the token must be a string (in quotes, in a JSON file)")
    if token == "change-me":
        raise ConfigError(
            "set your own token: \"change-me\" is the example's placeholder; make one with\n  %s"
            % MAKE_A_TOKEN
        )
    if len(token) < MIN_TOKEN_CHARS:
        raise ConfigError(
            "the token must be at least %d characters, this one has %d; make one with\n  %s\n"
            "or give none, and the agent makes one at start-up and prints it"
            % (MIN_TOKEN_CHARS, len(token), MAKE_A_TOKEN)
        )


def new_token():
    """A random token, for an agent started without one."""
    return base64.urlsafe_b64encode(os.urandom(TOKEN_BYTES)).decode("ascii")


def turret_angles_deg(config):
    """The nominal turret angles of one scan, robot frame, counter-clockwise from forward."""
    step = float(config["turret_step_deg"])
    return [round(step * i, 6) for i in range(config["turret_steps"])]


def robot_description(config):
    """What the server needs to know about the robot, sent in ``welcome``."""
    return {
        "wheel_diameter_m": config["wheel_diameter_m"],
        "axle_track_m": config["axle_track_m"],
        "robot_radius_m": config["robot_radius_m"],
        "counts_per_rev": config["counts_per_rev"],
        "sensor": config["sensor"],
        "turret_angles_deg": turret_angles_deg(config),
        "max_wheel_speed_deg_per_s": config["max_wheel_speed_deg_per_s"],
        "gyro": bool(config["gyro"]),
    }
