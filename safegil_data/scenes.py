"""Scenes as data: cylinder obstacles in a JSON file, and their padded batched form for torch kernels.

A scene file is a JSON object whose top-level ``obstacles`` is a list of ``{"x", "y", "radius"}``
cylinders in meters. Optional keys: ``bounds`` (``[[x_min, x_max], [y_min, y_max]]``, meters),
``start`` and ``goal`` (lists of numbers in the system's state or position coordinates) and ``name``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
import torch

from safegil_data.errors import SafegilError

_OBSTACLE_KEYS = ("x", "y", "radius")
_KNOWN_KEYS = {"obstacles", "bounds", "start", "goal", "name"}


class SceneError(SafegilError):
    """A scene file or scene value that cannot be used."""


@dataclass(frozen=True)
class Obstacle:
    x: float  # m
    y: float  # m
    radius: float  # m

    def __post_init__(self) -> None:
        for key in _OBSTACLE_KEYS:
            value = getattr(self, key)
            if not isinstance(value, int | float) or isinstance(value, bool) or not math.isfinite(value):
                raise SceneError(f"obstacle {key}={value!r} must be a finite number")
        if self.radius <= 0:
            raise SceneError(f"obstacle radius={self.radius} must be > 0 m")


@dataclass(frozen=True)
class Scene:
    """A 2-D world of cylinders. ``bounds`` is ((x_min, x_max), (y_min, y_max)) in meters."""

    obstacles: tuple[Obstacle, ...]
    bounds: tuple[tuple[float, float], tuple[float, float]] | None = None
    start: tuple[float, ...] | None = None
    goal: tuple[float, ...] | None = None
    name: str = "scene"
    extra: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        if self.bounds is not None:
            for axis, (lo, hi) in zip("xy", self.bounds, strict=True):
                if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                    raise SceneError(f"bounds for {axis} = [{lo}, {hi}] must be finite with min < max")

    @classmethod
    def from_dict(cls, data: object, *, source: str = "scene") -> Scene:
        if not isinstance(data, dict):
            raise SceneError(f"{source}: top level must be a JSON object with 'obstacles', got {type(data).__name__}")
        if "obstacles" not in data:
            raise SceneError(f"{source}: missing top-level 'obstacles' (a list of {{x, y, radius}} in meters)")
        raw = data["obstacles"]
        if not isinstance(raw, list):
            raise SceneError(f"{source}: 'obstacles' must be a list, got {type(raw).__name__}")
        obstacles = []
        for i, item in enumerate(raw):
            if not isinstance(item, dict) or set(_OBSTACLE_KEYS) - set(item):
                raise SceneError(f"{source}: obstacles[{i}]={item!r} must be an object with keys x, y, radius")
            try:
                obstacles.append(Obstacle(*(item[k] for k in _OBSTACLE_KEYS)))
            except SceneError as err:
                raise SceneError(f"{source}: obstacles[{i}]: {err}") from None
        bounds = data.get("bounds")
        if bounds is not None:
            ok = (
                isinstance(bounds, list)
                and len(bounds) == 2
                and all(isinstance(b, list) and len(b) == 2 and all(_is_number(v) for v in b) for b in bounds)
            )
            if not ok:
                raise SceneError(f"{source}: bounds={bounds!r} must be [[x_min, x_max], [y_min, y_max]] in meters")
            bounds = tuple(tuple(float(v) for v in b) for b in bounds)
        vectors = {}
        for key in ("start", "goal"):
            value = data.get(key)
            if value is not None and not (isinstance(value, list) and all(_is_number(v) for v in value)):
                raise SceneError(f"{source}: {key}={value!r} must be a list of numbers")
            vectors[key] = None if value is None else tuple(float(v) for v in value)
        extra = {k: v for k, v in data.items() if k not in _KNOWN_KEYS}
        try:
            return cls(tuple(obstacles), bounds, vectors["start"], vectors["goal"],
                       str(data.get("name", "scene")), extra)
        except SceneError as err:
            raise SceneError(f"{source}: {err}") from None

    def to_dict(self) -> dict:
        out: dict = {"name": self.name, "obstacles": [
            {"x": o.x, "y": o.y, "radius": o.radius} for o in self.obstacles]}
        if self.bounds is not None:
            out["bounds"] = [list(b) for b in self.bounds]
        for key in ("start", "goal"):
            if getattr(self, key) is not None:
                out[key] = list(getattr(self, key))
        out.update(self.extra)
        return out

    def obstacle_array(self) -> torch.Tensor:
        """(M, 3) float32 rows of (x, y, radius)."""
        return torch.tensor([[o.x, o.y, o.radius] for o in self.obstacles], dtype=torch.float32).reshape(-1, 3)


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def load_scene(path: str | Path) -> Scene:
    path = Path(path)
    if not path.is_file():
        raise SceneError(f"scene file {str(path)!r} does not exist")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise SceneError(f"scene file {str(path)!r} is not valid JSON: {err.msg} at line {err.lineno}") from None
    return Scene.from_dict(data, source=str(path))


def default_test_scene(system: str) -> Path:
    """The shipped test scene of a system (``assets/scenes/<system>_test.json``): the paper's evaluation scene."""
    return Path(str(resources.files("safegil_data") / "assets" / "scenes" / f"{system}_test.json"))


def validate_task_scene(system, scene: Scene) -> Scene:
    """A scene a task can run in: at least one cylinder (else l(x) is infinite and the dataset's statistics are
    not valid JSON), and neither the goal nor a fixed start inside a cylinder."""
    source = scene.name
    if not scene.obstacles:
        raise SceneError(f"scene {source!r} has no obstacles: l(x) would be infinite; add at least one cylinder")
    points = {"goal": np.asarray(system.goal_of(scene), np.float64)[:2]} if system.goal_is_a_point else {}
    if scene.start is not None:
        points["start"] = np.asarray(scene.start[:2], np.float64)
    for label, (px, py) in points.items():
        for i, o in enumerate(scene.obstacles):
            if math.hypot(px - o.x, py - o.y) <= o.radius:
                raise SceneError(f"scene {source!r}: the {label} ({px:g}, {py:g}) lies inside obstacles[{i}] "
                                 f"(x={o.x:g}, y={o.y:g}, radius={o.radius:g} m)")
    return scene


def save_scene(scene: Scene, path: str | Path) -> Path:
    path = Path(path)
    path.write_text(json.dumps(scene.to_dict(), indent=2) + "\n")
    return path


@dataclass(frozen=True)
class SceneBatch:
    """Obstacles of B scenes padded to a common count M, for batched margins without a Python loop over B.

    obstacles: (B, M, 3) float32 rows (x, y, radius); mask: (B, M) bool, True where the slot holds an obstacle.
    """

    obstacles: torch.Tensor
    mask: torch.Tensor

    @classmethod
    def from_scenes(cls, scenes: Sequence[Scene], device: torch.device | str = "cpu") -> SceneBatch:
        m = max(1, max((len(s.obstacles) for s in scenes), default=1))
        obstacles = torch.zeros(len(scenes), m, 3)  # (B, M, 3)
        obstacles[..., 2] = 1.0  # padded slots get a harmless radius; the mask hides them
        mask = torch.zeros(len(scenes), m, dtype=torch.bool)  # (B, M)
        for b, scene in enumerate(scenes):
            k = len(scene.obstacles)
            if k:
                obstacles[b, :k] = scene.obstacle_array()
                mask[b, :k] = True
        return cls(obstacles.to(device), mask.to(device))

    @property
    def batch_size(self) -> int:
        return self.obstacles.shape[0]

    def to(self, device: torch.device | str) -> SceneBatch:
        return SceneBatch(self.obstacles.to(device), self.mask.to(device))

    def index(self, idx: torch.Tensor | slice | int) -> SceneBatch:
        """The sub-batch ``idx`` (keeps the batch dimension)."""
        if isinstance(idx, int):
            idx = slice(idx, idx + 1)
        return SceneBatch(self.obstacles[idx], self.mask[idx])

    def expand(self, batch_size: int) -> SceneBatch:
        """Repeat a single scene to ``batch_size`` (views, no copy)."""
        if self.batch_size == batch_size:
            return self
        if self.batch_size != 1:
            raise ValueError(f"cannot expand a scene batch of {self.batch_size} to {batch_size}")
        return SceneBatch(self.obstacles.expand(batch_size, -1, -1), self.mask.expand(batch_size, -1))


def cylinder_margin(position: torch.Tensor, scenes: SceneBatch) -> torch.Tensor:
    """Signed distance (m) from planar positions to the nearest cylinder surface; negative inside one.

    position: (B, ..., 2) with the batch first, matching ``scenes``. Returns (B, ...).
    A scene with no obstacles has margin +inf everywhere.
    """
    batch = position.shape[0]
    flat = position.reshape(batch, -1, 2)  # (B, P, 2)
    centers = scenes.obstacles[:, None, :, :2]  # (B, 1, M, 2)
    radius = scenes.obstacles[:, None, :, 2]  # (B, 1, M)
    dist = torch.linalg.vector_norm(flat[:, :, None, :] - centers, dim=-1) - radius  # (B, P, M)
    dist = dist.masked_fill(~scenes.mask[:, None, :], float("inf"))  # (B, P, M)
    return dist.amin(dim=-1).reshape(position.shape[:-1])  # (B, ...)
