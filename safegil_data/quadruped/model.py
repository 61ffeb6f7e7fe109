"""The Go1-class MJCF and the analytic kinematics of its 3-joint legs.

Dimensions follow the published Go1 (Unitree): trunk 0.376 x 0.094 x 0.114 m and 5.2 kg, hips at
(+-0.1881, +-0.04675) m, a 0.08 m hip offset to the thigh plane, 0.213 m thigh and calf, 2 cm feet, about
12 kg in all; joint ranges and torque limits (23.7 N m hip and thigh, 35.55 N m knee) as published. The
joints are driven by MuJoCo position actuators, the joint PD of the real robot's low-level loop.
"""

from __future__ import annotations

import numpy as np

HIP_X_M, HIP_Y_M = 0.1881, 0.04675  # hip joints from the trunk center
HIP_OFFSET_M = 0.08  # the thigh plane from the hip joint, sideways
THIGH_M, CALF_M = 0.213, 0.213
FOOT_RADIUS_M = 0.02
STAND_HEIGHT_M = 0.27  # trunk center above the feet when standing
LEGS = (("FR", 1, -1), ("FL", 1, 1), ("RR", -1, -1), ("RL", -1, 1))  # name, front (+1) / rear, left (+1) / right
KP_N_M_RAD, KV_N_M_S_RAD = 100.0, 2.0  # joint PD of the position actuators
PHYSICS_DT_S = 0.002
TORQUE_LIMITS_N_M = (23.7, 23.7, 35.55)  # hip, thigh, calf


def hips() -> np.ndarray:
    """(4, 3) hip joint positions in the trunk frame, in LEGS order."""
    return np.array([[front * HIP_X_M, side * HIP_Y_M, 0.0] for _, front, side in LEGS])


def sides() -> np.ndarray:
    return np.array([side for _, _, side in LEGS], float)  # (4,) +1 left, -1 right


def quadruped_mjcf(kp: float = KP_N_M_RAD, kv: float = KV_N_M_S_RAD) -> str:
    legs, actuators = [], []
    for name, front, side in LEGS:
        legs.append(f"""
      <body name="{name}_hip" pos="{front * HIP_X_M} {side * HIP_Y_M} 0">
        <inertial pos="0 {side * 0.01} 0" mass="0.591" diaginertia="0.0005 0.0006 0.0004"/>
        <joint name="{name}_hip_joint" axis="1 0 0" range="-0.863 0.863"/>
        <geom type="cylinder" size="0.04 0.02" quat="0.7071 0.7071 0 0" contype="0" conaffinity="0"/>
        <body name="{name}_thigh" pos="0 {side * HIP_OFFSET_M} 0">
          <inertial pos="0 0 -0.03" mass="0.92" diaginertia="0.0047 0.0046 0.0008"/>
          <joint name="{name}_thigh_joint" axis="0 1 0" range="-0.686 4.501"/>
          <geom type="capsule" fromto="0 0 0 0 0 -{THIGH_M}" size="0.022" contype="0" conaffinity="0"/>
          <body name="{name}_calf" pos="0 0 -{THIGH_M}">
            <inertial pos="0 0 -0.1" mass="0.195" diaginertia="0.0011 0.0011 0.00003"/>
            <joint name="{name}_calf_joint" axis="0 1 0" range="-2.818 -0.888"/>
            <geom type="capsule" fromto="0 0 0 0 0 -{CALF_M - FOOT_RADIUS_M}" size="0.012" contype="0"
                  conaffinity="0"/>
            <geom name="{name}_foot" type="sphere" pos="0 0 -{CALF_M}" size="{FOOT_RADIUS_M}" contype="1"
                  conaffinity="1" friction="0.8 0.02 0.01" condim="3"/>
          </body>
        </body>
      </body>""")
        for joint, limit in zip(("hip", "thigh", "calf"), TORQUE_LIMITS_N_M, strict=True):
            actuators.append(f'    <position name="{name}_{joint}" joint="{name}_{joint}_joint" kp="{kp}" kv="{kv}" '
                             f'forcerange="-{limit} {limit}"/>')
    return f"""<mujoco model="go1_class">
  <compiler angle="radian"/>
  <option timestep="{PHYSICS_DT_S}" integrator="implicitfast"/>
  <worldbody>
    <geom name="floor" type="plane" size="50 50 0.1" contype="1" conaffinity="1" friction="0.8 0.02 0.01"/>
    <body name="trunk" pos="0 0 {STAND_HEIGHT_M + 0.02}">
      <freejoint name="root"/>
      <inertial pos="0.0116 0.0006 -0.0031" mass="5.204" diaginertia="0.0168 0.0630 0.0717"/>
      <geom type="box" size="0.1881 0.04675 0.057" contype="0" conaffinity="0"/>{''.join(legs)}
    </body>
  </worldbody>
  <actuator>
{chr(10).join(actuators)}
  </actuator>
</mujoco>
"""


def yaw_of(pose):
    """Heading (...) of poses (..., >= 7) whose quaternion (w, x, y, z) sits at 3:7 (a free joint's qpos, the
    quadruped's task state), numpy or torch."""
    w, qx, qy, qz = pose[..., 3], pose[..., 4], pose[..., 5], pose[..., 6]
    if isinstance(pose, np.ndarray):
        lib = np
    else:  # this module stays importable without torch
        import torch as lib
    return lib.arctan2(2 * (w * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))


def set_down(model) -> np.ndarray:
    """(nstate,) the full physics state (``mjSTATE_FULLPHYSICS``) of ``model`` with the robot just above the floor
    at the origin, heading +x, legs at the standing angles: where every walk starts."""
    import mujoco

    data = mujoco.MjData(model)
    data.qpos[2], data.qpos[3], data.qpos[7:] = STAND_HEIGHT_M + 0.02, 1.0, standing_joints()
    mujoco.mj_forward(model, data)
    state = np.empty(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_getState(model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    return state


def leg_ik(p: np.ndarray, side: float) -> np.ndarray:
    """Foot positions p (M, 3) relative to the hip joint, trunk axes -> joint angles (M, 3): hip, thigh, calf.

    The knee bends backward (calf angle < 0); a target out of reach is clipped to the straight leg.
    """
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    l1 = side * HIP_OFFSET_M
    r2 = np.maximum(y * y + z * z - l1 * l1, 1e-6)
    r = np.sqrt(r2)  # the leg's length in the thigh plane, downward
    hip = np.arctan2(z * l1 + y * r, y * l1 - z * r)
    knee_cos = np.clip((x * x + r2 - THIGH_M**2 - CALF_M**2) / (2 * THIGH_M * CALF_M), -1, 1)
    calf = -np.arccos(knee_cos)
    thigh = np.arctan2(-x, r) - np.arctan2(CALF_M * np.sin(calf), THIGH_M + CALF_M * np.cos(calf))
    return np.stack((hip, thigh, calf), axis=1)


def leg_fk(q: np.ndarray, side: float) -> np.ndarray:
    """Joint angles (M, 3) -> foot positions (M, 3) relative to the hip joint, trunk axes."""
    hip, thigh, calf = q[:, 0], q[:, 1], q[:, 2]
    l1 = side * HIP_OFFSET_M
    x = -THIGH_M * np.sin(thigh) - CALF_M * np.sin(thigh + calf)
    down = -THIGH_M * np.cos(thigh) - CALF_M * np.cos(thigh + calf)
    return np.stack((x, l1 * np.cos(hip) - down * np.sin(hip), l1 * np.sin(hip) + down * np.cos(hip)), axis=1)


def standing_joints() -> np.ndarray:
    """(12,) joint angles with every foot under its hip at the standing height."""
    return np.concatenate([leg_ik(np.array([[0.0, side * HIP_OFFSET_M, -STAND_HEIGHT_M]]), side)[0]
                           for _, _, side in LEGS])
