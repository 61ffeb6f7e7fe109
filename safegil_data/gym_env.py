"""The evaluation environments behind the gymnasium API, registered as a lerobot env plugin.

``lerobot-eval --env.discover_packages_path=safegil_data.lerobot_env --env.type=safegil --env.task=Quadrotor-v0``
runs a safegil checkpoint in the same test scene and protocol as ``safegil eval`` (episode i starts from the
i-th of the equally spaced lateral starts). Observations are ``{"agent_pos": sensors}``, which lerobot maps to
``observation.state``; ``info["is_success"]`` reports success.

Gymnasium 1.x has no plugin entry points: ``gym.make("safegil_data.gym_env:safegil/Quadrotor-v0")`` imports this
module (which registers the ids) and makes the env in one call; after an import, ``gym.make("safegil/Quadrotor-v0")``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
import torch
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_STATE

from safegil_data.registry import make_system, system_class, system_names
from safegil_data.scenes import SceneBatch, default_test_scene, load_scene


def _tasks() -> dict[str, str]:
    """Gym ids of the registered systems that navigate a scene and ship a test scene: ``<System>-v0``."""
    tasks = {}
    for name in system_names(tasks_only=True):
        if system_class(name).scene_suites and default_test_scene(name).is_file():
            tasks[f"{name.capitalize()}-v0"] = name
    return tasks


TASKS = _tasks()
RENDER_PIXELS = 96


class SafegilNavEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 15}

    def __init__(self, system: str = "quadrotor", scene: str | None = None, starts: int = 100,
                 dynamics: str = "model", render_mode: str | None = None) -> None:
        self.system = make_system(system)
        self.scene = load_scene(scene or default_test_scene(system))
        self.starts = self.system.evaluation_starts(self.scene, starts)
        self.scenes = SceneBatch.from_scenes([self.scene])
        self.task = self.system.task_batch([self.scene])
        self.dynamics = dynamics
        self.plant = self.system.evaluation_world(dynamics)(self.scene, 0)
        low, high = self.system.u_low.numpy(), self.system.u_high.numpy()
        self.action_space = gym.spaces.Box(low, high, dtype=np.float32)
        # the range readings lead the observation: [0, max range]; the rest (velocities, goal) is unbounded
        rays = self.system.ray_angles(torch.zeros(1, self.system.nx)).shape[1]
        low = np.full(self.system.n_obs, -np.inf, np.float32)
        high = np.full(self.system.n_obs, np.inf, np.float32)
        low[:rays], high[:rays] = 0.0, self.system.ray_max_range_m
        self.observation_space = gym.spaces.Dict({"agent_pos": gym.spaces.Box(low, high, dtype=np.float32)})
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode={render_mode!r} must be None or one of {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": round(1 / self.system.dt)}
        self.task_description = self.system.preset.task
        self._episode = -1
        self.x = torch.zeros(1, self.system.nx)

    def _observe(self):
        obs, margin = self.plant.sense(self.x, self.scenes, self.task.goals, torch.arange(1))
        return {"agent_pos": obs[0].numpy().astype(np.float32)}, float(margin[0])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._episode = (self._episode + 1) if seed is None else seed
        start = self.starts[self._episode % len(self.starts)]
        self.x = torch.from_numpy(start[None].copy())
        # a seed restarts the sensor noise too, so two resets with one seed observe the same
        self.plant.reset(start[None], seed=None if seed is None else int(self.np_random.integers(2**63)))
        obs, _ = self._observe()
        return obs, {"is_success": False}

    def step(self, action):
        u = self.system.clip_control(torch.as_tensor(np.asarray(action, np.float32)).reshape(1, -1))
        before = self.x[0, 0].item()
        self.x = self.plant.step(self.x, u, torch.arange(1))
        obs, margin = self._observe()
        success = bool(self.system.success(self.x, self.task.goals)[0]) and margin > 0
        collided = margin <= 0
        reward = float(self.x[0, 0].item() - before) - (10.0 if collided else 0.0)
        return obs, reward, success or collided, False, {"is_success": success, "collision": collided}

    def close(self):
        self.plant.close()  # a simulator world's thread pool
        super().close()

    def render(self):
        if self.render_mode is None:
            return None
        (x0, x1), (y0, y1) = self.scene.bounds or ((-1, 11), (-5, 5))
        ys, xs = np.mgrid[0:RENDER_PIXELS, 0:RENDER_PIXELS]
        px = x0 + (xs + 0.5) / RENDER_PIXELS * (x1 - x0)
        py = y1 - (ys + 0.5) / RENDER_PIXELS * (y1 - y0)
        image = np.full((RENDER_PIXELS, RENDER_PIXELS, 3), 235, np.uint8)
        for o in self.scene.obstacles:
            image[np.hypot(px - o.x, py - o.y) <= o.radius] = (150, 150, 150)
        rx, ry = self.x[0, 0].item(), self.x[0, 1].item()
        image[np.hypot(px - rx, py - ry) <= 0.08 * (x1 - x0) / 6] = (255, 140, 0)
        return image


for _task, _system in TASKS.items():
    if f"safegil/{_task}" not in gym.registry:
        gym.register(id=f"safegil/{_task}", entry_point=SafegilNavEnv, kwargs={"system": _system},
                     max_episode_steps=300)


@EnvConfig.register_subclass("safegil")
@dataclass
class SafegilEnvConfig(EnvConfig):
    task: str | None = "Quadrotor-v0"
    fps: int = 15
    episode_length: int = 300
    scene: str | None = None  # a scene JSON; default: the system's shipped test scene
    dynamics: str = "model"  # model or mujoco
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=lambda: {"agent_pos": OBS_STATE, ACTION: ACTION})

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise ValueError(f"task={self.task!r} must be one of {', '.join(TASKS)}")
        system = make_system(TASKS[self.task])
        self.fps = round(1 / system.dt)
        self.features = {"agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(system.n_obs,)),
                         ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(system.nu,))}

    @property
    def package_name(self) -> str:
        return "safegil_data.lerobot_env"

    @property
    def gym_id(self) -> str:
        return f"safegil/{self.task}"

    @property
    def gym_kwargs(self) -> dict:
        return {"max_episode_steps": self.episode_length, "scene": self.scene, "dynamics": self.dynamics,
                "render_mode": "rgb_array"}  # lerobot-eval renders episodes into its videos
