"""Every Rerun call of the project lives here; rerun is imported lazily so the library loads without it.

Entity paths are constants so recordings from every stage line up in the viewer.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from safegil_data.scenes import Scene

APPLICATION_ID = "safegil"
VERIFY_HJ = "verify/hj/disturbance"
VERIFY_MPPI = "verify/mppi/disturbance"
VERIFY_ZERO_GRADIENT = "verify/hj/zero_gradient"
VERIFY_HJ_OBSTACLES = "verify/hj/obstacles"
VERIFY_MPPI_OBSTACLES = "verify/mppi/obstacles"

# Colors of the two disturbance directions (d > 0 turns left, d < 0 turns right) and of obstacles.
POSITIVE_RGB = (214, 39, 40)
NEGATIVE_RGB = (31, 119, 180)
ZERO_RGB = (20, 20, 20)
OBSTACLE_RGB = (150, 150, 150)


def _rerun():
    try:
        import rerun as rr
        import rerun.blueprint as rrb
    except ImportError as err:  # pragma: no cover - rerun-sdk is a hard dependency
        raise RuntimeError("rerun-sdk is not installed; run `make setup`") from err
    return rr, rrb


def disturbance_colors(d: np.ndarray) -> np.ndarray:
    """(P,) disturbances -> (P, 3) uint8 colors by sign."""
    colors = np.empty((len(d), 3), np.uint8)
    colors[:] = ZERO_RGB
    colors[d > 0] = POSITIVE_RGB
    colors[d < 0] = NEGATIVE_RGB
    return colors


def _log_obstacles(rec, rr, path: str, scene: Scene) -> None:
    obstacles = scene.obstacle_array().numpy()
    rec.log(path, rr.Ellipses2D(centers=obstacles[:, :2], half_sizes=np.repeat(obstacles[:, 2:3], 2, axis=1),
                                colors=[OBSTACLE_RGB]), static=True)


def record_verification(path: Path, scene: Scene, positions: np.ndarray, d_hj: np.ndarray, d_mppi: np.ndarray,
                        zero_gradient: np.ndarray, radius_m: float) -> Path:
    """The two disturbance fields on one theta slice, side by side, as an .rrd file.

    positions (P, 2) meters; d_hj, d_mppi (P,) rad/s; zero_gradient (P,) bool marks |dV/dtheta| below threshold.
    """
    rr, rrb = _rerun()
    blueprint = rrb.Blueprint(rrb.Horizontal(
        rrb.Spatial2DView(name="HJ reachability d*", origin="verify/hj"),
        rrb.Spatial2DView(name="MPPI d*", origin="verify/mppi")))
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=f"verify-{scene.name}")
    rec.save(str(path), default_blueprint=blueprint)
    for target in (VERIFY_HJ_OBSTACLES, VERIFY_MPPI_OBSTACLES):
        _log_obstacles(rec, rr, target, scene)
    keep = ~zero_gradient
    rec.log(VERIFY_HJ, rr.Points2D(positions[keep], colors=disturbance_colors(d_hj[keep]), radii=radius_m),
            static=True)
    rec.log(VERIFY_ZERO_GRADIENT, rr.Points2D(positions[zero_gradient], colors=[ZERO_RGB], radii=radius_m / 2),
            static=True)
    rec.log(VERIFY_MPPI, rr.Points2D(positions, colors=disturbance_colors(d_mppi), radii=radius_m), static=True)
    rec.flush()
    rec.disconnect()
    return path


# Collection recordings: one subtree per episode, the same layout in every dataset, so a guided and a vanilla
# recording opened together (`safegil view DIR_A DIR_B`) show the same views side by side in the viewer.
EPISODES = "episodes"
FRAME_TIMELINE = "frame_index"
TIME_TIMELINE = "time_s"
TRAJECTORY_RGB = (255, 140, 0)
ROBOT_RGB = (30, 30, 30)
DISTURBANCE_RGB = POSITIVE_RGB
RECORDED_PERIOD_S = 0.1  # recordings of faster systems keep one frame per this period
MAX_RECORDED_BEAMS = 32


def episode_path(index: int) -> str:
    return f"{EPISODES}/ep_{index:06d}"


class CollectionRecorder:
    """Streams every episode of a collection to an .rrd file: scene, trajectory, rays, disturbance, margin."""

    def __init__(self, path: Path, recording_id: str, control_names: tuple[str, ...], first_episode: int = 0,
                 compare_episodes: int = 4, model_view: bool = False) -> None:
        """``model_view``: the episodes come with a 3D robot (``TaskSystem.recording_extras``), shown beside."""
        rr, rrb = _rerun()
        self._rr = rr
        self.control_names = control_names
        shown = [episode_path(first_episode + i) for i in range(compare_episodes)]
        views = [rrb.Vertical(
            rrb.Spatial2DView(name=f"{p.split('/')[-1]} world", origin=f"{p}/world"),
            *([rrb.Spatial3DView(name=f"{p.split('/')[-1]} robot", origin=f"{p}/robot3d")] if model_view else []),
            rrb.TimeSeriesView(name="safety margin l(x) (m)", origin=f"{p}/plots/safety_margin"),
            rrb.TimeSeriesView(name="disturbance", origin=f"{p}/plots/disturbance"),
        ) for p in shown]
        blueprint = rrb.Blueprint(rrb.Horizontal(*views), collapse_panels=False)
        self.rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
        self.rec.save(str(path), default_blueprint=blueprint)

    def add_episode(self, index: int, scene: Scene, dt: float, state: np.ndarray, safety_margin: np.ndarray,
                    disturbance: np.ndarray, action: np.ndarray, ray_angles: np.ndarray, ray_ranges: np.ndarray,
                    disturbance_vectors: np.ndarray, termination: str, outlines: list[np.ndarray] = (),
                    extras: dict | None = None) -> None:
        """state (T, nx) with positions first; ray_angles, ray_ranges (T, R); disturbance_vectors (T, 2);
        outlines: closed polylines drawn with the scene (a track's edges); extras: the system's
        ``recording_extras`` of ``state`` (body outline, more plots, a 3D robot)."""
        rr, rec = self._rr, self.rec
        root = episode_path(index)
        # Fast systems (the racecar, 100 Hz, 108 beams) are kept at 10 Hz with at most ~32 beams drawn, so a
        # recording of long rollouts stays small; the dataset itself has every frame.
        total = len(state)
        stride = max(1, int(RECORDED_PERIOD_S / dt + 1e-9))
        frames = np.arange(0, total, stride)
        beams = np.arange(0, ray_angles.shape[1], max(1, ray_angles.shape[1] // MAX_RECORDED_BEAMS))
        state, safety_margin, disturbance, action = state[frames], safety_margin[frames], disturbance[frames], \
            action[frames]
        ray_angles, ray_ranges = ray_angles[frames][:, beams], ray_ranges[frames][:, beams]
        disturbance_vectors = disturbance_vectors[frames]
        length = len(frames)
        if extras:
            self._log_extras(root, scene, extras, frames, dt)
        times = [rr.TimeColumn(FRAME_TIMELINE, sequence=frames), rr.TimeColumn(TIME_TIMELINE, duration=frames * dt)]
        positions = state[:, :2]
        _log_obstacles(rec, rr, f"{root}/world/obstacles", scene)
        if len(outlines):
            rec.log(f"{root}/world/track", rr.LineStrips2D(list(outlines), colors=[OBSTACLE_RGB], radii=0.03),
                    static=True)
        rec.log(f"{root}/world/trajectory", rr.LineStrips2D([positions], colors=[TRAJECTORY_RGB], radii=0.02),
                static=True)
        rec.log(f"{root}/summary", rr.TextDocument(f"episode {index}: {termination}, {total} frames"), static=True)
        rec.send_columns(f"{root}/world/robot", indexes=times,
                         columns=rr.Points2D.columns(positions=positions, radii=[0.08] * length,
                                                     colors=[ROBOT_RGB] * length))
        rec.send_columns(f"{root}/world/disturbance", indexes=times,
                         columns=rr.Arrows2D.columns(origins=positions, vectors=disturbance_vectors,
                                                     colors=[DISTURBANCE_RGB] * length))
        rays = ray_ranges.shape[1]
        ends = positions[:, None, :] + ray_ranges[..., None] * np.stack((np.cos(ray_angles), np.sin(ray_angles)), -1)
        strips = np.stack((np.repeat(positions[:, None, :], rays, axis=1), ends), axis=2)  # (T, R, 2, 2)
        rec.send_columns(f"{root}/world/rays", indexes=times,
                         columns=rr.LineStrips2D.columns(strips=strips.reshape(-1, 2, 2)).partition([rays] * length))
        rec.send_columns(f"{root}/plots/safety_margin", indexes=times,
                         columns=rr.Scalars.columns(scalars=safety_margin.astype(np.float64)))
        for i, name in enumerate(self.control_names):
            rec.send_columns(f"{root}/plots/disturbance/{name}", indexes=times,
                             columns=rr.Scalars.columns(scalars=disturbance[:, i].astype(np.float64)))
            rec.send_columns(f"{root}/plots/action/{name}", indexes=times,
                             columns=rr.Scalars.columns(scalars=action[:, i].astype(np.float64)))

    def add_system_episode(self, system, episode) -> None:
        """A collected episode (``collection.Episode``) of ``system``, its rays and disturbance arrows as the
        system draws them."""
        import torch

        x = torch.from_numpy(episode.state)
        rays = system.ray_angles(x).numpy()  # (T, R)
        ranges = episode.observation[:, : rays.shape[1]]  # the range readings lead the observation
        arrows = system.disturbance_vector(x, torch.from_numpy(episode.disturbance)).numpy()
        self.add_episode(episode.index, episode.scene, system.dt, episode.state, episode.safety_margin,
                         episode.disturbance, episode.action, rays, ranges, arrows, episode.termination,
                         outlines=system.outlines(), extras=system.recording_extras(episode.state))

    def _log_extras(self, root: str, scene: Scene, extras: dict, frames: np.ndarray, dt: float) -> None:
        rr, rec = self._rr, self.rec
        times = [rr.TimeColumn(FRAME_TIMELINE, sequence=frames), rr.TimeColumn(TIME_TIMELINE, duration=frames * dt)]
        length = len(frames)
        if "outline" in extras:
            outline = extras["outline"][frames]  # (T, P, 2)
            rec.send_columns(f"{root}/world/body", indexes=times,
                             columns=rr.LineStrips2D.columns(strips=outline, colors=[ROBOT_RGB] * length,
                                                             radii=[0.015] * length))
        for name, values in extras.get("series", {}).items():
            rec.send_columns(f"{root}/plots/{name}", indexes=times,
                             columns=rr.Scalars.columns(scalars=np.asarray(values, np.float64)[frames]))
        view = extras.get("model_view")
        if view is None:
            return
        obstacles = scene.obstacle_array().numpy()
        if len(obstacles):
            rec.log(f"{root}/robot3d/obstacles", rr.Cylinders3D(
                lengths=[1.0] * len(obstacles), radii=obstacles[:, 2],
                centers=np.concatenate((obstacles[:, :2], np.full((len(obstacles), 1), 0.5)), axis=1),
                colors=[OBSTACLE_RGB]), static=True)
        rec.send_columns(f"{root}/robot3d/trunk", indexes=times, columns=rr.Boxes3D.columns(
            centers=view["trunk_center"][frames], quaternions=view["trunk_quat_xyzw"][frames],
            half_sizes=np.repeat(view["trunk_half_size"][None], length, axis=0), colors=[ROBOT_RGB] * length))
        legs = view["legs"][frames]  # (T, C, 2, 3)
        rec.send_columns(f"{root}/robot3d/legs", indexes=times, columns=rr.LineStrips3D.columns(
            strips=legs.reshape(-1, 2, 3), radii=[0.012] * legs.shape[0] * legs.shape[1]).partition(
            [legs.shape[1]] * length))
        feet = view["feet"][frames]  # (T, F, 3)
        touching = extras.get("contacts", np.zeros(feet.shape[:2], bool))[frames]  # (T, F)
        colors = np.where(touching[..., None], np.array(POSITIVE_RGB, np.uint8), np.array(ZERO_RGB, np.uint8))
        rec.send_columns(f"{root}/robot3d/feet", indexes=times, columns=rr.Points3D.columns(
            positions=feet.reshape(-1, 3), colors=colors.reshape(-1, 3), radii=[0.025] * (feet.size // 3)).partition(
            [feet.shape[1]] * length))

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
