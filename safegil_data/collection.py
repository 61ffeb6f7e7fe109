"""Algorithm 1 of the paper, vectorized over episodes: guided (or baseline) demonstrations with the expert's labels.

Per step and episode: d* from the injector (for MPC-SafeGIL with d_bar ~ U(0, d_bar_max) from the episode's
generator), the applied action clip(pi*(x_t) + d*), and the recorded label pi*(x_t). Episodes end on collision
(l(x) <= 0), success or timeout. All active episodes share one expert call and one injector call per step.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Protocol

import numpy as np
import torch

from safegil_data.engine import run_episodes
from safegil_data.errors import SafegilError, check_device
from safegil_data.injectors import make_injector
from safegil_data.methods import method_info
from safegil_data.methods import method_names as registered_methods
from safegil_data.mppi import MPPIConfig
from safegil_data.registry import make_track_aware_system, system_names
from safegil_data.scenes import Scene, SceneBatch, load_scene, validate_task_scene
from safegil_data.systems.base import WorldState
from safegil_data.systems.task import ExpertConfig, TaskSystem, offered
from safegil_data.worlds.sensed import AnalyticSensors, WorldPlant

TERMINATIONS = ("collision", "success", "timeout")
MAX_EPISODES = 100_000  # per collection (per round for DAgger): far beyond any study, far below running out of memory


def method_names() -> list[str]:
    return registered_methods()


@dataclass(frozen=True)
class CollectionConfig:
    system: str  # registered system name
    method: str  # injector: none, gaussian, uniform, mpc-safegil
    episodes: int
    seed: int = 0
    scene: Path | None = None  # fixes the scene of every episode; None = sampled per episode
    track: Path | None = None  # a track file for track-bound systems (racecar); None = the shipped training track
    d_bar_max_fraction: float | None = None  # d_bar_max / u_bar; None = the system's preset
    adversary: MPPIConfig | None = None  # None = the system's preset (N, H, K of the paper)
    expert: ExpertConfig | None = None  # None = the system's preset
    max_steps: int | None = None  # episode timeout in steps; None = the preset
    batch_size: int = 128  # episodes simulated side by side
    device: str = "cpu"
    compile: bool = False  # torch.compile the adversary's rollout
    adversary_dynamics: str | None = None  # what the adversary rolls out: the system's model, or its simulator
    # (mujoco); None = the system's default (the resolved name is recorded)
    dynamics: str | None = None  # what the episodes run in: the system's model, or its simulator (the expert keeps
    # planning on the model; sensors and the dataset see the simulator's state projected to the task state)

    def __post_init__(self) -> None:
        system = self.make_system()  # validates the name (and that only the racecar gets a track)
        if not isinstance(system, TaskSystem):
            raise SafegilError(f"system {self.system!r} has no task to demonstrate; choose one of: "
                               f"{', '.join(system_names(tasks_only=True))}")
        if self.method not in method_names():
            raise SafegilError(f"unknown method {self.method!r}; choose one of: {', '.join(method_names())}")
        if not 1 <= self.episodes <= MAX_EPISODES:
            raise SafegilError(f"episodes={self.episodes} must be in [1, {MAX_EPISODES:,}]")
        if not 0 <= self.seed < 2**63:
            raise SafegilError(f"seed={self.seed} must be in [0, 2**63)")
        if self.d_bar_max_fraction is not None and not 0 <= self.d_bar_max_fraction < 1:
            raise SafegilError(f"d_bar_max={self.d_bar_max_fraction} x u_bar must be in [0, 1): the expert needs "
                               "room, |w| <= u_bar - d_bar")
        if self.max_steps is not None and self.max_steps < 1:
            raise SafegilError(f"max_steps={self.max_steps} must be >= 1")
        if self.batch_size < 1:
            raise SafegilError(f"batch_size={self.batch_size} must be >= 1")
        object.__setattr__(self, "device", check_device(self.device))  # the resolved name is recorded
        choices = system.adversary_dynamics()
        for key in ("adversary_dynamics", "dynamics"):
            if getattr(self, key) is None:
                object.__setattr__(self, key, system.default_dynamics)
        offered(choices, self.adversary_dynamics, "adversary dynamics", self.system)
        offered(system.worlds(), self.dynamics, "dynamics", self.system)
        if self.compile and self.adversary_dynamics != "model":  # the name only: nothing is built before this
            raise SafegilError(f"--compile compiles a torch model's rollout; adversary dynamics "
                               f"{self.adversary_dynamics!r} is a simulator: drop --compile")
        if self.scene is not None:
            if not system.scene_suites:
                raise SafegilError(f"system {self.system!r} drives on a track: pass --track FILE, not --scene")
            validate_task_scene(system, load_scene(self.scene))  # a malformed file fails here, before any work

    @classmethod
    def from_recorded(cls, recorded: dict) -> CollectionConfig:
        """The collection a dataset's ``safegil/config.json`` records (its ``config`` section), to run it again:
        the same fields, so the same files. Settings left to the preset stay so; explicit ones are rebuilt."""
        fields = dict(recorded)
        for key in ("scene", "track"):
            fields[key] = None if fields.get(key) is None else Path(fields[key])
        try:
            if isinstance(fields.get("adversary"), dict):
                fields["adversary"] = MPPIConfig(**fields["adversary"])
            if isinstance(fields.get("expert"), dict):
                preset = make_track_aware_system(fields["system"], track=fields["track"]).preset.expert
                fields["expert"] = type(preset)(**fields["expert"])
            return cls(**fields)
        except TypeError as err:
            raise SafegilError(f"the recorded collection does not match this version's settings ({err})") from None

    def make_system(self) -> TaskSystem:
        """The system, bound to ``track`` when one is given (only track-bound systems accept one)."""
        return make_track_aware_system(self.system, track=self.track)

    def with_adversary(self, **overrides) -> CollectionConfig:
        """This collection with its adversary's settings (the given ones, else the preset's) overridden field by
        field (``num_samples``, ``horizon``, ``top_k``, ``temperature``): 0 is a value, refused by MPPIConfig,
        not "the preset"."""
        return replace(self, adversary=replace(self.resolved().adversary, **overrides)) if overrides else self

    def resolved(self) -> ResolvedCollection:
        system: TaskSystem = self.make_system()
        preset = system.preset
        return ResolvedCollection(
            config=self,
            d_bar_max_fraction=preset.d_bar_max_fraction if self.d_bar_max_fraction is None
            else self.d_bar_max_fraction,
            adversary=self.adversary or preset.adversary,
            expert=self.expert or preset.expert,
            max_steps=self.max_steps or preset.max_steps,
            task=preset.task,
        )


@dataclass(frozen=True)
class ResolvedCollection:
    config: CollectionConfig
    d_bar_max_fraction: float
    adversary: MPPIConfig
    expert: ExpertConfig
    max_steps: int
    task: str

    def to_dict(self) -> dict:
        out = asdict(self)
        for key in ("scene", "track"):
            out["config"][key] = None if getattr(self.config, key) is None else str(getattr(self.config, key))
        return out


@dataclass
class Episode:
    index: int
    seed: int  # the episode's own seed, spawned from the collection seed
    scene: Scene
    termination: str  # collision, success or timeout
    observation: np.ndarray  # (T, n_obs) the policy's input
    state: np.ndarray  # (T, nx) the full simulator state
    action: np.ndarray  # (T, nu) the expert's label pi*(x_t)
    disturbance: np.ndarray  # (T, nu)
    applied_action: np.ndarray  # (T, nu) clip(pi* + d*)
    safety_margin: np.ndarray  # (T,) l(x_t), meters
    disturbance_bound: np.ndarray  # (T, nu) d_bar used at the step
    final_state: np.ndarray  # (nx,) the state after the last step
    extra: dict = field(default_factory=dict)

    @property
    def length(self) -> int:
        return len(self.action)


def episode_waves(config: CollectionConfig, start: int = 0, stop: int | None = None) -> list[tuple[int, int]]:
    """[lo, hi) ranges of at most ``batch_size`` episodes covering start..stop-1: the waves simulated side by side
    (in one process, or one Ray task each)."""
    stop = config.episodes if stop is None else stop
    if not 0 <= start <= stop <= config.episodes:
        raise SafegilError(f"episodes [{start}, {stop}) must lie in [0, episodes={config.episodes}]")
    return [(lo, min(lo + config.batch_size, stop)) for lo in range(start, stop, config.batch_size)]


def episode_seeds(seed: int, episodes: int) -> list[int]:
    """One independent 63-bit seed per episode (numpy SeedSequence spawning)."""
    children = np.random.SeedSequence(seed).spawn(episodes)
    return [int(c.generate_state(1, np.uint64)[0] >> np.uint64(1)) for c in children]


class _EpisodeRandom:
    """The streams of one episode: scene and start (numpy), expert noise, injector draws (torch)."""

    def __init__(self, seed: int) -> None:
        scene_ss, expert_ss, injector_ss = np.random.SeedSequence(seed).spawn(3)
        self.numpy = np.random.default_rng(scene_ss)
        self.expert = torch.Generator().manual_seed(int(expert_ss.generate_state(1, np.uint64)[0] >> np.uint64(1)))
        self.injector = torch.Generator().manual_seed(int(injector_ss.generate_state(1, np.uint64)[0] >> np.uint64(1)))


class Actor(Protocol):
    def __call__(self, x: torch.Tensor, obs: torch.Tensor, label: torch.Tensor,
                 generators: list[torch.Generator]) -> torch.Tensor:
        """What the system executes instead of clip(label + d): x (A, nx), obs (A, n_obs), label (A, nu)."""


def collect(config: CollectionConfig, on_episode: Callable[[Episode], None] | None = None,
            on_step: Callable[[int], None] | None = None,
            on_finish: Callable[[str], None] | None = None, actor: Actor | None = None,
            first_index: int = 0, start: int = 0, stop: int | None = None) -> list[Episode]:
    """Run the collection.

    Callbacks: ``on_step(frames)`` after each step, ``on_finish(termination)`` as each episode ends, and
    ``on_episode(episode)`` with finished episodes in index order (the deterministic write order).
    ``actor`` (on-policy collection, DAgger) chooses the executed action; the label stays the expert's and the
    recorded disturbance is what the actor added to it. ``first_index`` numbers the episodes from there.
    ``start`` skips episodes 0..start-1 (they were collected before, ``--resume``): each episode depends only on
    its own seed, so the rest come out as in a full run; ``stop`` ends before episode ``stop`` (a Ray task's
    share).
    """
    if method_info(config.method).on_policy and actor is None:
        raise SafegilError(f"method {config.method!r} rolls out a learner: run it through safegil_data.dagger")
    resolved = config.resolved()
    system: TaskSystem = config.make_system()
    fixed_scene = load_scene(config.scene) if config.scene is not None else None
    device = torch.device(config.device)
    d_bar_max = resolved.d_bar_max_fraction * system.u_half_range  # (nu,)
    options = {"mppi": resolved.adversary, "compile": config.compile,  # used by injectors that take the adversary
               "dynamics": system.adversary_dynamics()[config.adversary_dynamics]}
    injector = make_injector("none" if actor is not None else config.method, system, d_bar_max, device, **options)
    expert = system.make_expert(resolved.expert, device)
    seeds = episode_seeds(config.seed, config.episodes)
    world = system.worlds()[config.dynamics]()  # the system itself, or a simulator world
    episodes: list[Episode] = []
    for lo, hi in episode_waves(config, start, stop):
        wave = list(range(lo, hi))
        for episode in _run_wave(system, expert, injector, resolved, wave, seeds, fixed_scene, device, on_step,
                                 on_finish, actor, world):
            episode.index += first_index
            episodes.append(episode)
            if on_episode is not None:
                on_episode(episode)
    return episodes


class _ExpertStep:
    """One step of Algorithm 1 for the running episodes: observe, the expert's label, the disturbance (or the
    actor's command), record, then the world advances under the applied command."""

    def __init__(self, system: TaskSystem, expert, injector, randoms: list[_EpisodeRandom], max_steps: int,
                 actor: Actor | None, world, starts: torch.Tensor) -> None:
        self.system, self.expert, self.injector, self.randoms = system, expert, injector, randoms
        self.actor = actor
        count = len(randoms)
        self.buffers = {  # (E, T, ...) what each episode's frames hold
            "observation": np.zeros((count, max_steps, system.n_obs), np.float32),
            "state": np.zeros((count, max_steps, system.nx), np.float32),
            "action": np.zeros((count, max_steps, system.nu), np.float32),
            "disturbance": np.zeros((count, max_steps, system.nu), np.float32),
            "applied_action": np.zeros((count, max_steps, system.nu), np.float32),
            "safety_margin": np.zeros((count, max_steps), np.float32),
            "disturbance_bound": np.zeros((count, max_steps, system.nu), np.float32),
        }
        self.plan = expert.initial_plan(count)  # (A, H, nu)
        self.inj_state = injector.initial_state(count)
        # the episodes in their world (the model, or a simulator keeping its own states), seen by the system's
        # sensors: what evaluation runs in too
        self.plant = WorldPlant(system, world, AnalyticSensors(system))
        self.plant.reset(starts.cpu().numpy())

    def step(self, t, x, active, scenes, task):
        system, rows = self.system, active.tolist()
        obs, margin = self.plant.sense(x, scenes, task.goals, active)  # (A, n_obs), (A,)
        label, self.plan = self.expert.act(x, scenes, task, self.plan, [self.randoms[i].expert for i in rows])
        d, bound, self.inj_state = self.injector.disturb(
            x, scenes, [self.randoms[i].injector for i in rows], self.inj_state,
            None if self.plant.states is None else WorldState(self.plant.world.name, self.plant.states[active.cpu()]))
        if self.actor is not None:
            applied = system.clip_control(self.actor(x, obs, label, [self.randoms[i].injector for i in rows]))
            d = applied - label  # (A, nu) how far the actor strayed from the expert
        else:
            applied = system.clip_control(label + d)  # (A, nu)
        for key, value in (("observation", obs), ("state", x), ("action", label), ("disturbance", d),
                           ("applied_action", applied), ("disturbance_bound", bound)):
            self.buffers[key][rows, t] = value.cpu().numpy()
        self.buffers["safety_margin"][rows, t] = margin.cpu().numpy()
        nxt = self.plant.step(x, applied, active)  # (A, nx)
        return nxt, system.margin(nxt[:, None, :], scenes)[:, 0]

    def keep(self, keep):
        self.plan = self.plan[keep]
        self.inj_state = None if self.inj_state is None else self.inj_state[keep]


def _run_wave(system: TaskSystem, expert, injector, resolved: ResolvedCollection,
              wave: list[int], seeds: list[int], fixed_scene: Scene | None, device: torch.device,
              on_step: Callable[[int], None] | None, on_finish: Callable[[str], None] | None,
              actor: Actor | None, world) -> list[Episode]:
    randoms = [_EpisodeRandom(seeds[i]) for i in wave]
    scene_list = [fixed_scene if fixed_scene is not None else system.sample_scene(r.numpy) for r in randoms]
    starts = np.stack([system.sample_start(r.numpy, s) for r, s in zip(randoms, scene_list, strict=True)])
    task_all = system.task_batch(scene_list, device)  # goals (E, 2) and cost-to-go fields
    scenes_all = SceneBatch.from_scenes(scene_list, device=device)
    count, steps = len(wave), resolved.max_steps
    x = torch.from_numpy(starts).to(device)  # (E, nx)
    record = _ExpertStep(system, expert, injector, randoms, steps, actor, world, x)
    ends = run_episodes(system, x, scenes_all, task_all, steps, record, on_step=on_step, on_finish=on_finish)
    lengths, termination, final = ends.lengths, ends.terminations, ends.final_states.astype(np.float32)
    return [Episode(index=wave[i], seed=seeds[wave[i]], scene=scene_list[i], termination=termination[i],
                    **{k: v[i, : lengths[i]].copy() for k, v in record.buffers.items()}, final_state=final[i])
            for i in range(count)]
