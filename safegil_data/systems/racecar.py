"""The F1TENTH racing car of the paper's second visuomotor study (Sec. IV-C): a kinematic bicycle on a track.

The failure set is everything off the track; l(x) is the signed distance to the nearest track edge. The
expert is pure pursuit on the centerline with the full state; the policy sees the LiDAR only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import torch

from safegil_data.errors import SafegilError
from safegil_data.expert import register_expert
from safegil_data.mppi import MPPIConfig
from safegil_data.registry import register_system
from safegil_data.scenes import Scene, SceneBatch
from safegil_data.systems.dubins import wrap_angle
from safegil_data.systems.task import Preset, TaskBatch, TaskSystem
from safegil_data.track_field import build_field
from safegil_data.tracks import Track, load_track, shipped_track

WHEELBASE_M = 0.3302  # F1TENTH: lf + lr = 0.15875 + 0.17145 m
MAX_STEERING_RAD = 0.4189
MAX_STEERING_RATE_RAD_S = 3.2  # F1TENTH sv_max: the steering follows its command at most this fast
MAX_ACCELERATION_M_S2 = 9.51  # F1TENTH a_max: the speed follows its command at most this fast
LIDAR_BEAMS = 1080  # the F1TENTH simulator's scan
LIDAR_FOV_RAD = math.radians(270.0)
LIDAR_DOWNSAMPLE = 10  # the policy sees every 10th beam: 108 beams, 2.5 degrees apart
LIDAR_MAX_RANGE_M = 10.0  # the simulator's is 30 m; on a 2.2 m wide track nothing farther than 10 m matters
POLICY_BEAMS = LIDAR_BEAMS // LIDAR_DOWNSAMPLE


def lidar_angles(full: bool = False) -> torch.Tensor:
    """Body-frame beam angles: all 1080, or the policy's every 10th (108)."""
    fan = torch.linspace(-LIDAR_FOV_RAD / 2, LIDAR_FOV_RAD / 2, LIDAR_BEAMS)  # (1080,)
    return fan if full else fan[::LIDAR_DOWNSAMPLE]


@dataclass(frozen=True)
class PurePursuitConfig:
    """The expert: steer toward the centerline point ``lookahead_m`` ahead of the nearest waypoint."""

    description: ClassVar[str] = "pure pursuit on the track's centerline"  # for the dataset card

    lookahead_m: float = 2.0
    speed_max_m_s: float = 9.0  # on straights
    speed_min_m_s: float = 5.0  # at full steering lock
    waypoint_spacing_m: float = 0.1

    def __post_init__(self) -> None:
        if not (self.lookahead_m > 0 and self.waypoint_spacing_m > 0):
            raise SafegilError(f"pure pursuit lookahead_m={self.lookahead_m} and waypoint_spacing_m="
                               f"{self.waypoint_spacing_m} must be > 0")
        if not 0 <= self.speed_min_m_s <= self.speed_max_m_s:
            raise SafegilError(f"pure pursuit speeds must satisfy 0 <= speed_min_m_s={self.speed_min_m_s} <= "
                               f"speed_max_m_s={self.speed_max_m_s}")


@register_system("racecar")
class Racecar(TaskSystem):
    """x = (px, py, theta, v, delta, progress): rear-axle pose, speed, steering angle, and the arc length driven
    along the track (laps count).

    u = (steering, speed) commands in [-0.4189, 0.4189] rad x [-5, 20] m/s, dt = 0.01 s. Kinematic single-track
    model with F1TENTH's actuator limits: p' = p + dt v (cos, sin)(theta), theta' = theta + dt v tan(delta) / L
    (wheelbase L = 0.3302 m); delta and v follow their commands at most 3.2 rad/s and 9.51 m/s^2 fast. The
    car is bound to one track (the shipped training track unless ``track`` names another file); success is
    ``laps`` laps of progress. Starts are at rest, as the F1TENTH simulator resets.
    """

    name = "racecar"
    state_names = ("px_m", "py_m", "theta_rad", "speed_m_s", "steering_rad", "progress_m")
    forward_speed_state = "speed_m_s"
    track_bound = True  # built with a track (and laps): make_track_aware_system passes --track / --laps
    control_names = ("steering_rad", "speed_m_s")
    observation_names = tuple(f"lidar_{i:03d}_m" for i in range(POLICY_BEAMS))
    preset = Preset(
        d_bar_max_fraction=0.2,
        adversary=MPPIConfig(num_samples=500, horizon=100, top_k=10),  # 1 s at dt = 0.01 s
        expert=PurePursuitConfig(),
        max_steps=1000,  # a demonstration: 10 s, about 45 m, from a random place on the track
        task="race along the track without leaving it, from the LiDAR",
    )
    safety_fallback = "safest"  # the filter falls back on the MPC that maximizes the margin (Sec. IV-C)
    primary_metric = "mean_distance_m"  # racing is scored by distance travelled (paper Table II)
    scene_suites = False  # the track is the scene: unseen tracks come as --track files

    def mujoco_sensors(self, scene: Scene, seed: int = 0):
        """The F1TENTH LiDAR cast in a MuJoCo model of this car's track, and contacts with its walls."""
        from safegil_data.mujoco_track import MujocoTrackSensors

        return MujocoTrackSensors(self)

    safety_filter_horizon = 50  # steps, 0.5 s (Sec. IV-C)
    # Training starts: on the expert's line, as a demonstrator would start (a little spread so no two are the
    # same); states away from it are what the disturbances are for.
    start_lateral_fraction = 0.05  # of the half-width off the centerline, at most
    start_heading_rad = 0.02
    min_eval_speed_m_s = 2.0  # evaluation timeout: laps at this speed
    # Task cost for a sampling-based MPC expert (pure pursuit is the default): progress, clearance, collision.
    buffer_m, buffer_weight, collision_penalty = 0.3, 20.0, 1000.0

    def __init__(self, track: str | Path | Track | None = None, laps: int = 2, dt: float = 0.01) -> None:
        self.dt = float(dt)
        super().__init__(torch.tensor([-MAX_STEERING_RAD, -5.0]), torch.tensor([MAX_STEERING_RAD, 20.0]))
        if laps < 1:
            raise SafegilError(f"laps={laps} must be >= 1")
        self.track = track if isinstance(track, Track) else load_track(track or shipped_track("train"))
        self.laps = int(laps)

    def field(self, device: torch.device | str):
        return build_field(self.track, device)

    def describe(self) -> dict:
        return {**super().describe(), "track": self.track.source or self.track.name, "track_length_m":
                self.track.length_m, "laps": self.laps, "wheelbase_m": WHEELBASE_M,
                "lidar": {"beams": LIDAR_BEAMS, "fov_deg": 270.0, "policy_beams": POLICY_BEAMS,
                          "max_range_m": LIDAR_MAX_RANGE_M}}

    def _advance(self, px, py, theta, speed, steer, u_steer, u_speed):
        """One step of the model on matching tensors; shared by ``step`` and the batched rollouts."""
        px = px + self.dt * speed * torch.cos(theta)
        py = py + self.dt * speed * torch.sin(theta)
        theta = theta + self.dt * speed * torch.tan(steer) / WHEELBASE_M
        steer = steer + (u_steer - steer).clamp(-self.max_steer_step, self.max_steer_step)
        speed = speed + (u_speed - speed).clamp(-self.max_speed_step, self.max_speed_step)
        return px, py, theta, speed, steer

    @property
    def max_steer_step(self) -> float:
        return MAX_STEERING_RATE_RAD_S * self.dt  # rad per step

    @property
    def max_speed_step(self) -> float:
        return MAX_ACCELERATION_M_S2 * self.dt  # m/s per step

    def step(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        px, py, theta, speed, steer = self._advance(x[..., 0], x[..., 1], x[..., 2], x[..., 3], x[..., 4],
                                                    u[..., 0], u[..., 1])  # (...) each
        gained = self.field(x.device).progress(x[..., :2], torch.stack((px, py), dim=-1))  # (...)
        return torch.stack((px, py, wrap_angle(theta), speed, steer, x[..., 5] + gained), dim=-1)  # (..., 6)

    def margin(self, x: torch.Tensor, scenes: SceneBatch) -> torch.Tensor:
        return self.field(x.device).margin(x[..., :2])  # (B, ...)

    def _positions(self, x0: torch.Tensor, controls: torch.Tensor) -> torch.Tensor:
        """Positions after each of the H steps of open-loop controls (B, N, H, nu) from x0 (B, nx) -> (B, H, N, 2).

        The actuator limits make the rollout sequential; each step works on all B x N samples at once."""
        batch, samples, horizon, _ = controls.shape
        state = [x0[:, i, None].expand(batch, samples) for i in range(5)]  # 5 x (B, N)
        points = torch.empty(batch, horizon, samples, 2, device=x0.device)  # (B, H, N, 2)
        for k in range(horizon):
            state = self._advance(*state, controls[:, :, k, 0], controls[:, :, k, 1])  # 5 x (B, N)
            points[:, k, :, 0], points[:, k, :, 1] = state[0], state[1]
        return points

    def min_margin_along(self, x0: torch.Tensor, controls: torch.Tensor, scenes: SceneBatch) -> torch.Tensor:
        along = self.field(x0.device).margin(self._positions(x0, controls)).amin(dim=1)  # (B, N)
        return torch.minimum(along, self.margin(x0, scenes)[:, None])  # (B, N)

    def expert_cost(self, x0, controls, scenes, task):
        points = self._positions(x0, controls)  # (B, H, N, 2)
        field = self.field(x0.device)
        worst = torch.minimum(field.margin(points).amin(dim=1), self.margin(x0, scenes)[:, None])  # (B, N)
        gained = field.progress(x0[:, None, :2].expand_as(points[:, -1]), points[:, -1])  # (B, N)
        return (-gained + self.buffer_weight * (self.buffer_m - worst).clamp(min=0)
                + self.collision_penalty * (worst <= 0))  # (B, N)

    def task_batch(self, scenes: list[Scene], device: torch.device | str = "cpu") -> TaskBatch:
        goals = torch.from_numpy(np.stack([self.goal_of(s) for s in scenes])).to(device)  # (B, 2)
        return TaskBatch(goals, torch.zeros(len(scenes), 1, 1, device=device))

    def outlines(self) -> list[np.ndarray]:
        return [outline.astype(np.float32) for outline in self.track.outlines()]

    def track_scene(self) -> Scene:
        """The track as a scene: no cylinders, its bounds, and where it came from."""
        return Scene((), bounds=self.track.bounds(1.0), name=self.track.name,
                     extra={"track": self.track.source or self.track.name, "track_length_m": self.track.length_m})

    def sample_scene(self, rng: np.random.Generator) -> Scene:
        return self.track_scene()

    def sample_start(self, rng: np.random.Generator, scene: Scene) -> np.ndarray:
        s = rng.uniform(0.0, self.track.length_m)
        arc = np.append(self.track.arc_length, self.track.length_m)  # closed: the last segment ends at waypoint 0
        half = float(min(np.interp(s, arc, np.append(self.track.width_left, self.track.width_left[0])),
                         np.interp(s, arc, np.append(self.track.width_right, self.track.width_right[0]))))
        lateral = rng.uniform(-1, 1) * self.start_lateral_fraction * half
        pose = self.track.pose_at(np.array([s]), lateral)[0]
        heading = pose[2] + rng.uniform(-1, 1) * self.start_heading_rad
        return np.array([pose[0], pose[1], wrap_angle(torch.tensor(heading)).item(), 0.0, 0.0, 0.0], np.float32)

    def evaluation_starts(self, scene: Scene, count: int) -> np.ndarray:
        """Random places on the centerline, facing along: one per equal stretch of track (stratified, fixed
        seed ``start_seed`` of the scene, default 0), so every start is random and the whole track is covered."""
        rng = np.random.default_rng(int(scene.extra.get("start_seed", 0)))
        s = (np.arange(count) + rng.uniform(0, 1, count)) * self.track.length_m / count
        poses = self.track.pose_at(s)
        return np.concatenate((poses, np.zeros((count, 3))), axis=1).astype(np.float32)  # at rest

    def evaluation_max_steps(self) -> int:
        return int(math.ceil(self.laps * self.track.length_m / self.min_eval_speed_m_s / self.dt))

    def goal_of(self, scene: Scene) -> np.ndarray:
        return np.array([self.laps * self.track.length_m, 0.0], np.float32)

    def success(self, x: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        return x[:, 5] >= goals[:, 0]  # (B,)

    ray_max_range_m = LIDAR_MAX_RANGE_M

    def ray_angles(self, x: torch.Tensor) -> torch.Tensor:
        return x[:, 2, None] + lidar_angles().to(x.device)  # (B, 108)

    def disturbance_vector(self, x: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
        c, s = torch.cos(x[:, 2]), torch.sin(x[:, 2])  # (B,)
        side = d[:, 0] * 5.0  # steering drawn sideways, 0.2 rad as 1 m
        return torch.stack((d[:, 1] * c * 0.2 - side * s, d[:, 1] * s * 0.2 + side * c), dim=1)  # (B, 2)

    def observe(self, x: torch.Tensor, scenes: SceneBatch, goals: torch.Tensor) -> torch.Tensor:
        return self.field(x.device).trace(x[:, :2], self.ray_angles(x), LIDAR_MAX_RANGE_M)  # (B, 108)


@register_expert(PurePursuitConfig)
class PurePursuitExpert:
    """Pure pursuit on the track's centerline (the paper's scripted expert), batched; no plan, no randomness.

    From the nearest waypoint it looks ``lookahead_m`` ahead along the centerline and steers on the arc
    through that point, delta = atan(2 L sin(alpha) / distance); the speed falls linearly with the steering.
    """

    def __init__(self, system: Racecar, config: PurePursuitConfig, device: torch.device | str = "cpu") -> None:
        self.system, self.config = system, config
        self.device = torch.device(device)
        points, _, _ = system.track.resampled(config.waypoint_spacing_m)
        self.waypoints = torch.from_numpy(points).float().to(self.device)  # (Q, 2)
        self.ahead = max(1, int(round(config.lookahead_m / config.waypoint_spacing_m)))

    def initial_plan(self, batch: int) -> torch.Tensor:
        return torch.zeros(batch, 1, self.system.nu, device=self.device)  # (B, 1, nu) nothing to warm-start

    def act(self, x: torch.Tensor, scenes, task, plan: torch.Tensor, generator=None):
        cfg = self.config
        nearest = torch.cdist(x[:, :2], self.waypoints).argmin(dim=1)  # (B,)
        target = self.waypoints[(nearest + self.ahead) % len(self.waypoints)]  # (B, 2)
        delta = target - x[:, :2]  # (B, 2)
        c, s = torch.cos(x[:, 2]), torch.sin(x[:, 2])  # (B,)
        forward, left = c * delta[:, 0] + s * delta[:, 1], -s * delta[:, 0] + c * delta[:, 1]  # (B,)
        alpha = torch.atan2(left, forward)  # (B,)
        distance = torch.hypot(forward, left).clamp(min=1e-3)  # (B,)
        steer = torch.atan(2 * WHEELBASE_M * torch.sin(alpha) / distance).clamp(-MAX_STEERING_RAD, MAX_STEERING_RAD)
        speed = cfg.speed_max_m_s - (cfg.speed_max_m_s - cfg.speed_min_m_s) * steer.abs() / MAX_STEERING_RAD
        return torch.stack((steer, speed), dim=1), plan  # (B, 2)
