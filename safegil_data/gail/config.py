"""GAIL's settings (no torch here: the CLI validates them before any heavy import)."""

from __future__ import annotations

from dataclasses import dataclass

from safegil_data.errors import SafegilError
from safegil_data.methods import MethodInfo, register_method


@dataclass(frozen=True)
class GailConfig:
    env_steps: int = 200_000  # policy transitions in the world, in all
    num_envs: int = 64  # episodes side by side
    rollout_steps: int = 32  # steps of every episode per PPO iteration (a batch of num_envs x rollout_steps)
    ppo_epochs: int = 5
    minibatch: int = 512  # transitions
    clip_epsilon: float = 0.2
    gamma: float = 0.99
    gae_lambda: float = 0.95
    entropy_coef: float = 0.0
    policy_lr: float = 3e-4
    critic_lr: float = 1e-3
    discriminator_lr: float = 3e-4
    discriminator_epochs: int = 1  # passes over each rollout's transitions
    gradient_penalty: float = 0.0  # GAILLoss's gp_lambda, (|grad D| - 1)^2 on interpolates; 0 = none (Ho and Ermon)
    initial_std: float = 0.5  # exploration, in normalized action units (the expert's actions have std 1)
    bc_steps: int = 0  # optional behavior-cloning warm start of the policy (Adam, batch 256); 0 = plain GAIL
    max_steps: int | None = None  # episode timeout, steps; None = the system's evaluation timeout
    discriminator_hidden: tuple[int, ...] = (64, 64)
    critic_hidden: tuple[int, ...] = (64, 64)

    def __post_init__(self) -> None:
        for name in ("env_steps", "num_envs", "rollout_steps", "ppo_epochs", "minibatch", "discriminator_epochs"):
            if getattr(self, name) < 1:
                raise SafegilError(f"gail {name}={getattr(self, name)} must be >= 1")
        if self.env_steps < self.num_envs * self.rollout_steps:
            raise SafegilError(f"gail env_steps={self.env_steps} must be at least one rollout, num_envs x "
                               f"rollout_steps = {self.num_envs * self.rollout_steps}")
        if not 0 < self.clip_epsilon < 1 or not 0 < self.gamma <= 1 or not 0 <= self.gae_lambda <= 1:
            raise SafegilError(f"gail clip_epsilon={self.clip_epsilon} must be in (0, 1), gamma={self.gamma} in "
                               f"(0, 1], gae_lambda={self.gae_lambda} in [0, 1]")
        for name in ("policy_lr", "critic_lr", "discriminator_lr", "initial_std"):
            if not getattr(self, name) > 0:
                raise SafegilError(f"gail {name}={getattr(self, name)} must be > 0")
        if self.entropy_coef < 0 or self.gradient_penalty < 0 or self.bc_steps < 0:
            raise SafegilError(f"gail entropy_coef={self.entropy_coef}, gradient_penalty={self.gradient_penalty} "
                               f"and bc_steps={self.bc_steps} must be >= 0")
        if self.max_steps is not None and self.max_steps < 1:
            raise SafegilError(f"gail max_steps={self.max_steps} must be >= 1")

    @property
    def iterations(self) -> int:
        return self.env_steps // (self.num_envs * self.rollout_steps)


register_method(MethodInfo("gail", "GAIL", "GAIL: PPO on a discriminator's reward, trained from the demonstrations",
                           order=7, collects=False))
