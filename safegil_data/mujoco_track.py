"""A MuJoCo scene generated from a race track: a wall along both edges, the car, and its LiDAR.

Walls are boxes whose inner faces lie on the track's edge segments. The LiDAR is the F1TENTH scan, 1080 beams
over 270 degrees, cast with MuJoCo's ray API (``mj_multiRay``) from the car; the policy gets every 10th beam.
Collision comes from MuJoCo contacts between the car's marker sphere and the walls.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from safegil_data.mujoco_scene import floor_and_light, signed_by_contact
from safegil_data.scenes import SceneBatch
from safegil_data.systems.racecar import LIDAR_DOWNSAMPLE, LIDAR_MAX_RANGE_M, Racecar, lidar_angles
from safegil_data.tracks import Track

WALL_HEIGHT_M = 0.3
WALL_THICKNESS_M = 0.5  # thicker than a step at top speed (20 m/s x 0.01 s), so the car cannot pass through
LIDAR_HEIGHT_M = 0.1
CAR_MARKER_RADIUS_M = 0.01  # a contact starts within this distance of a wall


def track_mjcf(track: Track) -> str:
    walls = []
    tangents = np.concatenate([track.tangents()] * 2)  # (2P, 2) the driving direction at each edge segment
    for i, (x0, y0, x1, y1) in enumerate(track.edge_segments()):
        if (x1 - x0) * tangents[i, 0] + (y1 - y0) * tangents[i, 1] <= 0:
            # In a hairpin tighter than the track is wide the inner edge folds back over itself; the folded
            # part runs against the driving direction and lies on the drivable band, so it gets no wall.
            continue
        length = math.hypot(x1 - x0, y1 - y0)
        angle = math.atan2(y1 - y0, x1 - x0)
        side = -1.0 if i < len(track.centerline) else 1.0  # right edge: the wall lies to its right
        # the box's inner face is the segment: shift its center half a thickness away from the track
        nx, ny = -math.sin(angle) * side, math.cos(angle) * side
        cx = (x0 + x1) / 2 + nx * WALL_THICKNESS_M / 2
        cy = (y0 + y1) / 2 + ny * WALL_THICKNESS_M / 2
        walls.append(f'    <geom name="wall_{i}" type="box" size="{length / 2:.6f} {WALL_THICKNESS_M / 2} '
                     f'{WALL_HEIGHT_M / 2}" pos="{cx:.6f} {cy:.6f} {WALL_HEIGHT_M / 2}" '
                     f'euler="0 0 {angle:.8f}" rgba="0.8 0.2 0.2 1"/>')
    (x0, x1), (y0, y1) = track.bounds(2.0)
    cx, cy, hx, hy = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2, (y1 - y0) / 2
    wall_lines = "\n".join(walls)
    return f"""<mujoco model="{track.name}">
  <compiler angle="radian"/>
  <worldbody>
{floor_and_light(cx, cy, hx, hy, 20.0)}
{wall_lines}
    <body name="car" pos="0 0 {LIDAR_HEIGHT_M}">
      <freejoint name="car"/>
      <geom name="car" type="sphere" size="{CAR_MARKER_RADIUS_M}" rgba="1 0.5 0 1"/>
    </body>
  </worldbody>
</mujoco>
"""


class MujocoTrack:
    """One compiled track; ``scan(poses)`` -> full 1080-beam ranges (B, 1080) and contact flags (B,)."""

    def __init__(self, track: Track) -> None:
        import mujoco

        self.mujoco = mujoco
        self.model = mujoco.MjModel.from_xml_string(track_mjcf(track))
        self.data = mujoco.MjData(self.model)
        self.car_body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "car")
        self.car_geom = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "car")
        self.fan = lidar_angles(full=True).double().numpy()  # (1080,) body frame
        self.geomid = np.zeros(len(self.fan), np.int32)
        self.dist = np.zeros(len(self.fan), np.float64)

    def scan(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """poses (B, 3) x, y, heading -> ranges (B, 1080) m capped at the max range, contact (B,) bool."""
        mujoco, data = self.mujoco, self.data
        ranges = np.empty((len(poses), len(self.fan)), np.float32)
        contact = np.zeros(len(poses), bool)
        for b, (px, py, yaw) in enumerate(poses):  # MuJoCo: one pose at a time
            data.qpos[:7] = (px, py, LIDAR_HEIGHT_M, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
            mujoco.mj_forward(self.model, data)
            angles = yaw + self.fan
            vec = np.stack((np.cos(angles), np.sin(angles), np.zeros_like(angles)), axis=1).ravel()
            mujoco.mj_multiRay(self.model, data, np.array([px, py, LIDAR_HEIGHT_M]), vec, None, 1, self.car_body,
                               self.geomid, self.dist, None, len(self.fan), LIDAR_MAX_RANGE_M)
            ranges[b] = np.where(self.dist < 0, LIDAR_MAX_RANGE_M, np.minimum(self.dist, LIDAR_MAX_RANGE_M))
            if data.ncon:
                geoms = np.stack([data.contact.geom1[: data.ncon], data.contact.geom2[: data.ncon]])
                contact[b] = bool((geoms == self.car_geom).any())
        return ranges, contact


class MujocoTrackSensors:
    """The car's LiDAR from MuJoCo's ray casting on the track and collision from contacts with the walls (the
    margin keeps its magnitude, its sign comes from the contact)."""

    def __init__(self, system: Racecar) -> None:
        self.system = system
        self.world = MujocoTrack(system.track)

    def reset(self, seed: int | None) -> None:
        pass  # noiseless: nothing to reseed

    def sense(self, x: torch.Tensor, scenes: SceneBatch, goals: torch.Tensor, rows: torch.Tensor):
        ranges, contact = self.world.scan(x[:, :3].cpu().double().numpy())
        obs = torch.from_numpy(ranges[:, ::LIDAR_DOWNSAMPLE].copy()).to(x.device)  # (B, 108)
        return obs, signed_by_contact(self.system.margin(x[:, None], scenes)[:, 0], contact)
