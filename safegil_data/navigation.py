"""Privileged cost-to-go fields for the experts: geodesic distance to the goal around the obstacles.

A local sampling planner with a straight-line goal cost stalls in front of cylinders that block its way; a
cost-to-go that already goes around them (Dijkstra on a grid, as the expert knows the scene) does not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from safegil_data.scenes import Scene

_NEIGHBORS = ((0, 1), (1, 0), (1, 1), (1, -1))  # half of the 8-neighborhood; edges are symmetric


@dataclass(frozen=True)
class GridSpec:
    bounds: tuple[tuple[float, float], tuple[float, float]]  # meters
    resolution_m: float = 0.1

    @property
    def shape(self) -> tuple[int, int]:
        (x0, x1), (y0, y1) = self.bounds
        return (int(round((y1 - y0) / self.resolution_m)) + 1, int(round((x1 - x0) / self.resolution_m)) + 1)

    def centers(self) -> tuple[np.ndarray, np.ndarray]:
        (x0, _), (y0, _) = self.bounds
        rows, cols = self.shape
        return np.meshgrid(x0 + self.resolution_m * np.arange(cols), y0 + self.resolution_m * np.arange(rows))


def cost_to_go(scene: Scene, grid: GridSpec, goal_mask_fn, *, inflate_m: float,
               obstacle_cost: float = 50.0) -> np.ndarray:
    """(rows, cols) float32 path length (m) to the goal cells; crossing an inflated obstacle costs extra.

    ``goal_mask_fn(x, y) -> bool array`` marks the goal cells (a disc or a finish line).
    """
    from scipy.sparse import coo_matrix  # here, not at the top: slow to import, and a bad input must fail fast
    from scipy.sparse.csgraph import dijkstra

    xs, ys = grid.centers()
    clearance = np.full(xs.shape, np.inf)
    for o in scene.obstacles:
        clearance = np.minimum(clearance, np.hypot(xs - o.x, ys - o.y) - o.radius)
    cell_cost = np.where(clearance < inflate_m, obstacle_cost, 1.0)
    rows, cols = xs.shape
    index = np.arange(rows * cols).reshape(rows, cols)
    src, dst, weight = [], [], []
    for dr, dc in _NEIGHBORS:
        r0, r1 = max(0, -dr), rows - max(0, dr)
        c0, c1 = max(0, -dc), cols - max(0, dc)
        a = index[r0:r1, c0:c1]
        b = index[r0 + dr:r1 + dr, c0 + dc:c1 + dc]
        length = grid.resolution_m * np.hypot(dr, dc)
        w = length * 0.5 * (cell_cost[r0:r1, c0:c1] + cell_cost[r0 + dr:r1 + dr, c0 + dc:c1 + dc])
        src.append(a.ravel())
        dst.append(b.ravel())
        weight.append(w.ravel())
    src, dst, weight = np.concatenate(src), np.concatenate(dst), np.concatenate(weight)
    graph = coo_matrix((weight, (src, dst)), shape=(rows * cols, rows * cols)).tocsr()
    goals = index[goal_mask_fn(xs, ys)]
    field = dijkstra(graph, directed=False, indices=goals, min_only=True)
    return field.reshape(rows, cols).astype(np.float32)


def sample_field(fields: torch.Tensor, grid: GridSpec, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Bilinear lookup of per-episode fields (B, rows, cols) at positions x, y (B, P) -> (B, P).

    Outside the grid the border value is used (plus the distance beyond the border, so leaving never pays).
    """
    (x0, x1), (y0, y1) = grid.bounds
    gx = (x - x0) / (x1 - x0) * 2 - 1  # (B, P) in [-1, 1] inside
    gy = (y - y0) / (y1 - y0) * 2 - 1  # (B, P)
    coords = torch.stack((gx, gy), dim=-1)[:, :, None, :]  # (B, P, 1, 2)
    value = torch.nn.functional.grid_sample(fields[:, None], coords, mode="bilinear", padding_mode="border",
                                            align_corners=True)[:, 0, :, 0]  # (B, P)
    outside = (x - x.clamp(x0, x1)).abs() + (y - y.clamp(y0, y1)).abs()  # (B, P) meters past the border
    return value + outside
