"""A Go1-class quadruped in MuJoCo and its model-based trot: the robot of the paper's case study (Sec. IV-B).

``model``: the MJCF, written here from published Go1 dimensions, masses and joint limits (primitive geoms,
feet-only contacts on flat ground; nothing is downloaded), and the legs' analytic kinematics. ``trot``: a
batched low-level controller that tracks (v, omega) commands. The task system (LiDAR, cylinders, the
adversary through this robot) is not built yet.
"""
