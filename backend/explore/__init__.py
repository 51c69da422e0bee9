"""Policies that decide the next move through a robot link: teleop, wall following."""
