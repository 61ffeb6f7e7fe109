"""A full 6-DoF MuJoCo quadrotor, the sim-to-real stand-in of the paper's Sec. IV-D, as a world of the quadrotor.

A Crazyflie-sized free body (27 g) with four rotor thrusts and an onboard cascade (altitude hold at the flight
height, attitude PD tracking the commanded roll and pitch, yaw held at 0) running at the physics rate between
the pool's steps. The policy still commands (roll, pitch) at 15 Hz. The same world serves the adversary's rollouts,
collection (`--dynamics mujoco`) and evaluation (`eval --dynamics mujoco`, where MuJoCo's rangefinders and contacts
in the scene, with noise, are the sensors: ``safegil_data.mujoco_scene.MujocoSceneSensors``).
"""

from __future__ import annotations

import numpy as np
import torch

from safegil_data.mujoco_scene import FLIGHT_HEIGHT_M
from safegil_data.scenes import SceneBatch
from safegil_data.systems.quadrotor import GRAVITY_M_S2, PlanarQuadrotor

MASS_KG = 0.027
INERTIA_KG_M2 = (1.4e-5, 1.4e-5, 2.17e-5)
ARM_M = 0.0325  # rotor offset along x and y (x configuration)
MAX_ROTOR_THRUST_N = 0.15
YAW_TORQUE_PER_N = 0.006  # N m of reaction torque per N of thrust
PHYSICS_DT_S = 0.002
BODY_RADIUS_M = 0.01  # the collision sphere, as in the kinematic scene
# Inner loops: natural frequency and damping of attitude, altitude and yaw.
ATTITUDE_WN, ATTITUDE_ZETA = 25.0, 0.8
ALTITUDE_WN, ALTITUDE_ZETA = 5.0, 1.0
YAW_WN, YAW_ZETA = 8.0, 1.0
ROTORS = ((ARM_M, -ARM_M, 1.0), (-ARM_M, -ARM_M, -1.0), (-ARM_M, ARM_M, 1.0), (ARM_M, ARM_M, -1.0))  # x, y, spin


def quadrotor_mjcf() -> str:
    """One quadrotor in free flight: no scene geometry (the margin measures the distance to a scene's cylinders,
    and evaluation's sensors have a scene model of their own), so one model serves every scene."""
    ixx, iyy, izz = INERTIA_KG_M2
    rotors = "\n".join(f'        <site name="rotor_0_{r}" pos="{x} {y} 0" size="0.01"/>'
                       for r, (x, y, _) in enumerate(ROTORS))
    actuators = "\n".join(f'    <general site="rotor_0_{r}" gear="0 0 1 0 0 {spin * YAW_TORQUE_PER_N}" '
                          f'ctrllimited="true" ctrlrange="0 {MAX_ROTOR_THRUST_N}"/>'
                          for r, (_, _, spin) in enumerate(ROTORS))
    return f"""<mujoco model="quadrotor_free_flight">
  <option timestep="{PHYSICS_DT_S}" gravity="0 0 -{GRAVITY_M_S2}"/>
  <worldbody>
    <geom name="floor" type="plane" size="11.0 11.0 0.1" contype="0" conaffinity="0"/>

      <body name="quad_0" pos="0 0 {FLIGHT_HEIGHT_M}">
        <freejoint name="quad_0"/>
        <inertial pos="0 0 0" mass="{MASS_KG}" diaginertia="{ixx} {iyy} {izz}"/>
        <geom name="quad_0" type="sphere" size="{BODY_RADIUS_M}" group="1" contype="2" conaffinity="1"
              mass="0" rgba="1 0.5 0 1"/>
{rotors}
      </body>
  </worldbody>
  <actuator>
{actuators}
  </actuator>
</mujoco>
"""


def _euler(quat: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(B, 4) w, x, y, z -> roll, pitch, yaw (B,) each."""
    w, x, y, z = quat.T
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1, 1))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


_MIX = np.array([[1.0] * 4, [y for _, y, _ in ROTORS], [-x for x, _, _ in ROTORS],
                 [s * YAW_TORQUE_PER_N for _, _, s in ROTORS]])  # rotor thrusts -> (T, tau_x, tau_y, tau_z)
_UNMIX = np.linalg.inv(_MIX)


def cascade_thrusts(qpos: np.ndarray, qvel: np.ndarray, command: np.ndarray) -> np.ndarray:
    """The onboard cascade: qpos (M, 7), qvel (M, 6) of each free body, command (M, 2) roll, pitch (rad) ->
    rotor thrusts (M, 4) in N. Altitude hold at the flight height, attitude PD, yaw held at 0."""
    roll, pitch, yaw = _euler(qpos[:, 3:7])
    rates = qvel[:, 3:6]  # body-frame angular velocity of each free joint
    ixx, iyy, izz = INERTIA_KG_M2
    kp_a, kd_a = ATTITUDE_WN**2, 2 * ATTITUDE_ZETA * ATTITUDE_WN
    kp_z, kd_z = ALTITUDE_WN**2, 2 * ALTITUDE_ZETA * ALTITUDE_WN
    kp_y, kd_y = YAW_WN**2, 2 * YAW_ZETA * YAW_WN
    accel_z = kp_z * (FLIGHT_HEIGHT_M - qpos[:, 2]) - kd_z * qvel[:, 2]
    thrust = MASS_KG * (GRAVITY_M_S2 + accel_z) / np.clip(np.cos(roll) * np.cos(pitch), 0.5, 1.0)
    tau = np.stack((ixx * (kp_a * (command[:, 0] - roll) - kd_a * rates[:, 0]),
                    iyy * (kp_a * (command[:, 1] - pitch) - kd_a * rates[:, 1]),
                    izz * (kp_y * (0.0 - yaw) - kd_y * rates[:, 2])), axis=1)
    wrench = np.concatenate((thrust[:, None], tau), axis=1)  # (M, 4)
    return np.clip(wrench @ _UNMIX.T, 0.0, MAX_ROTOR_THRUST_N)  # (M, 4)


class CascadeController:
    """``cascade_thrusts`` on full physics states of the one-quadrotor model, updated every physics step."""

    physics_steps_per_update = 1  # the onboard loops run at the physics rate
    memory_size = 0  # PD loops on the current state only

    def __init__(self, dt_s: float, layout: dict[str, slice]) -> None:
        self.physics_steps_per_command = max(1, round(dt_s / PHYSICS_DT_S))
        self.qpos, self.qvel = layout["qpos"], layout["qvel"]

    def __call__(self, state: np.ndarray, command: np.ndarray, memory: np.ndarray) -> np.ndarray:
        return cascade_thrusts(state[:, self.qpos], state[:, self.qvel], command)  # (M, 4)


def full_order_dynamics(system: PlanarQuadrotor, nthread: int | None = None):
    """The 6-DoF quadrotor as a world (the adversary's black box, and what episodes can run in): the margin is the
    distance to the scene's cylinders, as for the 4D model."""
    import mujoco

    from safegil_data.worlds.mujoco_rollout import MujocoDynamics, state_layout

    model = mujoco.MjModel.from_xml_string(quadrotor_mjcf())
    layout = state_layout(model)
    qpos, qvel = layout["qpos"], layout["qvel"]
    nstate = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)

    def margin(states: torch.Tensor, scenes: SceneBatch) -> torch.Tensor:
        return system.margin(states[..., qpos][..., 0:2].float(), scenes)  # (B, ...) planar, as l(x) of the task

    def lift(x: torch.Tensor) -> torch.Tensor:
        """(px, py, vx, vy) -> level flight at the flight height, no rotation: where the 4D model's state lies."""
        full = torch.zeros(x.shape[0], nstate, dtype=torch.float64)  # (B, nstate)
        full[:, qpos.start + 0:qpos.start + 2] = x[:, 0:2].double().cpu()
        full[:, qpos.start + 2] = FLIGHT_HEIGHT_M
        full[:, qpos.start + 3] = 1.0  # unit quaternion
        full[:, qvel.start + 0:qvel.start + 2] = x[:, 2:4].double().cpu()
        return full

    def project(states: torch.Tensor) -> torch.Tensor:
        """Full states -> (px, py, vx, vy), float32: the task state of the 4D model."""
        return torch.cat((states[:, qpos][:, 0:2], states[:, qvel][:, 0:2]), dim=1).float()

    return MujocoDynamics("quadrotor_6dof", model, CascadeController(system.dt, layout),
                          control_names=system.control_names, u_low=system.u_low, u_high=system.u_high,
                          margin=margin, lift=lift, project=project, nthread=nthread)
