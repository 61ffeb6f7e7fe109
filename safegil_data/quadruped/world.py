"""The Go1-class robot and its trot as one MuJoCo world: the black box that episodes and the adversary step.

The task state of the quadruped is its full physics state and the trot's memory, ordered so that the planar
position leads (every stage reads ``x[:, :2]`` as the position): qpos (19), qvel (18), time, trot memory (6).
``lift`` and ``project`` reorder it to and from ``mjSTATE_FULLPHYSICS`` + memory, the layout of
``worlds.mujoco_rollout``; nothing is lost either way.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import torch

from safegil_data.quadruped.model import LEGS, quadruped_mjcf, set_down
from safegil_data.quadruped.trot import Trot

JOINT_NAMES = tuple(f"{leg}_{joint}" for leg, _, _ in LEGS for joint in ("hip", "thigh", "calf"))
QPOS_NAMES = ("px_m", "py_m", "pz_m", "qw", "qx", "qy", "qz", *(f"{j}_rad" for j in JOINT_NAMES))
QVEL_NAMES = ("vx_m_s", "vy_m_s", "vz_m_s", "wx_body_rad_s", "wy_body_rad_s", "wz_body_rad_s",
              *(f"{j}_rad_s" for j in JOINT_NAMES))
MEMORY_NAMES = ("trot_phase", "trot_command_v_m_s", "trot_command_omega_rad_s", "trot_measured_v_m_s",
                "trot_measured_omega_rad_s", "trot_measured_lateral_m_s")
STATE_NAMES = (*QPOS_NAMES, *QVEL_NAMES, "time_s", *MEMORY_NAMES)
NQ, NV = len(QPOS_NAMES), len(QVEL_NAMES)
TIME = NQ + NV  # index of the time in the task state
SETTLE_COMMANDS = 10  # the start state: standing still this many commands after being set down


def to_world(x: torch.Tensor) -> torch.Tensor:
    """Task states (..., 44) -> world states (..., 44): time, qpos, qvel, then the trot's memory."""
    return torch.cat((x[..., TIME:TIME + 1], x[..., :TIME], x[..., TIME + 1:]), dim=-1)


def to_task(w: torch.Tensor) -> torch.Tensor:
    """World states (..., 44) -> task states (..., 44); the inverse of ``to_world``."""
    return torch.cat((w[..., 1:TIME + 1], w[..., :1], w[..., TIME + 1:]), dim=-1)


def build(command_period_s: float, margin: Callable, u_low: torch.Tensor, u_high: torch.Tensor,
          nthread: int | None = None):
    """The robot with its trot as a ``MujocoDynamics`` world whose states are reordered task states."""
    import mujoco

    from safegil_data.worlds.mujoco_rollout import MujocoDynamics, state_layout

    model = mujoco.MjModel.from_xml_string(quadruped_mjcf())
    controller = Trot(state_layout(model), command_period_s=command_period_s)
    return MujocoDynamics("quadruped_mujoco", model, controller, control_names=("v_m_s", "omega_rad_s"),
                          u_low=u_low, u_high=u_high, margin=lambda w, scenes: margin(to_task(w), scenes),
                          lift=to_world, project=to_task, nthread=nthread)


def settled_stance(world) -> np.ndarray:
    """(44,) float64 task state: the robot set down on its feet at the origin, heading +x, then standing (trotting
    in place) for ``SETTLE_COMMANDS`` commands; time reset to 0."""
    initial = np.zeros(world.rollout.width)
    initial[:world.rollout.nstate] = set_down(world.rollout.model)
    settled = world.rollout.run(initial[None], np.zeros((1, SETTLE_COMMANDS, 2)))[0, -1]  # (width,)
    state = to_task(torch.from_numpy(settled)).numpy().copy()
    state[0:2] = 0.0  # the stance's small drift is not part of where the robot starts
    state[TIME] = 0.0
    return state


def placed(stance: np.ndarray, px: float, py: float, yaw: float) -> np.ndarray:
    """The stance moved to (px, py) and turned to ``yaw`` (its quaternion and world-frame velocity rotated)."""
    state = stance.copy()
    c, s = math.cos(yaw / 2), math.sin(yaw / 2)
    w, x, y, z = stance[3:7]
    state[3:7] = (c * w - s * z, c * x - s * y, c * y + s * x, c * z + s * w)  # q_yaw * q
    vx, vy = stance[NQ], stance[NQ + 1]
    state[NQ], state[NQ + 1] = math.cos(yaw) * vx - math.sin(yaw) * vy, math.sin(yaw) * vx + math.cos(yaw) * vy
    state[0], state[1] = px, py
    return state


def model_view(model, states: np.ndarray) -> dict[str, np.ndarray]:
    """The geoms of ``model`` (the robot's MjModel) posed along task states (T, 44), for a 3D view: MuJoCo's own
    kinematics of each frame.

    Returns ``trunk_center`` (T, 3), ``trunk_quat_xyzw`` (T, 4), ``trunk_half_size`` (3,), ``legs`` (T, C, 2, 3)
    the end points of the leg capsules, ``feet`` (T, 4, 3) foot centers in LEGS order.
    """
    import mujoco

    data = mujoco.MjData(model)
    box = int(np.flatnonzero(model.geom_type == mujoco.mjtGeom.mjGEOM_BOX)[0])
    capsules = np.flatnonzero(model.geom_type == mujoco.mjtGeom.mjGEOM_CAPSULE)
    feet = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{leg}_foot") for leg, _, _ in LEGS]
    frames = len(states)
    out = {"trunk_center": np.empty((frames, 3)), "trunk_quat_xyzw": np.empty((frames, 4)),
           "trunk_half_size": model.geom_size[box].copy(), "legs": np.empty((frames, len(capsules), 2, 3)),
           "feet": np.empty((frames, len(feet), 3))}
    for t in range(frames):  # one mj_kinematics per recorded frame
        data.qpos[:] = states[t, :NQ]
        mujoco.mj_kinematics(model, data)
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, data.geom_xmat[box])
        out["trunk_center"][t], out["trunk_quat_xyzw"][t] = data.geom_xpos[box], np.roll(quat, -1)
        axis = data.geom_xmat[capsules].reshape(-1, 3, 3)[:, :, 2] * model.geom_size[capsules, 1:2]  # (C, 3)
        out["legs"][t] = np.stack((data.geom_xpos[capsules] - axis, data.geom_xpos[capsules] + axis), axis=1)
        out["feet"][t] = data.geom_xpos[feet]
    return out
