"""What the adversary rolls out: a System's own model, or a black-box simulator (``mujoco_rollout``).

Both present the MPPI kernel the same face (``safegil_data.mppi.RolloutModel``): states, a control box and
``min_margin_along(x0, controls, scenes)``. A system names the ones it offers in ``adversary_dynamics()``.
"""
