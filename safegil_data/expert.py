"""The privileged expert: sampling-based MPC (MPPI) on the system's task cost, with the full state and scene."""

from __future__ import annotations

import torch

from safegil_data.mppi import Generators, MPPIKernel, standard_noise
from safegil_data.scenes import SceneBatch
from safegil_data.systems.task import ExpertConfig, TaskBatch, TaskSystem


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
