"""The Dubins car of the paper's verification experiment (Sec. IV-A)."""

from __future__ import annotations

import math

import torch

from safegil_data.registry import register_system
from safegil_data.scenes import SceneBatch, cylinder_margin
from safegil_data.systems.base import System
from safegil_data.systems.planar import exclusive_cumsum, min_cylinder_margin


def wrap_angle(theta: torch.Tensor) -> torch.Tensor:
    """Angles into [-pi, pi)."""
    return torch.remainder(theta + math.pi, 2 * math.pi) - math.pi


@register_system("dubins")
class DubinsCar(System):
    """x = (px, py, theta), u = omega; p' = p + dt * v * (cos, sin)(theta), theta' = theta + dt * omega.

    Defaults are the paper's: dt = 0.1 s, v = 1 m/s, |omega| <= 1 rad/s. The failure set is the union of
    the scene's cylinders.
    """

    name = "dubins"
    state_names = ("px_m", "py_m", "theta_rad")
    control_names = ("omega_rad_s",)

    def __init__(self, dt: float = 0.1, speed: float = 1.0, omega_max: float = 1.0) -> None:
        if dt <= 0 or speed <= 0 or omega_max <= 0:
            raise ValueError(f"dubins: dt={dt} s, speed={speed} m/s and omega_max={omega_max} rad/s must be > 0")
        self.dt = float(dt)
        self.speed = float(speed)
        super().__init__(torch.tensor([-omega_max]), torch.tensor([omega_max]))

    def step(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        theta = x[..., 2]  # (...)
        step = self.dt * self.speed
        return torch.stack(
            (x[..., 0] + step * torch.cos(theta), x[..., 1] + step * torch.sin(theta),
             wrap_angle(theta + self.dt * u[..., 0])), dim=-1)  # (..., 3)

    def margin(self, x: torch.Tensor, scenes: SceneBatch) -> torch.Tensor:
        return cylinder_margin(x[..., :2], scenes)  # (B, ...)

    def min_margin_along(self, x0: torch.Tensor, controls: torch.Tensor, scenes: SceneBatch) -> torch.Tensor:
        """Closed-form rollout of the same Euler steps (cumulative sums instead of a loop over H).

        The heading needs no wrapping here: only its cos and sin are used. Equals ``System.min_margin_along``
        up to float32 rounding (about 1e-5 m).
        """
        omega = controls[..., 0].transpose(1, 2)  # (B, H, N), contiguous for horizon-major samples
        heading = exclusive_cumsum(omega, dim=1).mul_(self.dt).add_(x0[:, None, 2, None])  # (B, H, N) theta_k
        step = self.dt * self.speed
        offset_x = torch.cos(heading).cumsum_(dim=1).mul_(step)  # (B, H, N) px_{k+1} - px_0
        offset_y = heading.sin_().cumsum_(dim=1).mul_(step)  # (B, H, N) py_{k+1} - py_0
        return min_cylinder_margin(offset_x, offset_y, x0[:, :2], self.margin(x0, scenes), scenes)  # (B, N)
