"""Shared kernels for planar systems among cylinders: min-over-horizon margins and ray casting."""

from __future__ import annotations

import torch

from safegil_data.scenes import SceneBatch


def min_cylinder_margin(offset_x: torch.Tensor, offset_y: torch.Tensor, start: torch.Tensor,
                        start_margin: torch.Tensor, scenes: SceneBatch) -> torch.Tensor:
    """min over k of the distance to the nearest cylinder, for trajectories given as offsets from their start.

    offset_x, offset_y: (B, H, N) position minus start position, horizon-major; start: (B, 2) meters;
    start_margin: (B,) l at the start (the minimum includes it). Returns (B, N).

    Offsets are small numbers, so |p - c|^2 = |p|^2 - 2 p.c + |c|^2 keeps float32 precision, and the minimum
    over time is taken on squared distances before one square root per sample and obstacle.
    """
    batch, _, samples = offset_x.shape
    sq_norm = torch.addcmul(offset_x * offset_x, offset_y, offset_y)  # (B, H, N) |p_k - p_0|^2
    worst = start_margin[:, None].expand(batch, samples)  # (B, N)
    rel = scenes.obstacles[:, :, :2] - start[:, None, :]  # (B, M, 2) centers relative to the start
    rel_sq = rel.square().sum(-1)  # (B, M)
    scratch = torch.empty_like(offset_x)  # (B, H, N)
    inf = torch.tensor(float("inf"), device=offset_x.device)
    for m in range(scenes.obstacles.shape[1]):  # obstacle slots, not the batch
        cx = rel[:, m, 0, None, None].mul(-2)  # (B, 1, 1)
        cy = rel[:, m, 1, None, None].mul(-2)  # (B, 1, 1)
        torch.addcmul(sq_norm, offset_x, cx, out=scratch).addcmul_(offset_y, cy)  # (B, H, N) |p-c|^2 - |c|^2
        sq = scratch.amin(dim=1).add_(rel_sq[:, m, None]).clamp_(min=0)  # (B, N) min_k |p_k - c|^2
        dist = sq.sqrt_().sub_(scenes.obstacles[:, m, 2, None])  # (B, N)
        worst = torch.minimum(worst, torch.where(scenes.mask[:, m, None], dist, inf))  # (B, N)
    return worst


def exclusive_cumsum(values: torch.Tensor, dim: int) -> torch.Tensor:
    """Cumulative sum that starts at zero: out[k] = sum of values[:k] along ``dim``."""
    out = torch.cumsum(values, dim=dim)
    return out - values


def ray_ranges(origin: torch.Tensor, angles: torch.Tensor, scenes: SceneBatch, max_range: float) -> torch.Tensor:
    """Distance along each ray to the first cylinder surface, capped at ``max_range``; 0 from inside one.

    origin: (B, 2) meters; angles: (B, R) world-frame ray directions in radians. Returns (B, R).
    """
    direction = torch.stack((torch.cos(angles), torch.sin(angles)), dim=-1)  # (B, R, 2)
    to_center = scenes.obstacles[:, None, :, :2] - origin[:, None, None, :]  # (B, 1, M, 2)
    along = (direction[:, :, None, :] * to_center).sum(-1)  # (B, R, M) projection of the center on the ray
    center_sq = to_center.square().sum(-1)  # (B, 1, M)
    radius_sq = scenes.obstacles[:, None, :, 2].square()  # (B, 1, M)
    disc = along.square() - center_sq + radius_sq  # (B, R, M)
    hit = along - torch.sqrt(disc.clamp(min=0))  # (B, R, M) nearest intersection
    inside = center_sq < radius_sq  # (B, 1, M)
    valid = (disc >= 0) & (hit >= 0) & scenes.mask[:, None, :]  # (B, R, M)
    hit = torch.where(valid, hit, torch.tensor(float("inf"), device=origin.device))  # (B, R, M)
    hit = torch.where(inside & scenes.mask[:, None, :], torch.zeros((), device=origin.device), hit)
    return hit.amin(dim=-1).clamp(max=max_range) if hit.shape[-1] else torch.full(
        angles.shape, max_range, device=origin.device)
