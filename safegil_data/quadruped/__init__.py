"""A Go1-class quadruped in MuJoCo and its model-based trot: the robot of the paper's case study (Sec. IV-B).

``model``: the MJCF, written here from published Go1 dimensions, masses and joint limits (primitive geoms,
feet-only contacts on flat ground; nothing is downloaded), and the legs' analytic kinematics. ``trot``: a
batched low-level controller that tracks (v, omega) commands. ``world``: the two as one MuJoCo black box (the
state layout, the settled stance, a 3D model view). The task system is ``safegil_data.systems.quadruped``.
"""
