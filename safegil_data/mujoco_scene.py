"""MuJoCo evaluation scenes generated from a scene file: cylinders, floor, arena walls, rangefinder sensors.

The robot is a free body carrying a small sphere and one rangefinder site per ray of the system's sensor
(ToF for the quadrotor, LiDAR for the ground robot). Its pose is set from the evaluated dynamics (a mocap
body would be welded to the world, and MuJoCo skips contacts inside one welded group); MuJoCo gives the range
readings (the sensors) and the contacts (collision). Arena walls are drawn as sites: visible,
never hit by a ray nor touched, as the data's failure set has no walls.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from safegil_data.scenes import Scene, SceneBatch
from safegil_data.systems.task import TaskSystem

ROBOT_RADIUS_M = 0.01  # a contact starts within this distance of a cylinder surface
FLIGHT_HEIGHT_M = 0.5
CYLINDER_HEIGHT_M = 2.0


def floor_and_light(cx: float, cy: float, half_x: float, half_y: float, light_height_m: float) -> str:
    """MJCF worldbody lines: a light above (cx, cy) and a floor plane that nothing collides with."""
    return (f'    <light pos="{cx} {cy} {light_height_m}" dir="0 0 -1"/>\n'
            f'    <geom name="floor" type="plane" size="{half_x} {half_y} 0.1" pos="{cx} {cy} 0" '
            'rgba="0.9 0.9 0.9 1" contype="0" conaffinity="0"/>')


def scene_mjcf(scene: Scene, system: TaskSystem) -> str:
    (x0, x1), (y0, y1) = scene.bounds or ((-1.0, 11.0), (-5.0, 5.0))
    cylinders = "\n".join(
        f'    <geom name="cylinder_{i}" type="cylinder" size="{o.radius} {CYLINDER_HEIGHT_M / 2}" '
        f'pos="{o.x} {o.y} {CYLINDER_HEIGHT_M / 2}" rgba="0.6 0.6 0.6 1"/>' for i, o in enumerate(scene.obstacles))
    cx, cy, hx, hy = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2, (y1 - y0) / 2
    walls = "\n".join(f'    <site name="wall_{n}" type="box" size="{sx} {sy} 0.3" pos="{px} {py} 0.3" '
                      f'rgba="0.3 0.3 0.8 0.3"/>'
                      for n, sx, sy, px, py in (("south", hx, 0.02, cx, y0), ("north", hx, 0.02, cx, y1),
                                                ("west", 0.02, hy, x0, cy), ("east", 0.02, hy, x1, cy)))
    rays = system.ray_angles(torch.zeros(1, system.nx))[0].numpy()  # body-frame angles at zero heading
    sites = "\n".join(
        f'      <site name="ray_{i}" pos="0 0 0" size="0.005" zaxis="{math.cos(a):.6f} {math.sin(a):.6f} 0"/>'
        for i, a in enumerate(rays))
    sensors = "\n".join(f'    <rangefinder name="range_{i}" site="ray_{i}" cutoff="{system.ray_max_range_m}"/>'
                        for i in range(len(rays)))
    return f"""<mujoco model="{scene.name}">
  <option timestep="{system.dt}"/>
  <worldbody>
{floor_and_light(cx, cy, hx + 2, hy + 2, 8.0)}
{cylinders}
{walls}
    <body name="robot" pos="0 0 {FLIGHT_HEIGHT_M}">
      <freejoint name="robot"/>
      <geom name="robot" type="sphere" size="{ROBOT_RADIUS_M}" rgba="1 0.5 0 1"/>
{sites}
    </body>
  </worldbody>
  <sensor>
{sensors}
  </sensor>
</mujoco>
"""


class MujocoScene:
    """One compiled model; ``sense(positions, headings)`` -> ranges (B, R) and contact flags (B,)."""

    def __init__(self, scene: Scene, system: TaskSystem) -> None:
        import mujoco

        self.mujoco = mujoco
        self.system = system
        self.model = mujoco.MjModel.from_xml_string(scene_mjcf(scene, system))
        self.data = mujoco.MjData(self.model)
        self.robot_geom = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "robot")
        self.rays = len(system.ray_angles(torch.zeros(1, system.nx))[0])
        self.rotates = system.rays_rotate_with_body

    def sense(self, positions: np.ndarray, headings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mujoco, data = self.mujoco, self.data
        ranges = np.empty((len(positions), self.rays), np.float32)
        contact = np.zeros(len(positions), bool)
        for b, ((px, py), yaw) in enumerate(zip(positions, headings, strict=True)):  # MuJoCo: one pose at a time
            yaw = yaw if self.rotates else 0.0
            data.qpos[:7] = (px, py, FLIGHT_HEIGHT_M, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
            mujoco.mj_forward(self.model, data)
            readings = data.sensordata[: self.rays]
            ranges[b] = np.where(readings < 0, self.system.ray_max_range_m, readings)
            geoms = np.stack([data.contact.geom1[: data.ncon], data.contact.geom2[: data.ncon]]) if data.ncon else []
            contact[b] = bool(data.ncon) and bool((np.asarray(geoms) == self.robot_geom).any())
        return ranges, contact


class MujocoSceneSensors:
    """A system's sensors in a MuJoCo scene: rangefinder readings replace the analytic rays and contacts decide
    collision (the margin keeps its magnitude, its sign comes from the contact); the rest of the observation is the
    system's own. ``system.mujoco_sensor_noise`` (the std of the ranges in m, then of the rest) adds Gaussian
    noise from the sensors' own generator, restarted by ``reset(seed)``; a noiseless system draws nothing."""

    def __init__(self, system: TaskSystem, scene: Scene, seed: int = 0) -> None:
        self.system = system
        self.world = MujocoScene(scene, system)
        self.range_noise_m, self.other_noise = system.mujoco_sensor_noise
        self.rng = np.random.default_rng(seed)

    def reset(self, seed: int | None) -> None:
        if seed is not None:
            self.rng = np.random.default_rng(seed)

    def sense(self, x: torch.Tensor, scenes: SceneBatch, goals: torch.Tensor, rows: torch.Tensor):
        x_np = x.cpu().numpy()
        heading = x_np[:, 2] if self.world.rotates else np.zeros(len(x_np), np.float32)
        ranges, contact = self.world.sense(x_np[:, :2], heading)  # (A, R), (A,)
        rest = self.system.observe(x, scenes, goals)[:, self.world.rays:].cpu().numpy()  # (A, n_obs - R)
        if self.range_noise_m:
            ranges = np.clip(ranges + self.rng.normal(0.0, self.range_noise_m, ranges.shape), 0.0,
                             self.system.ray_max_range_m)
        if self.other_noise:
            rest = rest + self.rng.normal(0.0, self.other_noise, rest.shape)
        obs = torch.from_numpy(np.concatenate((ranges, rest), axis=1).astype(np.float32)).to(x.device)
        return obs, signed_by_contact(self.system.margin(x[:, None], scenes)[:, 0], contact)


def signed_by_contact(margin: torch.Tensor, contact: np.ndarray) -> torch.Tensor:
    magnitude = margin.abs().clamp(min=1e-6)  # (B,)
    return torch.where(torch.from_numpy(contact).to(margin.device), -magnitude, magnitude)
