"""The reduced-order ground robot of the paper's quadruped study (Sec. IV-B): a unicycle with LiDAR."""

from __future__ import annotations

import math

import numpy as np
import torch

from safegil_data.mppi import MPPIConfig
from safegil_data.navigation import GridSpec, sample_field
from safegil_data.registry import register_system
from safegil_data.scenes import Obstacle, Scene, SceneBatch, cylinder_margin
from safegil_data.systems.dubins import wrap_angle
from safegil_data.systems.planar import exclusive_cumsum, min_cylinder_margin, ray_ranges
from safegil_data.systems.task import ExpertConfig, Preset, TaskSystem

LIDAR_RAYS = 54
LIDAR_FOV_RAD = math.radians(270.0)
LIDAR_MAX_RANGE_M = 5.0


@register_system("unicycle")
class Unicycle(TaskSystem):
    """x = (px, py, theta, v, omega): pose and the last applied command (what odometry reports).

    u = (v, omega) in [-0.5, 1.5] m/s x [-1, 1] rad/s, dt = 0.1 s: p' = p + dt * v * (cos, sin)(theta),
    theta' = theta + dt * omega. Four cylinders with centers in [2.5, 7.5] x [-2, 2] m and radius in
    [0.1, 1.0] m; start (0, 0) facing the goal (10, 0). The policy sees 54 LiDAR ranges over 270 degrees
    (max 5 m), the goal in the robot frame, and (v, omega).
    """

    name = "unicycle"
    state_names = ("px_m", "py_m", "theta_rad", "v_m_s", "omega_rad_s")
    forward_speed_state = "v_m_s"
    control_names = ("v_m_s", "omega_rad_s")
    observation_names = (*(f"lidar_{i:02d}_m" for i in range(LIDAR_RAYS)), "goal_x_body_m", "goal_y_body_m",
                         "v_m_s", "omega_rad_s")
    goal_radius_m = 0.5  # success within this distance of the goal
    preset = Preset(
        d_bar_max_fraction=0.7,
        adversary=MPPIConfig(num_samples=500, horizon=40, top_k=10),  # 4 s at dt = 0.1 s
        expert=ExpertConfig(num_samples=256, horizon=30, temperature=0.05, noise_std=0.5),
        max_steps=400,
        task="drive to the goal without touching the cylinders",
    )
    grid = GridSpec(bounds=((-1.0, 11.0), (-4.0, 4.0)), resolution_m=0.1)
    # Expert cost: cost-to-go (m) around the cylinders at the plan's middle and end, a soft clearance buffer and
    # a hard collision penalty, and a little against reversing.
    collision_buffer_m = 0.3
    buffer_weight = 20.0
    collision_penalty = 1000.0
    reverse_weight = 0.5

    def __init__(self, dt: float = 0.1) -> None:
        self.dt = float(dt)
        super().__init__(torch.tensor([-0.5, -1.0]), torch.tensor([1.5, 1.0]))

    def step(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        theta = x[..., 2]  # (...)
        v, omega = u[..., 0], u[..., 1]  # (...)
        return torch.stack((x[..., 0] + self.dt * v * torch.cos(theta), x[..., 1] + self.dt * v * torch.sin(theta),
                            wrap_angle(theta + self.dt * omega), v, omega), dim=-1)  # (..., 5)

    def margin(self, x: torch.Tensor, scenes: SceneBatch) -> torch.Tensor:
        return cylinder_margin(x[..., :2], scenes)  # (B, ...)

    def _offsets(self, x0: torch.Tensor, controls: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        v = controls[..., 0].transpose(1, 2)  # (B, H, N)
        omega = controls[..., 1].transpose(1, 2)  # (B, H, N)
        heading = exclusive_cumsum(omega, dim=1).mul_(self.dt).add_(x0[:, None, 2, None])  # (B, H, N) theta_k
        offset_x = torch.cos(heading).mul_(v).cumsum_(dim=1).mul_(self.dt)  # (B, H, N) px_{k+1} - px_0
        offset_y = heading.sin_().mul_(v).cumsum_(dim=1).mul_(self.dt)  # (B, H, N)
        return offset_x, offset_y

    def min_margin_along(self, x0: torch.Tensor, controls: torch.Tensor, scenes: SceneBatch) -> torch.Tensor:
        offset_x, offset_y = self._offsets(x0, controls)  # (B, H, N) each
        return min_cylinder_margin(offset_x, offset_y, x0[:, :2], self.margin(x0, scenes), scenes)  # (B, N)

    def expert_cost(self, x0, controls, scenes, task):
        offset_x, offset_y = self._offsets(x0, controls)  # (B, H, N) each
        worst = min_cylinder_margin(offset_x, offset_y, x0[:, :2], self.margin(x0, scenes), scenes)  # (B, N)
        mid = offset_x.shape[1] // 2
        px = torch.cat((offset_x[:, mid - 1], offset_x[:, -1]), dim=1) + x0[:, 0, None]  # (B, 2N)
        py = torch.cat((offset_y[:, mid - 1], offset_y[:, -1]), dim=1) + x0[:, 1, None]  # (B, 2N)
        to_go = sample_field(task.fields, self.grid, px, py).reshape(x0.shape[0], 2, -1)  # (B, 2, N)
        reverse = controls[..., 0].clamp(max=0).neg().mean(dim=2)  # (B, N) mean reverse speed
        return (to_go.sum(dim=1) + self.buffer_weight * (self.collision_buffer_m - worst).clamp(min=0)
                + self.collision_penalty * (worst <= 0) + self.reverse_weight * reverse)  # (B, N)

    def sample_scene(self, rng: np.random.Generator) -> Scene:
        centers = rng.uniform([2.5, -2.0], [7.5, 2.0], size=(4, 2))
        radii = rng.uniform(0.1, 1.0, size=4)
        obstacles = tuple(Obstacle(float(x), float(y), float(r)) for (x, y), r in zip(centers, radii, strict=True))
        return Scene(obstacles, bounds=((-1.0, 11.0), (-4.0, 4.0)), start=(0.0, 0.0, 0.0), goal=(10.0, 0.0),
                     name="unicycle_random")

    def sample_start(self, rng: np.random.Generator, scene: Scene) -> np.ndarray:
        start = scene.start if scene.start is not None else (0.0, 0.0, 0.0)
        x = np.zeros(self.nx, np.float32)
        x[: len(start[:3])] = start[:3]
        return x

    def evaluation_starts(self, scene: Scene, count: int) -> np.ndarray:
        low, high = scene.extra.get("start_y_range", (-2.0, 2.0))
        starts = np.zeros((count, self.nx), np.float32)
        starts[:, 1] = np.linspace(low, high, count)
        return starts

    def goal_of(self, scene: Scene) -> np.ndarray:
        return np.asarray(scene.goal if scene.goal is not None else (10.0, 0.0), np.float32)[:2]

    def success(self, x: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        return torch.hypot(x[:, 0] - goals[:, 0], x[:, 1] - goals[:, 1]) < self.goal_radius_m  # (B,)

    ray_max_range_m = LIDAR_MAX_RANGE_M

    def ray_angles(self, x: torch.Tensor) -> torch.Tensor:
        fan = torch.linspace(-LIDAR_FOV_RAD / 2, LIDAR_FOV_RAD / 2, LIDAR_RAYS, device=x.device)  # (R,)
        return x[:, 2, None] + fan  # (B, R)

    def disturbance_vector(self, x: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
        c, s = torch.cos(x[:, 2]), torch.sin(x[:, 2])  # (B,)
        # dv along the heading; domega as a sideways push (1 rad/s drawn as 1 m)
        return torch.stack((d[:, 0] * c - d[:, 1] * s, d[:, 0] * s + d[:, 1] * c), dim=1)  # (B, 2)

    def observe(self, x: torch.Tensor, scenes: SceneBatch, goals: torch.Tensor) -> torch.Tensor:
        ranges = ray_ranges(x[:, :2], self.ray_angles(x), scenes, LIDAR_MAX_RANGE_M)  # (B, R)
        c, s = torch.cos(x[:, 2]), torch.sin(x[:, 2])  # (B,)
        dx, dy = goals[:, 0] - x[:, 0], goals[:, 1] - x[:, 1]  # (B,)
        goal_body = torch.stack((c * dx + s * dy, -s * dx + c * dy), dim=1)  # (B, 2)
        return torch.cat((ranges, goal_body, x[:, 3:5]), dim=1)  # (B, 58)
