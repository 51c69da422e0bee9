"""The SLAM algorithm: numpy, with its hot loops compiled (numba); no web framework, no asyncio.

Read it in this order, like a textbook chapter (Thrun, Burgard, Fox,
*Probabilistic Robotics*):

``pose``, ``geometry``, ``observation``, ``odometry``
    poses and SE(2) algebra, the sensor and robot with the beams' geometry, one step of
    data, wheel odometry;
``motion_model``
    the odometry motion model with its four noise parameters (ch. 5.4);
``tile_map``
    log-odds maps in copy-on-write tiles under a growing quadtree root;
``occupancy_mapping``
    exact ray traversal and the inverse sensor model (ch. 9), with the two-hit rule;
``likelihood_field``
    the end-point measurement model, vectorised over particles x beams (ch. 6.4);
``cone_model``
    a cone sensor's reading (the ultrasonic one): the nearest surface within the cone,
    for the mapping and the likelihood field (ch. 6.3 and 9, Moravec and Elfes);
``scan_matcher``
    GMapping's hill-climbing proposal, used for laser logs;
``wall_directions``
    walls at right angles: straight walls in a scan weigh the heading (Orthogonal SLAM);
``resampling``
    systematic resampling and the effective sample size (ch. 4.3);
``trajectory``
    particle paths through resampling, from parent pointers;
``grid_map``
    a dense snapshot of a map for exports;
``correlative_matching``, ``pose_graph``, ``loop_closure``
    after the filter: submaps matched by exhaustive search (Olson 2009), a 2-D pose
    graph solved by Gauss-Newton (ch. 11), and the loop closure that joins them;
``settings``
    every parameter of the filter, ``SlamSettings``, with the defaults per sensor;
``live_map``
    what the live viewers are sent: the tiles and path rows that changed;
``map_rebuild``
    the map for the exports, every scan integrated again along the final path;
``engine``
    the Rao-Blackwellized particle filter that ties them together (ch. 13):
    ``SlamEngine`` and the ``SlamEstimate`` it returns per scan;
``kernels``
    the hot loops (tile reads and writes, the likelihood field's window, ray traversal,
    the tiles moved by resampling) compiled with numba, each beside the numpy it replaces.
"""
