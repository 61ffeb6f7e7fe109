"""Privileged experts, built from their config through a registry keyed by the config's type.

The default is sampling-based MPC (MPPI) on the system's task cost, with the full state and scene; a system
plans on its own model, which may be reduced-order beside a full-order world. Another expert (the racecar's
pure pursuit) registers its config type with ``register_expert`` in its own module.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from safegil_data.errors import SafegilError
from safegil_data.mppi import Generators, MPPIKernel, standard_noise
from safegil_data.scenes import SceneBatch
from safegil_data.systems.task import ExpertConfig, TaskBatch, TaskSystem

_EXPERTS: dict[type, Callable] = {}


def register_expert(config_type: type):
    """Register the expert class built from configs of ``config_type``: ``cls(system, config, device)``."""

    def add(cls):
        if _EXPERTS.get(config_type, cls) is not cls:
            raise KeyError(f"an expert is already registered for {config_type.__name__}")
        _EXPERTS[config_type] = cls
        return cls

    return add


def make_expert(system: TaskSystem, config, device: torch.device | str = "cpu"):
    factory = _EXPERTS.get(type(config))
    if factory is None:
        raise SafegilError(f"no expert is registered for a {type(config).__name__}; registered: "
                           f"{', '.join(sorted(t.__name__ for t in _EXPERTS))}")
    return factory(system, config, device)


@register_expert(ExpertConfig)
class SamplingMPCExpert:
    """pi*(x): one MPPI step per call over B states, warm-started from each state's shifted previous plan.

    Sample 0 of every state is the warm start itself (no noise), so a good plan is never lost to sampling.
    """

    def __init__(self, system: TaskSystem, config: ExpertConfig, device: torch.device | str = "cpu") -> None:
        self.system = system
        self.config = config
        self.device = torch.device(device)
        self.low = system.u_low.to(self.device)  # (nu,)
        self.high = system.u_high.to(self.device)  # (nu,)
        self.std = (config.noise_std * system.u_half_range).to(self.device)  # (nu,)
        self.kernel = MPPIKernel(None, config.temperature, keep_mean_sample=True)  # every sample, of -cost

    def initial_plan(self, batch: int) -> torch.Tensor:
        """(B, H, nu) the control center, the plan before the first step."""
        return self.system.u_center.to(self.device).expand(batch, self.config.horizon, -1).clone()

    def act(self, x: torch.Tensor, scenes: SceneBatch, task: TaskBatch, plan: torch.Tensor,
            generator: Generators) -> tuple[torch.Tensor, torch.Tensor]:
        """x (B, nx), plan (B, H, nu) -> action (B, nu), next plan (B, H, nu) (already shifted)."""
        cfg = self.config
        noise = standard_noise(x.shape[0], cfg.num_samples, cfg.horizon, self.system.nu, generator, self.device)
        controls = self.kernel.sample(plan, noise, self.std, self.low, self.high)  # (B, N, H, nu)
        cost = self.system.expert_cost(x, controls, scenes, task)  # (B, N)
        sequence, _ = self.kernel.combine(controls, -cost)  # (B, H, nu)
        shifted = torch.cat((sequence[:, 1:], sequence[:, -1:]), dim=1)  # (B, H, nu)
        return sequence[:, 0], shifted
