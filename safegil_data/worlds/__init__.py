"""The worlds: what the adversary rolls out, and what episodes run in, for collection and evaluation alike.

A world is a System's own model or a black-box simulator (``mujoco_rollout``). Both present the MPPI kernel the
same face (``safegil_data.mppi.RolloutModel``): states, a control box and ``min_margin_along(x0, controls,
scenes)``. A system names the ones it offers in ``adversary_dynamics()`` and ``worlds()``; ``sensed`` puts a world
and a set of sensors together into what evaluation runs a policy in (``evaluation_worlds()``).
"""
