"""What a system needs beyond its dynamics to collect demonstrations: scenes, starts, success, sensors, expert."""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import ClassVar

import numpy as np
import torch

from safegil_data.errors import SafegilError
from safegil_data.mppi import MPPIConfig
from safegil_data.navigation import GridSpec, cost_to_go
from safegil_data.scenes import Scene, SceneBatch
from safegil_data.systems.base import System


def offered(choices: dict, name: str, what: str, system: str):
    """``choices[name]``, where ``choices`` is what a system offers by name (its worlds, its adversary's dynamics);
    any other name is a one-line error naming ``what`` was asked for and listing the choices."""
    if name not in choices:
        raise SafegilError(f"{what} {name!r} is not offered by system {system!r}; choose one of: "
                           f"{', '.join(choices)}")
    return choices[name]


@dataclass(frozen=True)
class TaskBatch:
    """Per-episode task data for B episodes: goals (B, 2) m and cost-to-go fields (B, rows, cols) m."""

    goals: torch.Tensor
    fields: torch.Tensor

    def index(self, rows: torch.Tensor) -> TaskBatch:
        return TaskBatch(self.goals[rows], self.fields[rows])


@dataclass(frozen=True)
class ExpertConfig:
    """The privileged sampling-based MPC expert (MPPI minimizing the system's task cost)."""

    description: ClassVar[str] = "sampling-based MPC"  # for the dataset card

    num_samples: int = 256  # sampled control sequences per state
    horizon: int = 20  # steps
    temperature: float = 0.05  # lambda, in units of the cost
    noise_std: float = 0.5  # sampling std as a fraction of the control half-range

    def __post_init__(self) -> None:
        if self.num_samples < 1 or self.horizon < 1:
            raise SafegilError(f"expert num_samples={self.num_samples} and horizon={self.horizon} must be >= 1")
        if not (self.temperature > 0 and self.noise_std > 0):
            raise SafegilError(f"expert temperature={self.temperature} and noise_std={self.noise_std} must be > 0")


@dataclass(frozen=True)
class Preset:
    """A system's paper hyperparameters for collection."""

    d_bar_max_fraction: float  # d_bar_max = fraction * u_bar (control half-range), per dimension
    adversary: MPPIConfig
    expert: ExpertConfig = field(default_factory=ExpertConfig)
    max_steps: int = 300  # episode timeout, steps
    task: str = ""  # the LeRobot task string

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class StepEnd:
    """How a step ended each of A episodes: a collision first, then the goal, then the step budget."""

    collided: torch.Tensor  # (A,) bool: l(x) <= 0
    succeeded: torch.Tensor  # (A,) bool: at the goal without colliding
    done: torch.Tensor  # (A,) bool: collided, succeeded, or out of steps

    def cpu(self) -> StepEnd:
        return StepEnd(self.collided.cpu(), self.succeeded.cpu(), self.done.cpu())

    def termination(self, j: int) -> str:
        """collision, success or timeout of episode ``j`` (one that is done)."""
        return "collision" if self.collided[j] else "success" if self.succeeded[j] else "timeout"


class TaskSystem(System):
    """A System with a task: scene distribution, start states, success, policy observation and expert cost."""

    observation_names: tuple[str, ...]
    preset: Preset
    grid: GridSpec  # the expert's cost-to-go grid
    collision_buffer_m: float  # the expert keeps this clearance when it can
    safety_fallback = "expert"  # what the predictive safety filter switches to: the expert, or "safest" MPC
    safety_filter_horizon = 15  # steps the predictive safety filter looks ahead
    primary_metric = "success_rate"  # what "best" means in reports (the paper's headline number for the task)
    scene_suites = True  # unseen scenes can be drawn from sample_scene (a track-bound system varies its track)
    track_bound = False  # built with a track and laps (--track / --laps), which its describe() names
    goal_is_a_point = True  # success is reaching goal_of(scene); False: crossing a line through it (any y counts)
    rays_rotate_with_body = True  # the range sensor turns with the heading (a LiDAR on the body)
    forward_speed_state: str | None = None  # the state feature that is the forward velocity (inspect's recoveries)
    default_dynamics = "model"  # the entry of adversary_dynamics() that collection runs in and rolls out by default
    reduced_order_dynamics = "model"  # the cheap model among them, that full-order checks compare against
    has_model_view = False  # recording_extras gives a 3D robot (recordings then add a 3D view)
    paper_adversary: MPPIConfig | None = None  # the paper's (N, H, K) where the preset's is a budget for this CPU

    def make_expert(self, config, device: torch.device | str = "cpu"):
        """The privileged expert for ``config``, from the registry keyed by its type (an ExpertConfig: sampling
        MPC on ``expert_cost``)."""
        from safegil_data.expert import make_expert

        return make_expert(self, config, device)

    def adversary_dynamics(self) -> dict[str, Callable[[], object]]:
        """What the adversary can roll out, by name (``--adversary-dynamics``), each built on demand: "model" is
        this system's own model; a system with a full-order simulator adds it (a ``safegil_data.mppi.RolloutModel``)."""
        return {"model": lambda: self}

    def worlds(self) -> dict[str, Callable[[], object]]:
        """What the episodes can run in (``--dynamics``), by name: the entries of ``adversary_dynamics`` that can
        step episodes (the system itself, or a world with ``lift``, ``step`` and ``project``)."""
        return self.adversary_dynamics()

    mujoco_world = "model"  # the entry of worlds() that `eval --dynamics mujoco` runs in, seen by MuJoCo's sensors
    mujoco_sensor_noise = (0.0, 0.0)  # std of MuJoCo's range readings (m) and of the rest of the observation

    def mujoco_sensors(self, scene: Scene, seed: int = 0):
        """What `eval --dynamics mujoco` senses with: MuJoCo rangefinders and contacts in the scene."""
        from safegil_data.mujoco_scene import MujocoSceneSensors

        return MujocoSceneSensors(self, scene, seed)

    def evaluation_worlds(self) -> dict[str, Callable[[Scene, int], object]]:
        """What `eval --dynamics` runs a policy in, by name, each built for (scene, seed) (a
        ``safegil_data.worlds.sensed`` plant): "model", the system's model seen by its analytic sensors; "mujoco",
        the world ``mujoco_world`` names (one of ``worlds()``, as collection runs in) seen by MuJoCo's sensors."""
        from safegil_data.worlds.sensed import ModelPlant, WorldPlant

        return {"model": lambda scene, seed: ModelPlant(self),
                "mujoco": lambda scene, seed: WorldPlant(self, self.worlds()[self.mujoco_world](),
                                                         self.mujoco_sensors(scene, seed))}

    def evaluation_world(self, name: str) -> Callable[[Scene, int], object]:
        """The entry ``name`` of ``evaluation_worlds()``; any other name is a one-line error listing them."""
        return offered(self.evaluation_worlds(), name, "dynamics", self.name)

    def recording_extras(self, states: np.ndarray) -> dict:
        """What recordings show beyond the path, rays and disturbance, from states (T, nx): ``outline`` (T, P, 2) the
        body drawn in the plane, ``series`` {name: (T,)} more plots, ``model_view`` a 3D robot (see
        ``safegil_data.quadruped.world.model_view``), ``contacts`` (T, feet) bool. None by default."""
        return {}

    def outlines(self) -> list[np.ndarray]:
        """Closed polylines (P, 2) to draw with the scene (a race track's edges); none by default."""
        return []

    def evaluation_max_steps(self) -> int:
        """The evaluation's episode limit when none is given."""
        return self.preset.max_steps

    def goal_cells(self, x: np.ndarray, y: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Bool mask of grid cells that count as the goal (default: a 0.3 m disc)."""
        return np.hypot(x - goal[0], y - goal[1]) <= 0.3

    def task_batch(self, scenes: list[Scene], device: torch.device | str = "cpu") -> TaskBatch:
        goals = np.stack([self.goal_of(s) for s in scenes])  # (B, 2)
        fields = np.stack([cost_to_go(s, self.grid, lambda x, y, g=g: self.goal_cells(x, y, g),
                                      inflate_m=self.collision_buffer_m) for s, g in zip(scenes, goals, strict=True)])
        return TaskBatch(torch.from_numpy(goals).to(device), torch.from_numpy(fields).to(device))

    @abstractmethod
    def sample_scene(self, rng: np.random.Generator) -> Scene:
        """One training scene from the system's distribution."""

    @abstractmethod
    def sample_start(self, rng: np.random.Generator, scene: Scene) -> np.ndarray:
        """(nx,) a start state outside the failure set of ``scene``."""

    def sample_state(self, rng: np.random.Generator, scene: Scene) -> np.ndarray:
        """A random state anywhere in the scene's arena (free or not), for checks of the adversary."""
        raise NotImplementedError(f"{self.name} draws no random states")

    @abstractmethod
    def goal_of(self, scene: Scene) -> np.ndarray:
        """(2,) the goal position (or mark) in meters used by the expert and success."""

    @abstractmethod
    def success(self, x: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        """x (B, nx), goals (B, 2) -> (B,) bool."""

    def step_end(self, x: torch.Tensor, margin: torch.Tensor, goals: torch.Tensor, steps_done, max_steps: int
                 ) -> StepEnd:
        """The one rule of collection, evaluation and GAIL's episodes: x (A, nx) after a step, its margin (A,),
        goals (A, 2); ``steps_done``: steps taken so far (an int, or (A,) per episode)."""
        collided = margin <= 0
        succeeded = self.success(x, goals) & ~collided
        return StepEnd(collided, succeeded, collided | succeeded | (steps_done >= max_steps))

    @abstractmethod
    def observe(self, x: torch.Tensor, scenes: SceneBatch, goals: torch.Tensor) -> torch.Tensor:
        """The policy's observation (B, n_obs) from the state (B, nx): sensors, no privileged state."""

    @abstractmethod
    def expert_cost(self, x0: torch.Tensor, controls: torch.Tensor, scenes: SceneBatch,
                    task: TaskBatch) -> torch.Tensor:
        """x0 (B, nx), controls (B, N, H, nu) horizon-major -> task cost (B, N); lower is better."""

    @abstractmethod
    def evaluation_starts(self, scene: Scene, count: int) -> np.ndarray:
        """(count, nx) the paper's protocol: equally spaced lateral starts (scene key ``start_y_range``)."""

    def suite_starts(self, scene: Scene, count: int, rng: np.random.Generator) -> np.ndarray:
        """(count, nx) starts in an unseen suite scene (default: the protocol's equally spaced starts)."""
        return self.evaluation_starts(scene, count)

    @abstractmethod
    def ray_angles(self, x: torch.Tensor) -> torch.Tensor:
        """World-frame directions (B, R) of the range sensor's rays; their ranges lead the observation."""

    ray_max_range_m: float

    @abstractmethod
    def disturbance_vector(self, x: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
        """A world-frame arrow (B, 2), meters, showing where a control disturbance d (B, nu) pushes (for viewing)."""

    @property
    def n_obs(self) -> int:
        return len(self.observation_names)
