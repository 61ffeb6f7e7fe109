"""Race tracks as data, in the F1TENTH racetrack format, and their geometry.

A track file is the F1TENTH centerline CSV: one row ``x_m, y_m, w_tr_right_m, w_tr_left_m`` per waypoint of a
closed loop, in driving order (``#`` lines are comments). The right and left widths are measured from the
centerline to the track edges, right and left of the driving direction. A map YAML beside it
(``<name>_map.yaml``, ``resolution``, ``origin``, ``image``) is read when present and kept as metadata; the
geometry always comes from the centerline.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np

from safegil_data.errors import SafegilError

CENTERLINE_SUFFIX = "_centerline"
COLUMNS = ("x_m", "y_m", "w_tr_right_m", "w_tr_left_m")
MIN_WAYPOINTS = 8
MAX_FOLDED_WAYPOINTS = 8  # waypoints where an edge may fold (hairpins of real maps); more rejects the track


def _first_crossing(points: np.ndarray, chunk: int = 256) -> tuple[int, int] | None:
    """(i, j), i < j, of the first pair of non-adjacent segments of a closed polyline that intersect, or None."""
    p0, p1 = points, np.roll(points, -1, axis=0)  # (P, 2) segment i runs p0[i] -> p1[i]
    n = len(points)
    d = p1 - p0

    def side(o, direction, q):  # sign of the cross product (direction x (q - o)), broadcast
        return np.sign(direction[..., 0] * (q[..., 1] - o[..., 1]) - direction[..., 1] * (q[..., 0] - o[..., 0]))

    def on(o, direction, q):  # q on the segment o -> o + direction (given it is on the line)
        t = ((q - o) * direction).sum(-1)
        return (t >= 0) & (t <= (direction * direction).sum(-1))

    for lo in range(0, n, chunk):
        i = np.arange(lo, min(lo + chunk, n))[:, None]  # (C, 1)
        j = np.arange(n)[None, :]  # (1, P)
        a0, ad, a1, b0, b1, bd = p0[i], d[i], p1[i], p0[j], p1[j], d[j]
        s_b0, s_b1, s_a0, s_a1 = side(a0, ad, b0), side(a0, ad, b1), side(b0, bd, a0), side(b0, bd, a1)
        proper = (s_b0 * s_b1 < 0) & (s_a0 * s_a1 < 0)
        # touching: an end of one segment on the other (a crossing through a waypoint, a repeated waypoint)
        touch = (((s_b0 == 0) & on(a0, ad, b0)) | ((s_b1 == 0) & on(a0, ad, b1))
                 | ((s_a0 == 0) & on(b0, bd, a0)) | ((s_a1 == 0) & on(b0, bd, a1)))
        hit = (proper | touch) & (j > i + 1) & ~((i == 0) & (j == n - 1))  # (C, P), non-neighbours only
        if hit.any():
            ci, cj = np.argwhere(hit)[0]
            return int(i[ci, 0]), int(cj)
    return None


class TrackError(SafegilError):
    """A track file or track value that cannot be used."""


@dataclass(frozen=True, eq=False)  # compared and hashed by identity: arrays inside
class Track:
    """A closed loop: centerline waypoints (P, 2) m in driving order and the widths to the right and left edge."""

    centerline: np.ndarray
    width_right: np.ndarray  # (P,) m
    width_left: np.ndarray  # (P,) m
    name: str = "track"
    source: str = ""
    map_info: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        c = np.asarray(self.centerline, np.float64)
        if c.ndim != 2 or c.shape[1] != 2 or len(c) < MIN_WAYPOINTS:
            raise TrackError(f"{self.name}: centerline must be at least {MIN_WAYPOINTS} (x, y) waypoints, "
                             f"got shape {c.shape}")
        for key in ("width_right", "width_left"):
            w = np.asarray(getattr(self, key), np.float64)
            if w.shape != (len(c),):
                raise TrackError(f"{self.name}: {key} must be {len(c)} widths, got shape {w.shape}")
            bad = np.flatnonzero(~(np.isfinite(w) & (w > 0)))
            if bad.size:
                raise TrackError(f"{self.name}: {key}[{bad[0]}]={w[bad[0]]} must be a finite width > 0 m")
        if not np.all(np.isfinite(c)):
            raise TrackError(f"{self.name}: centerline has non-finite coordinates")
        if np.any(self.segment_lengths < 1e-6):
            bad = int(np.argmin(self.segment_lengths))
            raise TrackError(f"{self.name}: waypoints {bad} and {(bad + 1) % len(c)} coincide")
        crossing = _first_crossing(c)
        if crossing is not None:
            i, j = crossing
            raise TrackError(f"{self.name}: the centerline crosses itself: segment {i} (waypoint {i} at "
                             f"({c[i, 0]:g}, {c[i, 1]:g})) intersects segment {j} (waypoint {j} at "
                             f"({c[j, 0]:g}, {c[j, 1]:g}))")
        self._check_folds(c)

    def _check_folds(self, c: np.ndarray) -> None:
        """An edge folds over itself where its half-width exceeds the radius of curvature on the inner side.
        Real maps have the odd folded waypoint in hairpins (Spielberg: a few); more is a broken track."""
        before, after = np.roll(c, 1, axis=0), np.roll(c, -1, axis=0)
        a, b = np.linalg.norm(c - before, axis=1), np.linalg.norm(after - c, axis=1)
        chord = np.linalg.norm(after - before, axis=1)
        cross = (c - before)[:, 0] * (after - c)[:, 1] - (c - before)[:, 1] * (after - c)[:, 0]  # > 0: left turn
        with np.errstate(divide="ignore"):
            radius = a * b * chord / np.maximum(2 * np.abs(cross), 1e-300)  # circumradius of three waypoints
        inner = np.where(cross > 0, self.width_left, self.width_right)
        folded = np.flatnonzero(inner > radius)
        if folded.size > MAX_FOLDED_WAYPOINTS:
            i = int(folded[0])
            side = "left" if cross[i] > 0 else "right"
            raise TrackError(f"{self.name}: the {side} edge folds over itself at {folded.size} waypoints (at most "
                             f"{MAX_FOLDED_WAYPOINTS} allowed), first at waypoint {i}: w_tr_{side}_m={inner[i]:g} "
                             f"> radius of curvature {radius[i]:.3g} m")

    @property
    def segment_lengths(self) -> np.ndarray:
        """(P,) length of the segment from waypoint i to i + 1 (the last one closes the loop)."""
        return np.linalg.norm(np.roll(self.centerline, -1, axis=0) - self.centerline, axis=1)

    @property
    def length_m(self) -> float:
        return float(self.segment_lengths.sum())

    @property
    def arc_length(self) -> np.ndarray:
        """(P,) distance along the centerline from waypoint 0 to each waypoint."""
        return np.concatenate(([0.0], np.cumsum(self.segment_lengths)[:-1]))

    def tangents(self) -> np.ndarray:
        """(P, 2) unit tangents at the waypoints (central differences around the loop)."""
        d = np.roll(self.centerline, -1, axis=0) - np.roll(self.centerline, 1, axis=0)
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def edges(self) -> tuple[np.ndarray, np.ndarray]:
        """(right, left) edge polylines (P, 2) each, closed implicitly."""
        t = self.tangents()
        left_normal = np.stack((-t[:, 1], t[:, 0]), axis=1)
        return (self.centerline - self.width_right[:, None] * left_normal,
                self.centerline + self.width_left[:, None] * left_normal)

    def outlines(self) -> list[np.ndarray]:
        """(right, left) edges as closed polylines (P + 1, 2), for drawing."""
        return [np.concatenate((edge, edge[:1])) for edge in self.edges()]

    def edge_segments(self) -> np.ndarray:
        """(2P, 4) wall segments (x0, y0, x1, y1) along both edges."""
        parts = [np.concatenate((e, np.roll(e, -1, axis=0)), axis=1) for e in self.edges()]
        return np.concatenate(parts)

    def bounds(self, pad_m: float = 0.0) -> tuple[tuple[float, float], tuple[float, float]]:
        points = np.concatenate(self.edges())
        lo, hi = points.min(axis=0) - pad_m, points.max(axis=0) + pad_m
        return (float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1]))

    def resampled(self, spacing_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Points (Q, 2), arc lengths (Q,) and unit tangents (Q, 2) every ``spacing_m`` along the centerline."""
        s = self.arc_length
        total = self.length_m
        q = np.arange(0.0, total, spacing_m)
        closed = np.concatenate((self.centerline, self.centerline[:1]))
        s_closed = np.concatenate((s, [total]))
        points = np.stack([np.interp(q, s_closed, closed[:, i]) for i in range(2)], axis=1)
        seg = np.clip(np.searchsorted(s_closed, q, side="right") - 1, 0, len(s) - 1)
        d = closed[seg + 1] - closed[seg]
        return points, q, d / np.linalg.norm(d, axis=1, keepdims=True)

    def pose_at(self, s_m: np.ndarray, lateral_m: np.ndarray | float = 0.0) -> np.ndarray:
        """(n, 3) poses (x, y, heading) at arc lengths s_m, shifted ``lateral_m`` to the left, facing along."""
        s = np.mod(np.atleast_1d(np.asarray(s_m, np.float64)), self.length_m)
        arc = self.arc_length
        seg = np.clip(np.searchsorted(arc, s, side="right") - 1, 0, len(arc) - 1)
        nxt = np.roll(self.centerline, -1, axis=0)
        frac = (s - arc[seg]) / self.segment_lengths[seg]
        point = self.centerline[seg] + frac[:, None] * (nxt[seg] - self.centerline[seg])
        d = nxt[seg] - self.centerline[seg]
        heading = np.arctan2(d[:, 1], d[:, 0])
        left = np.stack((-np.sin(heading), np.cos(heading)), axis=1)
        point = point + np.asarray(lateral_m, np.float64).reshape(-1, 1) * left
        return np.concatenate((point, heading[:, None]), axis=1)

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        rows = np.column_stack((self.centerline, self.width_right, self.width_left))
        path.write_text("# " + ", ".join(COLUMNS) + "\n"
                        + "".join(", ".join(f"{v:.6f}" for v in row) + "\n" for row in rows))
        return path


def load_track(path: str | Path) -> Track:
    """Read an F1TENTH centerline CSV (and its map YAML when present); one-line errors for malformed files."""
    path = Path(path)
    if not path.is_file():
        raise TrackError(f"track file {str(path)!r} does not exist")
    return _load_cached(str(path.resolve()), path.stat().st_mtime_ns)


@lru_cache(maxsize=16)
def _load_cached(path_str: str, _mtime_ns: int) -> Track:
    path = Path(path_str)
    rows = []
    for lineno, line in enumerate(path.read_text().splitlines(), start=1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        parts = [p.strip() for p in text.replace(";", ",").split(",")]
        try:
            values = [float(p) for p in parts]
        except ValueError:
            raise TrackError(f"track file {path.name!r} line {lineno}: {text!r} is not 4 numbers "
                             f"({', '.join(COLUMNS)})") from None
        if len(values) != 4 or not all(math.isfinite(v) for v in values):
            raise TrackError(f"track file {path.name!r} line {lineno}: {text!r} must be 4 finite numbers "
                             f"({', '.join(COLUMNS)})")
        if values[2] <= 0 or values[3] <= 0:
            raise TrackError(f"track file {path.name!r} line {lineno}: widths {values[2]}, {values[3]} must be > 0 m")
        rows.append(values)
    if len(rows) < MIN_WAYPOINTS:
        raise TrackError(f"track file {path.name!r} has {len(rows)} waypoints; a closed track needs at least "
                         f"{MIN_WAYPOINTS} rows of {', '.join(COLUMNS)}")
    data = np.asarray(rows, np.float64)
    if np.allclose(data[0, :2], data[-1, :2]):
        data = data[:-1]  # a loop written with its first point repeated
    name = path.stem.removesuffix(CENTERLINE_SUFFIX)
    try:
        return Track(data[:, :2], data[:, 2], data[:, 3], name=name, source=str(path),
                     map_info=_read_map_yaml(path, name))
    except TrackError as err:
        raise TrackError(f"track file {path.name!r}: {err}") from None


def _read_map_yaml(path: Path, name: str) -> dict:
    candidate = path.with_name(f"{name}_map.yaml")
    if not candidate.is_file():
        return {}
    import yaml

    try:
        info = yaml.safe_load(candidate.read_text())
    except yaml.YAMLError as err:
        raise TrackError(f"map file {candidate.name!r} is not valid YAML: {err}") from None
    if not isinstance(info, dict) or not {"resolution", "origin", "image"} <= set(info):
        raise TrackError(f"map file {candidate.name!r} must have resolution, origin and image")
    return {"yaml": str(candidate), "resolution_m": float(info["resolution"]),
            "origin": [float(v) for v in info["origin"]], "image": str(candidate.with_name(str(info["image"])))}


def shipped_track(name: str) -> Path:
    """A track shipped with safegil: ``train`` (the training track) or ``test`` (the unseen one)."""
    path = Path(str(resources.files("safegil_data") / "assets" / "tracks" / f"{name}{CENTERLINE_SUFFIX}.csv"))
    if not path.is_file():
        raise TrackError(f"no shipped track {name!r}; choose one of: train, test")
    return path


def polar_track(name: str, radius_m: float, harmonics: list[tuple[int, float, float]], width_m: float,
                scale_xy: tuple[float, float] = (1.0, 1.0), spacing_m: float = 0.4) -> Track:
    """A smooth closed track r(phi) = radius + sum a_k cos(k phi + p_k), counterclockwise, waypoints every
    ``spacing_m``. ``harmonics`` lists (k, a_k meters, p_k rad). Used to make the shipped tracks and test tracks."""
    phi = np.linspace(0.0, 2 * np.pi, 4000, endpoint=False)
    r = radius_m + sum(a * np.cos(k * phi + p) for k, a, p in harmonics)
    dense = np.stack((scale_xy[0] * r * np.cos(phi), scale_xy[1] * r * np.sin(phi)), axis=1)
    seg = np.linalg.norm(np.roll(dense, -1, axis=0) - dense, axis=1)
    s = np.concatenate(([0.0], np.cumsum(seg)))
    count = max(MIN_WAYPOINTS, int(round(s[-1] / spacing_m)))
    q = np.linspace(0.0, s[-1], count, endpoint=False)
    closed = np.concatenate((dense, dense[:1]))
    points = np.stack([np.interp(q, s, closed[:, i]) for i in range(2)], axis=1)
    widths = np.full(count, width_m / 2)
    return Track(points, widths, widths.copy(), name=name)
