"""A track as torch fields on a grid: the signed distance to its edges and the position along it.

Batched kernels sample these fields (bilinear, ``grid_sample``) instead of measuring against thousands of
edge segments, so a margin, a progress step or a LiDAR scan costs the same on a 60 m training loop as on a
343 m Grand Prix circuit. Fields are built once per track (a KD-tree over the densely sampled centerline)
and cached.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch

from safegil_data.tracks import Track

FIELD_RESOLUTION_M = 0.05
FIELD_PAD_M = 2.0
CENTERLINE_SPACING_M = 0.01  # the centerline is sampled this densely: distances are exact to half of it


@dataclass(frozen=True)
class TrackField:
    """Grid fields of one track on one device.

    sdf (1, 1, rows, cols): signed distance (m) to the nearest edge, positive on the track.
    phase (1, 2, rows, cols): (cos, sin) of 2 pi s / L with s the arc length of the nearest centerline point;
    an angle, so interpolating it never crosses the seam at the start line.
    """

    sdf: torch.Tensor
    phase: torch.Tensor
    origin: tuple[float, float]  # m, the center of cell (0, 0)
    extent: tuple[float, float]  # m, from the first to the last cell center along x and y
    length_m: float

    def _grid(self, points: torch.Tensor) -> torch.Tensor:
        flat = points.reshape(1, -1, 1, 2).to(self.sdf.dtype)  # (1, P, 1, 2)
        scale = torch.tensor([2 / self.extent[0], 2 / self.extent[1]], device=points.device)
        offset = torch.tensor([self.origin[0], self.origin[1]], device=points.device)
        return (flat - offset) * scale - 1  # (1, P, 1, 2) in [-1, 1] on the grid

    def margin(self, points: torch.Tensor) -> torch.Tensor:
        """points (..., 2) m -> signed distance (...) m; beyond the grid it keeps falling (off the track)."""
        grid = self._grid(points)  # (1, P, 1, 2)
        value = torch.nn.functional.grid_sample(self.sdf, grid, mode="bilinear", padding_mode="border",
                                                align_corners=True)[0, 0, :, 0]  # (P,)
        beyond = (grid.abs() - 1).clamp(min=0)[0, :, 0] * torch.tensor(self.extent, device=points.device) / 2
        return (value - beyond.sum(-1)).reshape(points.shape[:-1])  # (...)

    def arc_phase(self, points: torch.Tensor) -> torch.Tensor:
        """points (..., 2) -> (..., 2) the (cos, sin) phase of the nearest centerline point."""
        out = torch.nn.functional.grid_sample(self.phase, self._grid(points), mode="bilinear",
                                              padding_mode="border", align_corners=True)[0, :, :, 0]  # (2, P)
        return out.T.reshape(*points.shape[:-1], 2)  # (..., 2)

    def progress(self, before: torch.Tensor, after: torch.Tensor) -> torch.Tensor:
        """Arc length (m) gained moving from ``before`` to ``after`` (..., 2); negative when driving backwards."""
        a, b = self.arc_phase(before), self.arc_phase(after)  # (..., 2)
        cross = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]  # (...)
        dot = (a * b).sum(-1)  # (...)
        return torch.atan2(cross, dot) * (self.length_m / (2 * np.pi))  # (...)

    def trace(self, origins: torch.Tensor, angles: torch.Tensor, max_range_m: float, iterations: int = 48,
              tolerance_m: float = 0.01) -> torch.Tensor:
        """LiDAR ranges to the edges by sphere tracing the distance field.

        origins (B, 2) m, angles (B, R) world-frame rad -> (B, R) m, capped at max_range_m; 0 from off the track.
        """
        direction = torch.stack((torch.cos(angles), torch.sin(angles)), dim=-1).to(self.sdf.dtype)  # (B, R, 2)
        scale = torch.tensor([2 / self.extent[0], 2 / self.extent[1]], device=origins.device)  # (2,)
        start = self._grid(origins).reshape(-1, 1, 2).expand_as(direction)  # (B, R, 2) grid coordinates
        heading = (direction * scale).reshape(1, -1, 1, 2)  # (1, B R, 1, 2) grid units per meter
        start = start.reshape(1, -1, 1, 2)  # (1, B R, 1, 2)
        t = torch.zeros((1, angles.numel(), 1, 1), device=angles.device)  # (1, B R, 1, 1) meters along
        zero = torch.zeros((), device=angles.device)
        for k in range(iterations):
            # Inside the padded grid the border is >= 1.9 m off the track, so a ray never marches past it.
            d = torch.nn.functional.grid_sample(self.sdf, torch.addcmul(start, heading, t), mode="bilinear",
                                                padding_mode="border", align_corners=True)  # (1, 1, B R, 1)
            step = torch.where(d > tolerance_m, d, zero).reshape(t.shape)  # (1, B R, 1, 1)
            t = (t + step).clamp_(max=max_range_m)
            if k % 8 == 7 and not bool(((step > 0) & (t < max_range_m)).any()):
                break
        inside = self.margin(origins) > 0  # (B,)
        return torch.where(inside[:, None], t.reshape(angles.shape), zero)  # (B, R)


def build_field(track: Track, device: torch.device | str = "cpu") -> TrackField:
    """The fields of ``track`` on ``device``, built once per track object (``load_track`` caches those)."""
    return _field(track, str(torch.device(device)))


@lru_cache(maxsize=8)
def _host_fields(track: Track) -> tuple[np.ndarray, np.ndarray, tuple[float, float], tuple[float, float]]:
    (x0, x1), (y0, y1) = track.bounds(FIELD_PAD_M)
    cols = int(np.ceil((x1 - x0) / FIELD_RESOLUTION_M)) + 1
    rows = int(np.ceil((y1 - y0) / FIELD_RESOLUTION_M)) + 1
    xs, ys = np.meshgrid(x0 + FIELD_RESOLUTION_M * np.arange(cols), y0 + FIELD_RESOLUTION_M * np.arange(rows))
    cells = np.stack((xs.ravel(), ys.ravel()), axis=1)

    # The track is the band of widths around its centerline: the signed distance to its edges is the smaller
    # of (left width - offset) and (right width + offset), the offset being the signed distance to the
    # centerline. This stays right where an inner edge folds over itself in a hairpin tighter than the track
    # is wide (Spielberg has one), where a distance to the edge polylines would not.
    from scipy.spatial import cKDTree  # here, not at import: every command loads the racecar's module

    center, s, tangent = track.resampled(CENTERLINE_SPACING_M)
    dist, nearest = cKDTree(center).query(cells, workers=-1)
    left_normal = np.stack((-tangent[:, 1], tangent[:, 0]), axis=1)
    lateral = ((cells - center[nearest]) * left_normal[nearest]).sum(axis=1)
    closed_s = np.concatenate((track.arc_length, [track.length_m]))
    width_left = np.interp(s, closed_s, np.concatenate((track.width_left, track.width_left[:1])))
    width_right = np.interp(s, closed_s, np.concatenate((track.width_right, track.width_right[:1])))
    offset = np.where(lateral >= 0, dist, -dist)  # signed distance to the centerline, left positive
    sdf = np.minimum(width_left[nearest] - offset, width_right[nearest] + offset).reshape(rows, cols)
    sdf = sdf.astype(np.float32)
    angle = 2 * np.pi * s[nearest] / track.length_m
    phase = np.stack((np.cos(angle), np.sin(angle))).reshape(2, rows, cols).astype(np.float32)
    extent = ((cols - 1) * FIELD_RESOLUTION_M, (rows - 1) * FIELD_RESOLUTION_M)
    return sdf, phase, (x0, y0), extent


@lru_cache(maxsize=16)
def _field(track: Track, device: str) -> TrackField:
    sdf, phase, origin, extent = _host_fields(track)
    return TrackField(torch.from_numpy(sdf)[None, None].to(device), torch.from_numpy(phase)[None].to(device),
                      origin, extent, track.length_m)


def cast_rays_on_segments(origins: torch.Tensor, angles: torch.Tensor, segments: torch.Tensor,
                          max_range_m: float) -> torch.Tensor:
    """Exact ray-segment intersection, the reference for the LiDAR: origins (B, 2), angles (B, R),
    segments (S, 4) rows (x0, y0, x1, y1) -> nearest hit distance (B, R), capped at max_range_m."""
    d = torch.stack((torch.cos(angles), torch.sin(angles)), dim=-1)[:, :, None, :]  # (B, R, 1, 2)
    a, e = segments[:, :2], segments[:, 2:] - segments[:, :2]  # (S, 2) each
    ao = a[None, None] - origins[:, None, None, :]  # (B, 1, S, 2)
    denom = d[..., 0] * e[:, 1] - d[..., 1] * e[:, 0]  # (B, R, S)
    t = (ao[..., 0] * e[:, 1] - ao[..., 1] * e[:, 0]) / denom  # (B, R, S)
    u = (ao[..., 0] * d[..., 1] - ao[..., 1] * d[..., 0]) / denom  # (B, R, S)
    hit = (denom.abs() > 1e-12) & (t >= 0) & (u >= 0) & (u <= 1)  # (B, R, S)
    t = torch.where(hit, t, torch.full((), float("inf"), dtype=t.dtype))  # (B, R, S)
    return t.amin(dim=-1).clamp(max=max_range_m)  # (B, R)
