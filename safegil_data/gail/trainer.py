"""GAIL (Ho and Ermon, 2016): the MLP policy trained by PPO on a discriminator's reward, in the system's own world.

The losses are torchrl's: ``GAILLoss`` for the discriminator (expert frames labelled 1, the policy's 0, with its
gradient penalty), ``ClipPPOLoss`` for the policy and critic, ``GAE`` for the advantages. What no library does for
us is the environment: :class:`TaskEpisodes` runs ``num_envs`` episodes of the task side by side through the same
world as evaluation (``ModelPlant``: the system's step, sensors and margin; for the quadruped the MuJoCo robot and
its trot), each restarted in a fresh training scene when it collides, succeeds or times out.

The policy acts in lerobot's normalized spaces (observation and action standardized with the dataset's stats),
so its mean network is exactly the ``safegil_mlp`` network that evaluation loads; the exploration noise is a
learned state-independent standard deviation that the checkpoint does not keep (evaluation is deterministic).

The reward is -log(1 - D) (D = the probability of "expert"), Ho and Ermon's choice for tasks that end on
failure: it is positive, so a collision (the end of an episode, no value after it) forfeits the reward the rest
of the episode would have earned. Reaching the goal also ends an episode, but the value bootstraps there as at a
timeout: the goal is a cut of the episode, not a loss (with a logit or log D reward, whose mean is negative while
the discriminator wins, ending early pays and the policy learns to collide).
"""

from __future__ import annotations

import copy
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

from safegil_data.gail.config import GailConfig
from safegil_data.scenes import SceneBatch
from safegil_data.systems.task import TaskSystem
from safegil_data.worlds.sensed import ModelPlant


def quiet_import():
    """torchrl 0.15 warns at import that its support of torch < 2.13 ends in 0.17 (pyproject pins < 0.17), and
    installs a 'once' filter for DeprecationWarning first, so only recording the import's warnings hides it."""
    return warnings.catch_warnings(record=True)


def mlp(width: int, hidden: tuple[int, ...], out: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [nn.Linear(width, h), nn.Tanh()]
        width = h
    return nn.Sequential(*layers, nn.Linear(width, out))


class Discriminator(nn.Module):
    """D(o, a) = P(expert | o, a) on normalized observations and actions; ``logit`` is the policy's reward."""

    def __init__(self, n_obs: int, nu: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.net = mlp(n_obs + nu, hidden, 1)

    def logit(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([observation, action], -1))  # (..., 1)

    def forward(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.logit(observation, action))  # GAILLoss takes probabilities (BCELoss)


def gail_reward(discriminator: Discriminator, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """-log(1 - D(o, a)) = softplus(logit), capped at 10 nats."""
    return nn.functional.softplus(discriminator.logit(observation, action)).clamp(max=10.0)


class GaussianHead(nn.Module):
    """loc = the policy's mean network, scale = a learned standard deviation shared by all states."""

    def __init__(self, mean: nn.Module, nu: int, initial_std: float) -> None:
        super().__init__()
        self.mean = mean
        self.log_std = nn.Parameter(torch.full((nu,), math.log(initial_std)))

    def forward(self, observation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc = self.mean(observation)  # (..., nu)
        return loc, self.log_std.exp().expand_as(loc)


class TaskEpisodes:
    """``num_envs`` episodes in the system's world, each restarted in a new training scene when it ends.

    Scenes and starts come from ``rng`` in the order episodes end, so a seed fixes the whole stream."""

    def __init__(self, system: TaskSystem, num_envs: int, max_steps: int, rng: np.random.Generator,
                 device: str = "cpu") -> None:
        self.system, self.max_steps, self.rng, self.device = system, max_steps, rng, device
        self.plant = ModelPlant(system)
        self.rows = torch.arange(num_envs)
        self.scenes = [system.sample_scene(rng) for _ in range(num_envs)]
        self.x = torch.from_numpy(np.stack([system.sample_start(rng, s) for s in self.scenes])).to(device)  # (B, nx)
        self.t = torch.zeros(num_envs, dtype=torch.long)
        self._rebuild()
        self.obs, _ = self.plant.sense(self.x, self.batch, self.goals, self.rows)  # (B, n_obs)
        self.finished = {"success": 0, "collision": 0, "timeout": 0}

    def _rebuild(self) -> None:
        self.batch = SceneBatch.from_scenes(self.scenes, device=self.device)
        self.goals = torch.from_numpy(np.stack([self.system.goal_of(s) for s in self.scenes])).to(self.device)

    def step(self, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Apply ``u`` (B, nu); returns (next observation before any restart, collided, ended), each (B, ...).
        ``self.obs`` is then the observation the next step acts on (a restarted episode's first)."""
        nxt = self.plant.step(self.x, self.system.clip_control(u).to(self.x.dtype), self.rows)  # (B, nx)
        obs_next, margin = self.plant.sense(nxt, self.batch, self.goals, self.rows)
        self.t += 1
        end = self.system.step_end(nxt, margin, self.goals, self.t.to(margin.device), self.max_steps).cpu()
        collided, done = end.collided, end.done
        terminated = collided  # no value after a failure; the goal and the timeout bootstrap (see the module doc)
        self.x, self.obs = nxt, obs_next
        ended = torch.nonzero(done)[:, 0].tolist()
        for i in ended:
            self.finished[end.termination(i)] += 1
            self.scenes[i] = self.system.sample_scene(self.rng)
        if ended:
            self._rebuild()
            rows = torch.tensor(ended)
            starts = np.stack([self.system.sample_start(self.rng, self.scenes[i]) for i in ended])
            self.x = self.x.clone()
            self.x[rows] = torch.from_numpy(starts).to(self.x)
            self.t[rows] = 0
            fresh, _ = self.plant.sense(self.x[rows], self.batch.index(rows), self.goals[rows], rows)
            self.obs = self.obs.clone()
            self.obs[rows] = fresh
        return obs_next, terminated, done


@dataclass
class GailResult:
    iterations: list[dict]  # per PPO iteration: discriminator reward and accuracy, episodes finished
    env_steps: int
    seconds: float
    reward_before: float  # the initial policy's rollouts, judged by a fresh discriminator (``_judge``)
    reward_after: float  # the trained policy's, judged alike (the same random streams for scenes, starts, noise)
    optimizer: torch.optim.Optimizer = field(repr=False)  # the policy's and critic's (saved with the checkpoint)


def train_gail(system: TaskSystem, policy_net: nn.Module, expert_observation: torch.Tensor,
               expert_action: torch.Tensor, normalize_observation: Callable[[torch.Tensor], torch.Tensor],
               unnormalize_action: Callable[[torch.Tensor], torch.Tensor], config: GailConfig, seed: int,
               on_iteration: Callable[[dict], None] | None = None) -> GailResult:
    """Train ``policy_net`` (normalized observation -> normalized action mean) in place.

    ``expert_observation`` (F, n_obs) and ``expert_action`` (F, nu) are the demonstrations, normalized. Every draw
    comes from ``seed``: scenes and starts from a numpy generator, minibatches from a torch generator, and the
    policy's exploration from torch's global generator, seeded here and restored on return (torchrl's actor
    samples from it)."""
    import time

    with quiet_import():
        from torchrl.modules import ValueOperator
        from torchrl.objectives import ClipPPOLoss
        from torchrl.objectives.value import GAE

    started = time.perf_counter()
    n_obs, nu = expert_observation.shape[1], expert_action.shape[1]
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        generator = torch.Generator().manual_seed(seed)
        head = GaussianHead(policy_net, nu, config.initial_std)
        actor = _actor(head)
        critic = ValueOperator(mlp(n_obs, config.critic_hidden, 1), in_keys=["observation"])
        discriminator = Discriminator(n_obs, nu, config.discriminator_hidden)
        gail_loss = make_gail_loss(discriminator, config.gradient_penalty)
        ppo_loss = ClipPPOLoss(actor, critic, clip_epsilon=config.clip_epsilon,
                               entropy_bonus=config.entropy_coef > 0, entropy_coeff=config.entropy_coef,
                               normalize_advantage=True)
        advantage = GAE(gamma=config.gamma, lmbda=config.gae_lambda, value_network=critic, average_gae=False)
        policy_optimizer = torch.optim.Adam([{"params": head.parameters(), "lr": config.policy_lr},
                                             {"params": critic.parameters(), "lr": config.critic_lr}])
        discriminator_optimizer = torch.optim.Adam(discriminator.parameters(), lr=config.discriminator_lr)

        if config.bc_steps:
            behavior_clone(policy_net, expert_observation, expert_action, config.bc_steps, generator)

        initial = copy.deepcopy(head)
        max_steps = config.max_steps or system.evaluation_max_steps()
        rng = np.random.default_rng(np.random.SeedSequence(seed))
        episodes = TaskEpisodes(system, config.num_envs, max_steps, rng)
        log: list[dict] = []
        for iteration in range(config.iterations):
            data = _rollout(actor, episodes, config.rollout_steps, normalize_observation, unnormalize_action)
            flat = data.reshape(-1)  # (B T,)
            accuracy = np.mean([update_discriminator(gail_loss, discriminator, discriminator_optimizer,
                                                     flat["observation"], flat["action"], expert_observation,
                                                     expert_action, config.minibatch, generator)
                                for _ in range(config.discriminator_epochs)])
            with torch.no_grad():
                reward = gail_reward(discriminator, data["observation"], data["action"])  # (B, T, 1)
                data["next", "reward"] = reward
                advantage(data)
            flat = data.reshape(-1)
            for _ in range(config.ppo_epochs):
                for rows in torch.randperm(len(flat), generator=generator).split(config.minibatch):
                    losses = ppo_loss(flat[rows])
                    total = losses["loss_objective"] + losses["loss_critic"] + losses.get("loss_entropy", 0.0)
                    policy_optimizer.zero_grad()
                    total.backward()
                    nn.utils.clip_grad_norm_(list(head.parameters()) + list(critic.parameters()), 1.0)
                    policy_optimizer.step()
            entry = {"iteration": iteration, "env_steps": (iteration + 1) * len(flat),
                     "reward": float(reward.mean()), "discriminator_accuracy": float(accuracy),
                     "policy_std": head.log_std.exp().mean().item(), **episodes.finished}
            log.append(entry)
            if on_iteration is not None:
                on_iteration(entry)
        scores = [_judge(policy, system, max_steps, expert_observation, expert_action, normalize_observation,
                         unnormalize_action, config, seed) for policy in (initial, head)]
    steps = config.iterations * config.num_envs * config.rollout_steps
    return GailResult(log, steps, time.perf_counter() - started, *scores, policy_optimizer)


def _judge(head, system, max_steps, expert_observation, expert_action, normalize_observation, unnormalize_action,
           config: GailConfig, seed: int, passes: int = 10) -> float:
    """How expert-like a policy's rollouts are: the mean reward that a discriminator trained afresh (the same seed
    for every policy) to tell them from the expert's frames still gives them. Training's own discriminator cannot
    judge the policy it started from: it has not seen those states for a long time."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 1]))
    episodes = TaskEpisodes(system, config.num_envs, max_steps, rng)
    torch.manual_seed(seed + 1)
    data = _rollout(_actor(head), episodes, config.rollout_steps, normalize_observation, unnormalize_action)
    flat = data.reshape(-1)
    judge = Discriminator(expert_observation.shape[1], expert_action.shape[1], config.discriminator_hidden)
    loss = make_gail_loss(judge, config.gradient_penalty)
    optimizer = torch.optim.Adam(judge.parameters(), lr=config.discriminator_lr)
    generator = torch.Generator().manual_seed(seed + 1)
    for _ in range(passes):
        update_discriminator(loss, judge, optimizer, flat["observation"], flat["action"], expert_observation,
                             expert_action, config.minibatch, generator)
    with torch.no_grad():
        return float(gail_reward(judge, flat["observation"], flat["action"]).mean())


def _actor(head: GaussianHead):
    """The stochastic policy as torchrl's actor. It samples (tensordict's default interaction is the
    distribution's mode: no exploration, and a log-probability gradient of zero for the mean)."""
    from tensordict.nn import InteractionType, TensorDictModule

    with quiet_import():
        from torchrl.modules import IndependentNormal, ProbabilisticActor
    return ProbabilisticActor(TensorDictModule(head, ["observation"], ["loc", "scale"]), in_keys=["loc", "scale"],
                              distribution_class=IndependentNormal, return_log_prob=True,
                              default_interaction_type=InteractionType.RANDOM)


def _rollout(actor, episodes: TaskEpisodes, steps: int, normalize_observation, unnormalize_action):
    """(B, T) transitions of the policy's exploration in the world, as the tensordict torchrl's losses read."""
    from tensordict import TensorDict

    out = []
    obs = normalize_observation(episodes.obs)
    with torch.no_grad():
        for _ in range(steps):
            td = actor(TensorDict({"observation": obs}, batch_size=[len(obs)]))
            obs_next, terminated, done = episodes.step(unnormalize_action(td["action"]))
            td["next"] = TensorDict({"observation": normalize_observation(obs_next),
                                     "terminated": terminated[:, None], "done": done[:, None]},
                                    batch_size=[len(obs)])
            out.append(td)
            obs = normalize_observation(episodes.obs)
    return torch.stack(out, dim=1)  # (B, T): time last, as GAE reads it


def update_discriminator(loss, discriminator: Discriminator, optimizer: torch.optim.Optimizer,
                         observation: torch.Tensor, action: torch.Tensor, expert_observation: torch.Tensor,
                         expert_action: torch.Tensor, minibatch: int, generator: torch.Generator) -> float:
    """One pass of torchrl's ``GAILLoss`` over the policy's (observation, action) pairs (M, ...) in minibatches,
    each beside as many expert frames drawn from ``generator``; returns the accuracy on the pairs seen."""
    from tensordict import TensorDict

    correct = 0
    for rows in torch.randperm(len(observation), generator=generator).split(minibatch):
        picks = torch.randint(len(expert_observation), (len(rows),), generator=generator)
        batch = TensorDict({"observation": expert_observation[picks], "action": expert_action[picks],
                            "collector_observation": observation[rows], "collector_action": action[rows]},
                           batch_size=[len(rows)])
        losses = loss(batch)
        optimizer.zero_grad()
        losses["loss"].backward()  # GAILLoss has added its gradient penalty (gp_loss is a detached copy)
        optimizer.step()
        with torch.no_grad():
            correct += int((discriminator(batch["observation"], batch["action"]) > 0.5).sum()
                           + (discriminator(observation[rows], action[rows]) < 0.5).sum())
    return correct / (2 * len(observation))


def make_gail_loss(discriminator: Discriminator, gradient_penalty: float):
    from tensordict.nn import TensorDictModule

    with quiet_import():
        from torchrl.objectives import GAILLoss
    return GAILLoss(TensorDictModule(discriminator, ["observation", "action"], ["d_logits"]),
                    use_grad_penalty=gradient_penalty > 0, gp_lambda=gradient_penalty)


def behavior_clone(net: nn.Module, observation: torch.Tensor, action: torch.Tensor, steps: int,
                   generator: torch.Generator, batch: int = 256, lr: float = 1e-3) -> None:
    """Mean squared error on normalized actions, as the BC policy's own loss."""
    optimizer = torch.optim.Adam(net.parameters(), lr=lr)
    for _ in range(steps):
        rows = torch.randint(len(observation), (batch,), generator=generator)
        loss = nn.functional.mse_loss(net(observation[rows]), action[rows])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
