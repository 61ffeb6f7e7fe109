"""Track files (the F1TENTH format), track fields (margin, progress) and the LiDAR against exact ray casting."""

from pathlib import Path

import numpy as np
import pytest
import torch

from safegil_data.errors import SafegilError
from safegil_data.track_field import build_field, cast_rays_on_segments
from safegil_data.tracks import Track, load_track, polar_track, shipped_track

SPIELBERG = Path(__file__).resolve().parents[2] / "shared" / "data" / "f1tenth_racetracks" / "Spielberg"


@pytest.fixture(scope="module")
def ring() -> Track:
    """A circular track: centerline radius 6 m, 2 m wide (1 m each side), counterclockwise."""
    return polar_track("ring", 6.0, [], 2.0, spacing_m=0.2)


def test_shipped_tracks_load_and_differ():
    train, test = load_track(shipped_track("train")), load_track(shipped_track("test"))
    assert 60 < train.length_m < 90 and 50 < test.length_m < 80
    assert abs(train.length_m - test.length_m) > 5  # a different, unseen track
    with pytest.raises(SafegilError, match="no shipped track 'oval'; choose one of: train, test"):
        shipped_track("oval")


def test_save_then_load_round_trips(tmp_path, ring):
    path = ring.save(tmp_path / "ring_centerline.csv")
    back = load_track(path)
    assert back.name == "ring" and len(back.centerline) == len(ring.centerline)
    np.testing.assert_allclose(back.centerline, ring.centerline, atol=1e-6)
    np.testing.assert_allclose(back.width_left, ring.width_left)


@pytest.mark.parametrize("text, message", [
    ("# x_m, y_m, w_tr_right_m, w_tr_left_m\n0, 0, 1\n", "line 2: '0, 0, 1' must be 4 finite numbers"),
    ("0, 0, 1, abc\n", "line 1: '0, 0, 1, abc' is not 4 numbers"),
    ("0, 0, -1, 1\n", "line 1: widths -1.0, 1.0 must be > 0 m"),
    ("0, 0, 1, 1\n1, 0, 1, 1\n", "has 2 waypoints; a closed track needs at least 8"),
])
def test_malformed_track_files_give_one_line_errors(tmp_path, text, message):
    path = tmp_path / "bad_centerline.csv"
    path.write_text(text)
    with pytest.raises(SafegilError, match=message.replace("(", r"\(").replace(")", r"\)")) as err:
        load_track(path)
    assert "\n" not in str(err.value)


def test_missing_track_file(tmp_path):
    with pytest.raises(SafegilError, match="does not exist"):
        load_track(tmp_path / "nope.csv")


def test_margin_at_known_points_of_a_ring(ring):
    field = build_field(ring)
    # On the centerline the edge is 1 m away; 0.4 m left of it (toward the infield) 0.6 m; on an edge 0;
    # 0.5 m outside the outer edge -0.5; the ring's center is 5 m inside the inner edge.
    points = torch.tensor([[6.0, 0.0], [0.0, 6.0], [5.6, 0.0], [7.0, 0.0], [0.0, -5.0], [7.5, 0.0], [0.0, 0.0]])
    expected = torch.tensor([1.0, 1.0, 0.6, 0.0, 0.0, -0.5, -5.0])
    # the 0.2 m chords of the waypoint polygon sit up to 1 mm inside the circle; the grid is 5 cm
    torch.testing.assert_close(field.margin(points), expected, atol=0.01, rtol=0)


def test_margin_uses_the_width_on_each_side():
    base = polar_track("asym", 6.0, [], 2.0, spacing_m=0.2)
    track = Track(base.centerline, np.full(len(base.centerline), 0.5), np.full(len(base.centerline), 1.5))
    field = build_field(track)
    # counterclockwise: left of the driving direction is the infield (smaller radius)
    points = torch.tensor([[6.0, 0.0], [5.0, 0.0], [6.4, 0.0], [4.4, 0.0]])
    torch.testing.assert_close(field.margin(points), torch.tensor([0.5, 0.5, 0.1, -0.1]), atol=0.01, rtol=0)


def test_progress_counts_arc_length_and_laps(ring):
    field = build_field(ring)
    angles = torch.linspace(0, 2 * np.pi, 401)
    path = torch.stack((6.5 * torch.cos(angles), 6.5 * torch.sin(angles)), dim=1)  # 0.5 m off the centerline
    gained = field.progress(path[:-1], path[1:]).sum()
    assert abs(gained.item() - ring.length_m) < 0.05  # arc length along the centerline, not the path's 40.8 m
    backwards = field.progress(path[1:].flip(0), path[:-1].flip(0)).sum()
    assert abs(backwards.item() + ring.length_m) < 0.05


def test_sphere_traced_lidar_matches_exact_ray_casting(ring, gen):
    field = build_field(ring)
    radius = 6.0 + (torch.rand(40, generator=gen) - 0.5) * 1.2  # within 0.6 m of the centerline
    phi = torch.rand(40, generator=gen) * 2 * np.pi
    origins = torch.stack((radius * torch.cos(phi), radius * torch.sin(phi)), dim=1)
    angles = torch.rand(40, 1, generator=gen) * 2 * np.pi + torch.linspace(-2.36, 2.36, 108)
    exact = cast_rays_on_segments(origins.double(), angles.double(), torch.from_numpy(ring.edge_segments()), 10.0)
    traced = field.trace(origins, angles, 10.0)
    error = (traced - exact.float()).abs()
    # measured: median 5 mm, 95th percentile 2.4 cm (the trace stops 1 cm short; the grid is 5 cm); a beam
    # that grazes an edge within 1 cm can stop there, which the 99th percentile allows for
    assert error.median() < 0.01 and error.quantile(0.95) < 0.04 and error.quantile(0.99) < 0.5


def test_mujoco_lidar_matches_exact_ray_casting_on_a_simple_track(ring, gen):
    from safegil_data.mujoco_track import MujocoTrack
    from safegil_data.systems.racecar import lidar_angles

    world = MujocoTrack(ring)
    phi = torch.rand(10, generator=gen).double() * 2 * np.pi
    radius = 6.0 + (torch.rand(10, generator=gen).double() - 0.5)
    poses = torch.stack((radius * torch.cos(phi), radius * torch.sin(phi), phi + np.pi / 2), dim=1)
    ranges, contact = world.scan(poses.numpy())
    angles = poses[:, 2:3] + lidar_angles(full=True).double()
    exact = cast_rays_on_segments(poses[:, :2], angles, torch.from_numpy(ring.edge_segments()), 10.0)
    assert ranges.shape == (10, 1080) and not contact.any()
    np.testing.assert_allclose(ranges, exact.numpy(), atol=1e-3)  # measured max 6e-5 m


def test_mujoco_contact_agrees_with_the_margin(ring):
    from safegil_data.mujoco_track import CAR_MARKER_RADIUS_M, MujocoTrack

    world = MujocoTrack(ring)
    field = build_field(ring)
    radii = np.array([4.7, 4.995, 5.05, 6.0, 6.95, 7.005, 7.3])  # walls: 0.5 m thick, from r = 4.5 to 5 and 7 to 7.5
    poses = np.stack((radii, np.zeros_like(radii), np.full_like(radii, np.pi / 2)), axis=1)
    _, contact = world.scan(poses)
    margin = field.margin(torch.from_numpy(poses[:, :2]).float()).numpy()
    np.testing.assert_array_equal(contact, margin <= CAR_MARKER_RADIUS_M + 0.005)
    assert contact.tolist() == [True, True, False, False, False, True, True]


@pytest.mark.skipif(not SPIELBERG.is_dir(), reason="the F1TENTH Spielberg track is not in ../shared here")
def test_reads_the_real_f1tenth_format_with_its_map_yaml():
    track = load_track(SPIELBERG / "Spielberg_centerline.csv")
    assert track.name == "Spielberg" and len(track.centerline) == 864
    assert abs(track.length_m - 343.3) < 0.5
    assert track.map_info["resolution_m"] == pytest.approx(0.05796)
    assert track.map_info["image"].endswith("Spielberg_map.png")


def test_a_centerline_crossing_itself_exactly_at_a_waypoint_is_rejected():
    import numpy as np

    from safegil_data.tracks import Track, TrackError

    corners = np.array([(0, 0), (5, 5), (10, 0), (5, -5), (0, 0), (-5, 5), (-10, 0), (-5, -5)], float)  # an 8
    points = np.concatenate([np.linspace(corners[k], corners[(k + 1) % 8], 10, endpoint=False) for k in range(8)])
    with pytest.raises(TrackError, match="crosses itself"):
        Track(points, np.ones(len(points)), np.ones(len(points)), name="eight")
