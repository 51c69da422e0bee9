"""Map and trajectory files (ROS map_server PGM + YAML, PNG, .npy, the student project's quads tree, CSV).

This package sits above ``backend.slam`` and may use Pillow and quads.
"""
