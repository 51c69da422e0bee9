"""``python -m backend.slam.kernels``: compile the kernels into the on-disk cache (an image
build does this once), and say how long it took."""

from backend.slam.kernels import warm_up

print(f"SLAM kernels ready in {warm_up():.2f} s")
