"""EV3 SLAM: particle-filter SLAM for LEGO Mindstorms EV3 robots, with a maze simulator.

Sub-packages, from the bottom up (imports run downwards only):
``slam`` (the algorithm: numpy, numba kernels), ``sim`` (worlds and the virtual EV3),
``logs`` (recorded runs), ``links`` (the robot-link interface), ``explore``
(policies) and ``service`` (the FastAPI app).
"""

__version__ = "0.1.0"
