"""Policies that decide the next move through a robot link: frontier exploration, teleop, wall following."""
