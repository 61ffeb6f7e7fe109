"""The planar quadrotor of the paper's Crazyflie study (Sec. IV-D), with 8 time-of-flight range sensors."""

from __future__ import annotations

import math

import numpy as np
import torch

from safegil_data.errors import SafegilError
from safegil_data.mppi import MPPIConfig
from safegil_data.navigation import GridSpec, sample_field
from safegil_data.registry import register_system
from safegil_data.scenes import Obstacle, Scene, SceneBatch, cylinder_margin
from safegil_data.systems.planar import exclusive_cumsum, min_cylinder_margin, ray_ranges
from safegil_data.systems.task import ExpertConfig, Preset, TaskSystem

START_CLEARANCE_M = 0.3  # a start needs the first meter ahead this clear: at 1 m/s the quadrotor needs ~0.3 m to stop
START_GRID = np.linspace(0.5, 4.5, 4001)  # start heights (m, 1 mm apart) checked for a scene's clear start

GRAVITY_M_S2 = 9.81
TILT_MAX_RAD = 0.1745  # 10 degrees
TOF_RAYS = 8
TOF_MAX_RANGE_M = 4.0  # VL53L5CX range
TOF_NOISE_M = 0.02  # std of a ToF reading in the MuJoCo evaluation
VELOCITY_NOISE_M_S = 0.05  # std of the optical-flow velocity in the MuJoCo evaluation
MARK_X_M = 4.0


@register_system("quadrotor")
class PlanarQuadrotor(TaskSystem):
    """x = (px, py, vx, vy); u = (roll phi, pitch theta) in [-0.1745, 0.1745] rad, 15 Hz.

    px' = vx, py' = vy, vx' = g tan(theta), vy' = -g tan(phi), explicit Euler. Scenes: 1-10 cylinders with
    centers in [0.5, 4.5]^2 m and radius in [0.1, 0.8] m; start at px = 0 with vx = 1 m/s at a random py;
    success at the 4 m mark. The policy sees 8 ToF ranges at 0, 45, ..., 315 degrees in the world frame (the
    Crazyflie holds its yaw; max 4 m) and (vx, vy): 10 values, as on the real platform.
    """

    name = "quadrotor"
    state_names = ("px_m", "py_m", "vx_m_s", "vy_m_s")
    forward_speed_state = "vx_m_s"
    rays_rotate_with_body = False  # the Crazyflie holds its yaw: its ToF rays point the same way in the world
    control_names = ("roll_rad", "pitch_rad")
    observation_names = (*(f"tof_{45 * i:03d}deg_m" for i in range(TOF_RAYS)), "vx_m_s", "vy_m_s")
    preset = Preset(
        d_bar_max_fraction=0.5,
        adversary=MPPIConfig(num_samples=1000, horizon=30, top_k=100),  # 2 s at 15 Hz
        expert=ExpertConfig(num_samples=256, horizon=20, temperature=0.05, noise_std=0.5),
        max_steps=300,
        task="fly past the 4 m mark without touching the cylinders",
    )
    grid = GridSpec(bounds=((-0.5, 5.5), (0.0, 5.0)), resolution_m=0.1)
    start_speed_m_s = 1.0
    cruise_speed_m_s = 1.0
    collision_buffer_m = 0.25
    buffer_weight = 20.0
    collision_penalty = 1000.0
    arena_y_m = (0.0, 5.0)  # the expert keeps inside this lateral band (a soft cost)

    def __init__(self, dt: float = 1.0 / 15.0) -> None:
        self.dt = float(dt)
        super().__init__(torch.tensor([-TILT_MAX_RAD, -TILT_MAX_RAD]), torch.tensor([TILT_MAX_RAD, TILT_MAX_RAD]))

    def _acceleration(self, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return GRAVITY_M_S2 * torch.tan(u[..., 1]), -GRAVITY_M_S2 * torch.tan(u[..., 0])

    def step(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        ax, ay = self._acceleration(u)  # (...)
        return torch.stack((x[..., 0] + self.dt * x[..., 2], x[..., 1] + self.dt * x[..., 3],
                            x[..., 2] + self.dt * ax, x[..., 3] + self.dt * ay), dim=-1)  # (..., 4)

    def margin(self, x: torch.Tensor, scenes: SceneBatch) -> torch.Tensor:
        return cylinder_margin(x[..., :2], scenes)  # (B, ...)

    def _offsets(self, x0: torch.Tensor, controls: torch.Tensor):
        ax = torch.tan(controls[..., 1].transpose(1, 2)).mul_(GRAVITY_M_S2 * self.dt)  # (B, H, N) dv_x per step
        ay = torch.tan(controls[..., 0].transpose(1, 2)).mul_(-GRAVITY_M_S2 * self.dt)  # (B, H, N)
        vx = exclusive_cumsum(ax, dim=1).add_(x0[:, None, 2, None])  # (B, H, N) v_k, k = 0..H-1
        vy = exclusive_cumsum(ay, dim=1).add_(x0[:, None, 3, None])  # (B, H, N)
        offset_x = torch.cumsum(vx, dim=1).mul_(self.dt)  # (B, H, N) px_{k+1} - px_0
        offset_y = torch.cumsum(vy, dim=1).mul_(self.dt)  # (B, H, N)
        return offset_x, offset_y, vx, vy

    def min_margin_along(self, x0: torch.Tensor, controls: torch.Tensor, scenes: SceneBatch) -> torch.Tensor:
        offset_x, offset_y, _, _ = self._offsets(x0, controls)  # (B, H, N) each
        return min_cylinder_margin(offset_x, offset_y, x0[:, :2], self.margin(x0, scenes), scenes)  # (B, N)

    def goal_cells(self, x, y, goal):
        return x >= goal[0]  # the finish line

    def expert_cost(self, x0, controls, scenes, task):
        offset_x, offset_y, vx, vy = self._offsets(x0, controls)  # (B, H, N) each
        worst = min_cylinder_margin(offset_x, offset_y, x0[:, :2], self.margin(x0, scenes), scenes)  # (B, N)
        to_go = sample_field(task.fields, self.grid, offset_x[:, -1] + x0[:, 0, None],
                             offset_y[:, -1] + x0[:, 1, None])  # (B, N) meters to the mark around the cylinders
        cruise = (torch.hypot(vx, vy) - self.cruise_speed_m_s).square().mean(dim=1)  # (B, N)
        y = offset_y + x0[:, None, 1, None]  # (B, H, N)
        low, high = self.arena_y_m
        arena = (low - y.amin(dim=1)).clamp(min=0) + (y.amax(dim=1) - high).clamp(min=0)  # (B, N) meters outside
        return (to_go + cruise + 10.0 * arena + self.buffer_weight * (self.collision_buffer_m - worst).clamp(min=0)
                + self.collision_penalty * (worst <= 0))  # (B, N)

    def sample_scene(self, rng: np.random.Generator) -> Scene:
        """1 to 10 cylinders; a scene whose cylinders wall off every start (no clear line px = 0) is drawn again
        (a draw that never happens for most seeds, which therefore give the same scenes as without the check)."""
        while True:
            count = int(rng.integers(1, 11))
            centers = rng.uniform(0.5, 4.5, size=(count, 2))
            radii = rng.uniform(0.1, 0.8, size=count)
            obstacles = tuple(Obstacle(float(x), float(y), float(r))
                              for (x, y), r in zip(centers, radii, strict=True))
            scene = Scene(obstacles, bounds=((-0.5, 5.5), (0.0, 5.0)), goal=(MARK_X_M, 2.5), name="quadrotor_random")
            if self._start_clearance(scene, START_GRID).max() > START_CLEARANCE_M:
                return scene

    @staticmethod
    def _start_clearance(scene: Scene, y: np.ndarray) -> np.ndarray:
        """(len(y),) clearance of the first meter of the line px = 0 from each start height ``y``."""
        obstacles = scene.obstacle_array().numpy()
        if not len(obstacles):
            return np.full(len(y), np.inf)
        ahead = np.array([0.0, 0.5, 1.0])[:, None, None]  # (3, 1, 1) points on the first meter of the line
        clear = np.hypot(obstacles[None, None, :, 0] - ahead, obstacles[None, None, :, 1] - y[None, :, None])
        return (clear - obstacles[None, None, :, 2]).min(axis=(0, 2))

    def sample_start(self, rng: np.random.Generator, scene: Scene) -> np.ndarray:
        """px = 0, vx = 1 m/s, py uniform in [0.5, 4.5] m, redrawn until the first meter ahead is 0.3 m clear.

        Flying at 1 m/s the quadrotor needs about START_CLEARANCE_M to stop, so a start closer than that to a
        cylinder ahead is already lost whatever the expert does.
        """
        if scene.start is not None:
            x = np.zeros(self.nx, np.float32)
            x[: len(scene.start)] = scene.start[: self.nx]
            return x
        for _ in range(1000):
            y = rng.uniform(0.5, 4.5)
            if self._start_clearance(scene, np.array([y]))[0] > START_CLEARANCE_M:
                return np.array([0.0, y, self.start_speed_m_s, 0.0], np.float32)
        clearance = self._start_clearance(scene, START_GRID)  # a narrow gap that 1,000 draws missed
        if clearance.max() <= START_CLEARANCE_M:
            raise SafegilError(f"scene {scene.name!r} has no start on the line px = 0 with the first meter "
                               f"{START_CLEARANCE_M} m clear of its cylinders")
        return np.array([0.0, START_GRID[clearance.argmax()], self.start_speed_m_s, 0.0], np.float32)

    def sample_state(self, rng: np.random.Generator, scene: Scene) -> np.ndarray:
        """Position uniform over px in [0, 4.5] m and the arena's py; speed U(0, 1.5) m/s within 60 degrees of +x."""
        (_, _), (y0, y1) = scene.bounds or self.grid.bounds
        speed, heading = rng.uniform(0.0, 1.5), rng.uniform(-math.pi / 3, math.pi / 3)
        return np.array([rng.uniform(0.0, MARK_X_M + 0.5), rng.uniform(y0, y1), speed * math.cos(heading),
                         speed * math.sin(heading)], np.float32)

    def evaluation_starts(self, scene: Scene, count: int) -> np.ndarray:
        low, high = scene.extra.get("start_y_range", (0.5, 4.5))
        starts = np.zeros((count, self.nx), np.float32)
        starts[:, 1] = np.linspace(low, high, count)
        starts[:, 2] = self.start_speed_m_s
        return starts

    goal_is_a_point = False  # success is passing the x mark, at any y

    # The sim-to-real stand-in of Sec. IV-D: the policy meets the full 6-DoF body (the attitude loop's lag) and
    # noisy ToF and optical-flow readings, which the 4D model and its analytic sensors never show it.
    mujoco_world = "mujoco"
    mujoco_sensor_noise = (TOF_NOISE_M, VELOCITY_NOISE_M_S)

    def adversary_dynamics(self):
        """Adds "mujoco": the 6-DoF quadrotor (rotor thrusts, attitude and altitude loops) through mujoco.rollout."""

        def full_order():
            from safegil_data.mujoco_quadrotor import full_order_dynamics

            return full_order_dynamics(self)

        return {**super().adversary_dynamics(), "mujoco": full_order}

    def suite_starts(self, scene: Scene, count: int, rng: np.random.Generator) -> np.ndarray:
        """Training-distribution starts: in a random scene an equally spaced start can lie inside a cylinder."""
        return np.stack([self.sample_start(rng, scene) for _ in range(count)])

    def goal_of(self, scene: Scene) -> np.ndarray:
        return np.asarray(scene.goal if scene.goal is not None else (MARK_X_M, 2.5), np.float32)[:2]

    def success(self, x: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        return x[:, 0] >= goals[:, 0]  # (B,) past the mark

    ray_max_range_m = TOF_MAX_RANGE_M

    def ray_angles(self, x: torch.Tensor) -> torch.Tensor:
        angles = torch.arange(TOF_RAYS, device=x.device) * (2 * math.pi / TOF_RAYS)  # (R,)
        return angles.expand(x.shape[0], -1)  # (B, R) fixed in the world: the Crazyflie holds its yaw

    def disturbance_vector(self, x: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
        ax, ay = self._acceleration(d)  # (B,) each, m/s^2
        return torch.stack((ax, ay), dim=1) * 0.25  # (B, 2) the push in 0.25 s, drawn in meters

    def observe(self, x: torch.Tensor, scenes: SceneBatch, goals: torch.Tensor) -> torch.Tensor:
        ranges = ray_ranges(x[:, :2], self.ray_angles(x), scenes, TOF_MAX_RANGE_M)  # (B, 8)
        return torch.cat((ranges, x[:, 2:4]), dim=1)  # (B, 10)
