"""The batched black-box system interface shared by MPPI, experts, collection and tests."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import torch

from safegil_data.scenes import SceneBatch


@dataclass(frozen=True)
class WorldState:
    """The state of B episodes in a simulator world: its name and (B, width) states (physics, then memory)."""

    name: str
    states: torch.Tensor


class BoxControls:
    """Box control bounds ``u_low`` <= u <= ``u_high`` (nu,), seen by the adversary as center and half-range."""

    u_low: torch.Tensor
    u_high: torch.Tensor

    @property
    def u_center(self) -> torch.Tensor:
        return (self.u_high + self.u_low) / 2  # (nu,)

    @property
    def u_half_range(self) -> torch.Tensor:
        return (self.u_high - self.u_low) / 2  # (nu,)


class System(BoxControls, ABC):
    """Discrete-time dynamics ``x' = f(x, u)`` with box control bounds and a safety margin ``l(x)``.

    Every tensor is batch-first, states in ``state_dtype`` (float32 unless a simulator needs its own float64),
    everything else float32; the system holds no per-episode state, so one instance serves
    any batch on any device. Control bounds may be asymmetric: the adversary works on their center and
    half-range per dimension.
    """

    name: ClassVar[str]
    state_names: ClassVar[tuple[str, ...]]
    control_names: ClassVar[tuple[str, ...]]
    dt: float  # s, one control step
    state_dtype = torch.float32  # what the adversary's samples start from (a simulator may need float64)
    chunk_sample_steps: int | None = None  # the adversary's sample-steps per chunk; None = the device's default

    def __init__(self, u_low: torch.Tensor, u_high: torch.Tensor) -> None:
        u_low = torch.as_tensor(u_low, dtype=torch.float32).reshape(-1)
        u_high = torch.as_tensor(u_high, dtype=torch.float32).reshape(-1)
        if u_low.shape != (self.nu,) or u_high.shape != (self.nu,) or not bool((u_low < u_high).all()):
            raise ValueError(f"{self.name}: control bounds must be {self.nu} values with low < high, "
                             f"got low={u_low.tolist()} high={u_high.tolist()}")
        self.u_low = u_low  # (nu,)
        self.u_high = u_high  # (nu,)

    @property
    def nx(self) -> int:
        return len(self.state_names)

    @property
    def nu(self) -> int:
        return len(self.control_names)

    @abstractmethod
    def step(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """x (..., nx), u (..., nu) -> next state (..., nx). Leading dims are batch dims."""

    @abstractmethod
    def margin(self, x: torch.Tensor, scenes: SceneBatch) -> torch.Tensor:
        """Signed distance to the failure set, negative inside. x (B, ..., nx) with scene b for row b -> (B, ...)."""

    def min_margin_along(self, x0: torch.Tensor, controls: torch.Tensor, scenes: SceneBatch) -> torch.Tensor:
        """min over k in {0..H} of l(x_k) for open-loop control sequences from x0.

        x0 (B, nx), controls (B, N, H, nu) -> (B, N). The current state is included. Override for a faster
        rollout; the result must equal this loop.
        """
        batch, samples, horizon, _ = controls.shape
        x = x0[:, None, :].expand(batch, samples, self.nx)  # (B, N, nx)
        worst = self.margin(x, scenes)  # (B, N)
        for k in range(horizon):
            x = self.step(x, controls[:, :, k])  # (B, N, nx)
            worst = torch.minimum(worst, self.margin(x, scenes))  # (B, N)
        return worst

    def rollout(self, x0: torch.Tensor, controls: torch.Tensor) -> torch.Tensor:
        """x0 (B, nx), controls (B, T, nu) -> states (B, T + 1, nx), x0 first."""
        states = [x0]
        for k in range(controls.shape[1]):
            states.append(self.step(states[-1], controls[:, k]))  # (B, nx)
        return torch.stack(states, dim=1)  # (B, T + 1, nx)

    def adversary_state(self, x: torch.Tensor, world: WorldState | None = None) -> torch.Tensor:
        """The state the adversary's samples start from, given the task state x (B, nx): x itself for a model
        (also when the episodes run in a simulator: the model sees the task state)."""
        return x

    def clip_control(self, u: torch.Tensor) -> torch.Tensor:
        return torch.maximum(torch.minimum(u, self.u_high.to(u.device)), self.u_low.to(u.device))

    def describe(self) -> dict:
        return {"name": self.name, "dt_s": self.dt, "state_names": list(self.state_names),
                "control_names": list(self.control_names), "u_low": self.u_low.tolist(),
                "u_high": self.u_high.tolist()}
