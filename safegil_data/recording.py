"""Every Rerun call of the project lives here; rerun is imported lazily so the library loads without it.

Entity paths are constants so recordings from every stage line up in the viewer.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from safegil_data.scenes import Scene

APPLICATION_ID = "safegil"
SCENE_OBSTACLES = "world/obstacles"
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
