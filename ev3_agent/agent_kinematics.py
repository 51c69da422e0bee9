"""Wheel kinematics of the two-wheeled robot: how far and how fast each wheel turns.

A move turns both wheels by ``distance / (pi * wheel diameter) * 360`` degrees;
a turn on the spot turns them opposite, each by ``angle * axle track / 2`` of
arc. These are MoveTank's arguments (docs/ev3_protocol.md, "Commands"); the
server's odometry inverts them from the tacho counts.
Python 3.5, standard library only.
"""

import math


def move_wheel_speed_deg_per_s(command, config):
    """The wheel speed of a move: its ``speed_m_per_s``, else the configured default."""
    speed_m_per_s = command.get("speed_m_per_s", config["move_speed_m_per_s"])
    return speed_m_per_s / (math.pi * config["wheel_diameter_m"]) * 360.0


def rotate_wheel_speed_deg_per_s(command, config):
    """The wheel speed of a turn: its ``speed_deg_per_s`` (of the robot), else the default."""
    speed_deg_per_s = command.get("speed_deg_per_s", config["rotate_speed_deg_per_s"])
    ratio = config["axle_track_m"] / config["wheel_diameter_m"]
    return speed_deg_per_s * ratio


def wheel_plan(command, config):
    """MoveTank arguments (left speed, right speed, degrees) for a move or a turn."""
    wheel_circumference_m = math.pi * config["wheel_diameter_m"]
    if command["type"] == "move":
        speed = move_wheel_speed_deg_per_s(command, config)
        degrees = abs(command["distance_m"]) / wheel_circumference_m * 360.0
        speed = math.copysign(speed, command["distance_m"])
        return speed, speed, degrees
    speed = rotate_wheel_speed_deg_per_s(command, config)
    arc_m = math.radians(abs(command["angle_deg"])) * config["axle_track_m"] / 2.0
    degrees = arc_m / wheel_circumference_m * 360.0
    speed = math.copysign(speed, command["angle_deg"])
    return -speed, speed, degrees
