"""The paper's quadruped case study (Sec. IV-B): a Go1-class robot in MuJoCo walking among cylinders.

The world is the full robot (``safegil_data.quadruped``): 12 joints, a floating base and the model-based trot,
stepped by MuJoCo; its state (physics and the trot's memory) is the task state, so the adversary's samples
copy the whole thing. The expert plans on the unicycle (the reduced-order model of the same task), and its
(v, omega) commands are tracked by the trot.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from safegil_data.mppi import MPPIConfig
from safegil_data.navigation import GridSpec
from safegil_data.quadruped.model import FOOT_RADIUS_M, LEGS, hips, leg_fk, sides, yaw_of
from safegil_data.quadruped.world import (
    JOINT_NAMES,
    NQ,
    STATE_NAMES,
    TIME,
    build,
    placed,
    settled_stance,
)
from safegil_data.registry import register_system
from safegil_data.scenes import Scene, SceneBatch
from safegil_data.systems.planar import ray_ranges
from safegil_data.systems.task import Preset, TaskSystem
from safegil_data.systems.unicycle import LIDAR_FOV_RAD, LIDAR_MAX_RANGE_M, LIDAR_RAYS, Unicycle

FOOTPRINT_HALF_M = (0.3225, 0.14)  # Go1 standing footprint, 0.645 x 0.28 m (legs included), about the trunk center
FALLEN_MARGIN_M = -1.0  # l(x) of a fallen robot: a failure like a collision
EXPERT_CLEARANCE_M = 0.2  # the unicycle expert plans a point: cylinders grow by about the footprint's half-width
CONTACT_HEIGHT_M = FOOT_RADIUS_M + 0.005  # a foot center this close to the floor counts as touching it
MEMORY = TIME + 1  # the trot's memory starts here in the task state


def footprint_margin(x: torch.Tensor, scenes: SceneBatch) -> torch.Tensor:
    """Signed distance (m) from the robot's footprint rectangle to the nearest cylinder; negative when they overlap.

    x (B, ..., >= 7) task states (position and quaternion lead), row b in scene b -> (B, ...).
    """
    batch = x.shape[0]
    flat = x.reshape(batch, -1, x.shape[-1]).float()  # (B, P, nx)
    yaw = yaw_of(flat)  # (B, P)
    c, s = torch.cos(yaw)[..., None], torch.sin(yaw)[..., None]  # (B, P, 1)
    rel_x = scenes.obstacles[:, None, :, 0] - flat[..., 0:1]  # (B, P, M) center relative to the trunk
    rel_y = scenes.obstacles[:, None, :, 1] - flat[..., 1:2]  # (B, P, M)
    along = (c * rel_x + s * rel_y).abs() - FOOTPRINT_HALF_M[0]  # (B, P, M) in the body frame, past the edges
    across = (-s * rel_x + c * rel_y).abs() - FOOTPRINT_HALF_M[1]  # (B, P, M)
    outside = torch.hypot(along.clamp(min=0), across.clamp(min=0))  # (B, P, M)
    inside = torch.maximum(along, across).clamp(max=0)  # (B, P, M) negative depth when the center is inside
    dist = (outside + inside - scenes.obstacles[:, None, :, 2]).masked_fill(~scenes.mask[:, None, :], float("inf"))
    return dist.amin(dim=-1).reshape(x.shape[:-1])  # (B, ...)


@register_system("quadruped")
class Quadruped(TaskSystem):
    """x = the robot's full state (44): qpos, qvel, time, trot memory; u = (v, omega) in [-0.5, 1.5] m/s x
    [-1, 1] rad/s, a command every 0.1 s tracked by the trot at 50 Hz. l(x) = signed distance of the footprint to
    the nearest cylinder, or -1 m once fallen (trunk below 0.15 m or tilted past 60 degrees).

    The task is the unicycle's: four cylinders with centers in [2.5, 7.5] x [-2, 2] m and radius in [0.1, 1.0] m,
    start (0, 0) heading +x, goal (10, 0). The policy sees the paper's 92 values (``observation_names``).
    """

    name = "quadruped"
    state_names = STATE_NAMES
    control_names = ("v_m_s", "omega_rad_s")
    observation_names = (*(f"lidar_{i:02d}_m" for i in range(LIDAR_RAYS)), "goal_x_body_m", "goal_y_body_m",
                         "v_forward_m_s", "v_lateral_m_s", "yaw_rate_rad_s", *(f"{j}_rad" for j in JOINT_NAMES),
                         *(f"{j}_rad_s" for j in JOINT_NAMES), "gravity_x_body", "gravity_y_body", "gravity_z_body",
                         *(f"{leg}_foot_contact" for leg, _, _ in LEGS),
                         "tracked_command_v_m_s", "tracked_command_omega_rad_s")
    forward_speed_state = "trot_measured_v_m_s"
    state_dtype = torch.float64  # MuJoCo's own precision: a float32 copy would not continue the same way
    chunk_sample_steps = 2**19  # sample-steps per pool call chunk (see MujocoDynamics)
    has_model_view = True
    default_dynamics = "mujoco"
    reduced_order_dynamics = "unicycle"
    ray_max_range_m = LIDAR_MAX_RANGE_M
    goal_radius_m = Unicycle.goal_radius_m
    # The adversary's budget setting (N, H, K) for this CPU; the paper's N = 500, H = 200 at 50 Hz (4 s) is
    # N = 500, H = 40, K = 10 at this system's 10 Hz: pass it by flags.
    preset = Preset(
        d_bar_max_fraction=0.7,
        adversary=MPPIConfig(num_samples=32, horizon=10, top_k=5),
        expert=Unicycle.preset.expert,
        max_steps=250,
        task="walk to the goal without touching the cylinders",
    )
    paper_adversary = MPPIConfig(num_samples=500, horizon=40, top_k=10)
    grid: GridSpec = Unicycle.grid
    collision_buffer_m = Unicycle.collision_buffer_m + EXPERT_CLEARANCE_M

    def __init__(self, dt: float = 0.1) -> None:
        self.dt = float(dt)
        super().__init__(torch.tensor([-0.5, -1.0]), torch.tensor([1.5, 1.0]))
        self.expert_model = Unicycle(dt=self.dt)
        self._world = None
        self._stance: np.ndarray | None = None

    def __getstate__(self) -> dict:  # a MuJoCo pool does not travel (Ray); it is rebuilt on first use
        return {**self.__dict__, "_world": None}

    @property
    def world(self):
        """The MuJoCo black box (built on first use: its thread pool lives as long as this system)."""
        if self._world is None:
            self._world = build(self.dt, self.margin, self.u_low, self.u_high)
        return self._world

    def stance(self) -> np.ndarray:
        if self._stance is None:
            self._stance = settled_stance(self.world)
        return self._stance

    def step(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        flat = x.reshape(-1, self.nx)  # (M, nx)
        nxt = self.world.step(self.world.lift(flat), u.reshape(-1, self.nu))  # (M, nx) world layout
        return self.world.project(nxt).reshape(*x.shape[:-1], self.nx).to(x.device)  # float64

    def margin(self, x: torch.Tensor, scenes: SceneBatch) -> torch.Tensor:
        from safegil_data.quadruped.trot import is_fallen

        fallen = is_fallen(x)  # (B, ...)
        return footprint_margin(x, scenes).masked_fill(fallen.to(torch.bool), FALLEN_MARGIN_M)  # (B, ...)

    def min_margin_along(self, x0: torch.Tensor, controls: torch.Tensor, scenes: SceneBatch) -> torch.Tensor:
        """Through the MuJoCo robot: every sample is a copy of the whole state, trot memory included."""
        return self.world.min_margin_along(self.world.lift(x0.double()), controls, scenes)  # (B, N)

    def adversary_dynamics(self):
        """"mujoco": this robot's MuJoCo world (the default); "unicycle": the reduced-order model the expert plans
        on, with the same footprint margin (for checks of the full-order adversary)."""
        return {**self.worlds(), "unicycle": lambda: ReducedOrderAdversary(self)}

    def worlds(self):
        """The robot's MuJoCo world, whose states are this system's (reordered): the same steps as ``step``."""
        return {"mujoco": lambda: self.world}

    mujoco_world = "mujoco"  # its only world (the default evaluation worlds are overridden below all the same)

    def evaluation_worlds(self):
        """The robot is MuJoCo already, with its own LiDAR: ``--dynamics mujoco`` evaluates the same world and
        sensors as the default."""
        from safegil_data.worlds.sensed import ModelPlant

        return {"model": lambda scene, seed: ModelPlant(self), "mujoco": lambda scene, seed: ModelPlant(self)}

    # --- the task: the unicycle's scenes, starts and goal, for the whole robot ---

    def unicycle_state(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 44) -> (B, 5) the reduced-order state (px, py, heading, tracked v, tracked omega), float32."""
        return torch.stack((x[:, 0], x[:, 1], yaw_of(x), x[:, MEMORY + 1], x[:, MEMORY + 2]), dim=1).float()

    def expert_cost(self, x0, controls, scenes, task):
        grown = SceneBatch(torch.cat((scenes.obstacles[..., :2], scenes.obstacles[..., 2:] + EXPERT_CLEARANCE_M),
                                     dim=-1), scenes.mask)
        return self.expert_model.expert_cost(self.unicycle_state(x0), controls, grown, task)  # (B, N)

    def sample_scene(self, rng: np.random.Generator) -> Scene:
        scene = self.expert_model.sample_scene(rng)
        return Scene(scene.obstacles, bounds=scene.bounds, start=scene.start, goal=scene.goal, name="quadruped_random")

    def sample_start(self, rng: np.random.Generator, scene: Scene) -> np.ndarray:
        px, py, yaw = scene.start if scene.start is not None else (0.0, 0.0, 0.0)
        return placed(self.stance(), px, py, yaw)

    def sample_state(self, rng: np.random.Generator, scene: Scene) -> np.ndarray:
        """Mid-stride states: a random pose in the arena (heading within 60 degrees of +x), then 0.5-1.5 s of
        walking on one random command from the box."""
        (x0, x1), (y0, y1) = scene.bounds or self.grid.bounds
        start = placed(self.stance(), rng.uniform(x0 + 1, x1 - 1), rng.uniform(y0 + 1, y1 - 1),
                       rng.uniform(-math.pi / 3, math.pi / 3))
        command = rng.uniform(self.u_low.numpy(), self.u_high.numpy())  # (nu,)
        x = torch.from_numpy(start)[None]  # (1, nx)
        for _ in range(int(rng.integers(5, 16))):
            x = self.step(x, torch.from_numpy(command)[None])
        return x[0].numpy()

    def evaluation_starts(self, scene: Scene, count: int) -> np.ndarray:
        low, high = scene.extra.get("start_y_range", (-2.0, 2.0))
        return np.stack([placed(self.stance(), 0.0, float(y), 0.0) for y in np.linspace(low, high, count)])

    def goal_of(self, scene: Scene) -> np.ndarray:
        return self.expert_model.goal_of(scene)

    def success(self, x: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        return torch.hypot(x[:, 0] - goals[:, 0], x[:, 1] - goals[:, 1]) < self.goal_radius_m  # (B,)

    def ray_angles(self, x: torch.Tensor) -> torch.Tensor:
        fan = torch.linspace(-LIDAR_FOV_RAD / 2, LIDAR_FOV_RAD / 2, LIDAR_RAYS, device=x.device)  # (R,)
        return yaw_of(x).float()[:, None] + fan  # (B, R)

    def disturbance_vector(self, x: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
        return self.expert_model.disturbance_vector(self.unicycle_state(x), d)  # (B, 2)

    def foot_heights(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 4) height of each foot center above the floor, in LEGS order (forward kinematics of the state)."""
        states = x.detach().cpu().double().numpy()  # (B, nx)
        w, qx, qy, qz = states[:, 3:7].T
        third_row = np.stack((2 * (qx * qz - w * qy), 2 * (qy * qz + w * qx), 1 - 2 * (qx * qx + qy * qy)), axis=1)
        heights = np.empty((len(states), 4))
        for leg, (hip, side) in enumerate(zip(hips(), sides(), strict=True)):  # four legs, vectorized over B
            foot = hip + leg_fk(states[:, 7 + 3 * leg:10 + 3 * leg], side)  # (B, 3) in the trunk frame
            heights[:, leg] = states[:, 2] + (third_row * foot).sum(axis=1)
        return torch.from_numpy(heights).to(x.device)

    def observe(self, x: torch.Tensor, scenes: SceneBatch, goals: torch.Tensor) -> torch.Tensor:
        """The 92 values: LiDAR (54), goal in the body frame (2), forward / lateral speed and yaw rate (3), joint
        positions (12) and velocities (12), gravity in the body frame (3), foot contacts (4), and the command the
        trot is tracking (2: the rate-limited previous commands)."""
        position = x[:, :2].float()  # (B, 2)
        ranges = ray_ranges(position, self.ray_angles(x), scenes, LIDAR_MAX_RANGE_M)  # (B, 54)
        yaw = yaw_of(x).float()  # (B,)
        c, s = torch.cos(yaw), torch.sin(yaw)  # (B,)
        dx, dy = goals[:, 0] - position[:, 0], goals[:, 1] - position[:, 1]  # (B,)
        goal_body = torch.stack((c * dx + s * dy, -s * dx + c * dy), dim=1)  # (B, 2)
        vx, vy = x[:, NQ].float(), x[:, NQ + 1].float()  # (B,) world frame
        speeds = torch.stack((c * vx + s * vy, -s * vx + c * vy, x[:, NQ + 5].float()), dim=1)  # (B, 3)
        w, qx, qy, qz = (x[:, i].float() for i in range(3, 7))
        gravity = -torch.stack((2 * (qx * qz - w * qy), 2 * (qy * qz + w * qx), 1 - 2 * (qx * qx + qy * qy)), dim=1)
        contacts = (self.foot_heights(x) < CONTACT_HEIGHT_M).float()  # (B, 4)
        return torch.cat((ranges, goal_body, speeds, x[:, 7:NQ].float(), x[:, NQ + 6:TIME].float(), gravity,
                          contacts, x[:, MEMORY + 1:MEMORY + 3].float()), dim=1)  # (B, 92)

    def recording_extras(self, states: np.ndarray) -> dict:
        """The footprint as drawn in 2D, the feet's contacts and the trunk's height over time, and the robot's
        geoms for a 3D model view. states (T, nx)."""
        from safegil_data.quadruped.world import model_view

        x = torch.from_numpy(np.asarray(states, np.float64))  # (T, nx)
        yaw = yaw_of(x).numpy()  # (T,)
        half_long, half_wide = FOOTPRINT_HALF_M
        corners = np.array([[half_long, half_wide], [-half_long, half_wide], [-half_long, -half_wide],
                            [half_long, -half_wide], [half_long, half_wide]])  # (5, 2) closed, body frame
        c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]  # (T, 1)
        outline = np.stack((c * corners[:, 0] - s * corners[:, 1], s * corners[:, 0] + c * corners[:, 1]), axis=-1)
        contacts = (self.foot_heights(x) < CONTACT_HEIGHT_M).numpy()  # (T, 4)
        series = {f"feet/{leg}_contact": contacts[:, i].astype(np.float64) for i, (leg, _, _) in enumerate(LEGS)}
        series["trunk_height_m"] = states[:, 2].astype(np.float64)
        return {"outline": outline + states[:, None, :2], "series": series,
                "model_view": model_view(self.world.rollout.model, states),
                "contacts": contacts}

    def describe(self) -> dict:
        return {**super().describe(), "simulator": "mujoco", "expert_model": self.expert_model.name,
                "footprint_half_m": list(FOOTPRINT_HALF_M), "fallen_margin_m": FALLEN_MARGIN_M}


class ReducedOrderAdversary:
    """The adversary on the unicycle instead of the robot: the same footprint margin along the unicycle's poses.

    A ``mppi.RolloutModel`` whose samples start from the robot's (px, py, heading)."""

    state_dtype = torch.float32
    chunk_sample_steps = None

    def __init__(self, quadruped: Quadruped) -> None:
        self.quadruped, self.model = quadruped, quadruped.expert_model
        self.name = "quadruped_unicycle"
        self.nx, self.nu, self.control_names = self.model.nx, self.model.nu, self.model.control_names
        self.u_low, self.u_high = self.model.u_low, self.model.u_high
        self.u_center, self.u_half_range = self.model.u_center, self.model.u_half_range

    def adversary_state(self, x: torch.Tensor, world=None) -> torch.Tensor:
        return self.quadruped.unicycle_state(x)  # (B, 5)

    def min_margin_along(self, x0: torch.Tensor, controls: torch.Tensor, scenes: SceneBatch) -> torch.Tensor:
        offset_x, offset_y = self.model._offsets(x0, controls)  # (B, H, N) positions after each command
        heading = x0[:, None, 2, None] + controls[..., 1].transpose(1, 2).cumsum(dim=1) * self.model.dt  # (B, H, N)
        poses = torch.stack((offset_x + x0[:, None, 0, None], offset_y + x0[:, None, 1, None],
                             torch.zeros_like(offset_x), torch.cos(heading / 2), torch.zeros_like(offset_x),
                             torch.zeros_like(offset_x), torch.sin(heading / 2)), dim=-1)  # (B, H, N, 7)
        start = torch.stack((x0[:, 0], x0[:, 1], torch.zeros_like(x0[:, 0]), torch.cos(x0[:, 2] / 2),
                             torch.zeros_like(x0[:, 0]), torch.zeros_like(x0[:, 0]), torch.sin(x0[:, 2] / 2)), dim=-1)
        along = footprint_margin(poses, scenes).amin(dim=1)  # (B, N)
        return torch.minimum(along, footprint_margin(start[:, None], scenes))  # (B, N)

    def describe(self) -> dict:
        return {"name": self.name, "model": self.model.name}
