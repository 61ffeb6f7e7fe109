"""The Dubins car of the paper's verification experiment (Sec. IV-A)."""

from __future__ import annotations

import math

import torch

from safegil_data.registry import register_system
from safegil_data.scenes import SceneBatch, cylinder_margin
from safegil_data.systems.base import System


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

        Positions are taken relative to x0 (small numbers, so the expansion |p - c|^2 = |p|^2 - 2 p.c + |c|^2
        keeps float32 precision) and the minimum over time is taken on squared distances, per obstacle,
        before the square root. The heading needs no wrapping: only its cos and sin are used. Equals
        ``System.min_margin_along`` up to float32 rounding (about 1e-5 m).
        """
        batch, samples, horizon, _ = controls.shape
        omega = controls[..., 0].transpose(1, 2)  # (B, H, N), contiguous for horizon-major samples
        heading = torch.empty(batch, horizon, samples, device=x0.device)  # (B, H, N) theta_0 .. theta_{H-1}
        heading[:, 0] = x0[:, 2, None]
        torch.cumsum(omega[:, : horizon - 1], dim=1, out=heading[:, 1:])
        heading[:, 1:].mul_(self.dt).add_(x0[:, None, 2, None])
        step = self.dt * self.speed
        px = torch.cos(heading).cumsum_(dim=1).mul_(step)  # (B, H, N) px_k - px_0, k = 1..H
        py = heading.sin_().cumsum_(dim=1).mul_(step)  # (B, H, N) py_k - py_0
        sq_norm = torch.addcmul(px * px, py, py)  # (B, H, N) |p_k - p_0|^2
        worst = self.margin(x0, scenes)[:, None].expand(batch, samples)  # (B, N) includes x_0
        rel = scenes.obstacles[:, :, :2] - x0[:, None, :2]  # (B, M, 2) centers relative to p_0
        rel_sq = rel.square().sum(-1)  # (B, M)
        scratch = torch.empty_like(px)  # (B, H, N)
        inf = torch.tensor(float("inf"), device=x0.device)
        for m in range(scenes.obstacles.shape[1]):  # obstacle slots, not the batch
            cx = rel[:, m, 0, None, None].mul(-2)  # (B, 1, 1)
            cy = rel[:, m, 1, None, None].mul(-2)  # (B, 1, 1)
            torch.addcmul(sq_norm, px, cx, out=scratch).addcmul_(py, cy)  # (B, H, N) |p - c|^2 - |c - p_0|^2
            sq = scratch.amin(dim=1).add_(rel_sq[:, m, None]).clamp_(min=0)  # (B, N) min_k |p_k - c|^2
            dist = sq.sqrt_().sub_(scenes.obstacles[:, m, 2, None])  # (B, N)
            worst = torch.minimum(worst, torch.where(scenes.mask[:, m, None], dist, inf))  # (B, N)
        return worst
