"""Closed-loop evaluation: batched rollouts of a policy (or the expert) from the paper's starts in a test scene."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
import torch

from safegil_data.engine import run_episodes
from safegil_data.errors import SafegilError
from safegil_data.mppi import MPPIAdversary, MPPIConfig, shift_warm_start
from safegil_data.scenes import Scene, SceneBatch
from safegil_data.systems.task import TaskBatch, TaskSystem
from safegil_data.worlds.sensed import ModelPlant


class Controller(Protocol):
    def __call__(self, x: torch.Tensor, obs: torch.Tensor, scenes: SceneBatch, task: TaskBatch) -> torch.Tensor:
        """x (B, nx) privileged state, obs (B, n_obs) sensors -> control (B, nu)."""


class PolicyController:
    """A lerobot checkpoint of the safegil_mlp plugin; sees only the observation."""

    def __init__(self, checkpoint: Path, system: TaskSystem, device: str = "cpu") -> None:
        from lerobot.policies.factory import make_pre_post_processors

        import policies  # noqa: F401  (registers the plugin)
        from policies.modeling_safegil_mlp import SafegilMLPPolicy

        if not (checkpoint / "config.json").is_file():
            raise SafegilError(f"checkpoint {str(checkpoint)!r} has no config.json: not a pretrained_model directory")
        self.policy = SafegilMLPPolicy.from_pretrained(checkpoint).to(device).eval()
        trained_on = self.policy.config.system
        if trained_on and trained_on != system.name:
            raise SafegilError(f"checkpoint {str(checkpoint)!r} was trained on system {trained_on!r}, "
                               f"not {system.name!r}")
        width = self.policy.config.input_features["observation.state"].shape[0]
        if width != system.n_obs:
            raise SafegilError(f"checkpoint expects {width} observation values; {system.name} gives {system.n_obs}")
        self.pre, self.post = make_pre_post_processors(self.policy.config, pretrained_path=str(checkpoint))
        self.system = system

    @torch.no_grad()
    def __call__(self, x, obs, scenes, task):
        action = self.post(self.policy.select_action(self.pre({"observation.state": obs})))  # (B, nu)
        return self.system.clip_control(action.to(x.device))


class ExpertController:
    """The privileged MPC expert as the reference row; each rollout has its own generator."""

    def __init__(self, system: TaskSystem, batch: int, seed: int, device: str = "cpu") -> None:
        self.expert = system.make_expert(system.preset.expert, device)
        self.generators = [torch.Generator().manual_seed(seed * 100_003 + i) for i in range(batch)]
        self.plan = self.expert.initial_plan(batch)
        self.rows = torch.arange(batch)

    def select(self, rows: torch.Tensor) -> None:
        self.rows = rows

    def __call__(self, x, obs, scenes, task):
        plan = self.plan[self.rows]
        action, plan = self.expert.act(x, scenes, task, plan, [self.generators[i] for i in self.rows.tolist()])
        self.plan[self.rows] = plan
        return action


class SafestController:
    """The MPC that maximizes the minimum margin over its horizon, with the whole control range (the MPPI
    adversary's w* with d_bar = 0): the safety filter's fallback for systems whose expert is no MPC."""

    def __init__(self, system: TaskSystem, batch: int, seed: int, horizon: int, device: str = "cpu",
                 num_samples: int = 500) -> None:
        self.adversary = MPPIAdversary(system, MPPIConfig(num_samples=num_samples, horizon=horizon, top_k=10), device)
        self.generators = [torch.Generator().manual_seed(seed * 100_003 + i) for i in range(batch)]
        self.center = system.u_center.to(device)  # (nu,)
        self.plan = self.center.expand(batch, horizon, -1).clone()  # (B, H, nu)
        self.rows = torch.arange(batch)

    def select(self, rows: torch.Tensor) -> None:
        self.rows = rows

    def reset(self, rows: torch.Tensor) -> None:
        """Forget the plans of ``rows`` (they were idle while the nominal policy drove)."""
        self.plan[rows] = self.center

    def __call__(self, x, obs, scenes, task):
        rows = self.rows.tolist()
        result = self.adversary.solve(x, scenes, 0.0, generator=[self.generators[i] for i in rows],
                                      warm_start=self.plan[self.rows])
        self.plan[self.rows] = shift_warm_start(result.sequence)
        return result.first_action  # (B, nu)


class PredictiveSafetyFilter:
    """Sec. IV-C: keep the nominal control unless an H-step closed-loop rollout of it predicts a collision;
    then use the safe MPC (the expert, or the margin-maximizing MPC) instead. Counts how often it overrides.

    ``every`` > 1 predicts once per ``every`` steps and holds the verdict in between (a filter running at a
    lower rate than the control loop, as on a real car); 1 checks every step."""

    def __init__(self, system: TaskSystem, nominal: Controller, fallback, horizon: int, every: int = 1) -> None:
        if horizon < 1:
            raise SafegilError(f"safety filter horizon={horizon} must be >= 1 step")
        if every < 1:
            raise SafegilError(f"safety filter every={every} must be >= 1 step")
        self.system, self.nominal, self.fallback, self.horizon, self.every = system, nominal, fallback, horizon, every
        self.decisions = 0
        self.overrides = 0
        self.calls = 0
        self.unsafe: torch.Tensor | None = None  # (batch,) the held verdict per rollout
        self.rows = None

    def select(self, rows: torch.Tensor) -> None:
        self.rows = rows
        self.fallback.select(rows)

    def __call__(self, x, obs, scenes, task):
        u = self.nominal(x, obs, scenes, task)  # (B, nu)
        rows = (self.rows if self.rows is not None else torch.arange(x.shape[0])).cpu()  # the verdicts live on CPU
        if self.unsafe is None:
            self.unsafe = torch.zeros(int(rows.max()) + 1 if rows.numel() else 0, dtype=torch.bool)
            self.engaged = torch.zeros_like(self.unsafe)  # the fallback drove this row at the previous step
        if self.calls % self.every == 0:
            self.unsafe[rows] = self._predict_collision(x, u, scenes, task).cpu()
        self.calls += 1
        unsafe = self.unsafe[rows].to(x.device)  # (B,)
        self.decisions += int(x.shape[0])
        self.overrides += int(unsafe.sum())
        if isinstance(self.fallback, ExpertController):
            safe_u = self.fallback(x, obs, scenes, task)  # every step: keeps the expert's plans warm
            return torch.where(unsafe[:, None], safe_u, u)
        fresh = self.unsafe[rows] & ~self.engaged[rows]  # (B,) the fallback takes over again: its plan is stale
        self.engaged[rows] = self.unsafe[rows]
        if not bool(unsafe.any()):
            return u
        if bool(fresh.any()) and hasattr(self.fallback, "reset"):
            self.fallback.reset(rows[fresh])
        pick = torch.nonzero(unsafe)[:, 0]
        self.fallback.select(rows[pick.cpu()])
        u = u.clone()
        u[pick] = self.fallback(x[pick], obs[pick], scenes.index(pick), task.index(pick))
        return u

    def _predict_collision(self, x, u, scenes, task) -> torch.Tensor:
        pred, worst = x, torch.full((x.shape[0],), float("inf"), device=x.device)
        step_u = u
        for k in range(self.horizon):  # the nominal policy in closed loop on the model
            if k:
                step_u = self.nominal(pred, self.system.observe(pred, scenes, task.goals), scenes, task)
            pred = self.system.step(pred, self.system.clip_control(step_u))  # (B, nx)
            worst = torch.minimum(worst, self.system.margin(pred[:, None], scenes)[:, 0])
        return worst <= 0  # (B,)


@dataclass
class Rollouts:
    outcome: list[str]  # success, collision or timeout per start
    steps: np.ndarray  # (B,)
    min_margin: np.ndarray  # (B,) meters
    distance: np.ndarray  # (B,) meters travelled
    states: list[np.ndarray]  # per rollout (T + 1, nx)
    observations: list[np.ndarray]  # per rollout (T, n_obs)
    actions: list[np.ndarray]  # per rollout (T, nu)


class _PolicyStep:
    """One step of a policy in a plant: act on the last observation, the plant advances and senses; records each
    episode's observations, commands, states, distance travelled and least margin."""

    def __init__(self, system: TaskSystem, controller: Controller, plant, starts: np.ndarray,
                 obs: torch.Tensor) -> None:
        self.system, self.controller, self.plant, self.obs = system, controller, plant, obs  # obs (A, n_obs)
        batch = len(starts)
        self.states = [[s] for s in starts]
        self.observations: list[list] = [[] for _ in range(batch)]
        self.actions: list[list] = [[] for _ in range(batch)]
        self.min_margin, self.distance = np.full(batch, np.inf, np.float32), np.zeros(batch, np.float32)

    def step(self, t, x, active, scenes, task):
        if hasattr(self.controller, "select"):
            self.controller.select(active)
        u = self.system.clip_control(self.controller(x, self.obs, scenes, task))  # (A, nu)
        nxt = self.plant.step(x, u, active)  # (A, nx)
        obs_next, margin_next = self.plant.sense(nxt, scenes, task.goals, active)
        x_np, n_np, o_np, u_np, m_np = (v.cpu().numpy() for v in (x, nxt, self.obs, u, margin_next))
        for j, i in enumerate(active.tolist()):
            self.observations[i].append(o_np[j])
            self.actions[i].append(u_np[j])
            self.states[i].append(n_np[j])
            self.distance[i] += float(np.hypot(*(n_np[j, :2] - x_np[j, :2])))
            self.min_margin[i] = min(self.min_margin[i], float(m_np[j]))
        self.obs = obs_next
        return nxt, margin_next

    def keep(self, keep):
        self.obs = self.obs[keep]


def rollout(system: TaskSystem, controller: Controller, starts: np.ndarray, scene: Scene, max_steps: int,
            device: str = "cpu", plant=None) -> Rollouts:
    """Run all starts at once until each collides, succeeds or times out.

    ``plant`` is what is evaluated (``safegil_data.worlds.sensed``: one of the system's worlds seen by a set of
    sensors, from ``system.evaluation_worlds()``); the default is the model with its analytic sensors.
    """
    plant = plant or ModelPlant(system)
    starts = np.asarray(starts, torch.empty((), dtype=system.state_dtype).numpy().dtype)  # (B, nx)
    plant.reset(starts)
    batch = len(starts)
    scenes_all = SceneBatch.from_scenes([scene] * batch, device=device)
    task_all = system.task_batch([scene], device)
    task_all = TaskBatch(task_all.goals.expand(batch, -1), task_all.fields.expand(batch, -1, -1))
    x = torch.from_numpy(starts).to(device)  # (B, nx)
    obs, _ = plant.sense(x, scenes_all, task_all.goals, torch.arange(batch, device=device))
    record = _PolicyStep(system, controller, plant, starts, obs)
    ends = run_episodes(system, x, scenes_all, task_all, max_steps, record)
    return Rollouts(ends.terminations, ends.lengths, record.min_margin, record.distance,
                    [np.stack(s) for s in record.states],
                    [np.stack(o) for o in record.observations], [np.stack(a) for a in record.actions])
