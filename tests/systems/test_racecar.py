"""The racecar: pure pursuit laps, lap counting, starts, observation, and the adversary on a track."""

from pathlib import Path

import pytest
import torch

from safegil_data.registry import make_system
from safegil_data.scenes import SceneBatch
from safegil_data.tracks import shipped_track

SPIELBERG = Path(__file__).resolve().parents[3] / "shared" / "data" / "f1tenth_racetracks" / "Spielberg"


def drive_a_lap(track, starts: int = 8):
    car = make_system("racecar", track=track, laps=1)
    scene = car.track_scene()
    scenes = SceneBatch.from_scenes([scene]).expand(starts)
    goals = car.task_batch([scene]).goals.expand(starts, -1)
    expert = car.make_expert(car.preset.expert)
    x = torch.from_numpy(car.evaluation_starts(scene, starts))
    plan = expert.initial_plan(starts)
    worst = car.margin(x[:, None], scenes)[:, 0]
    for _ in range(car.evaluation_max_steps()):
        u, plan = expert.act(x, scenes, None, plan)
        x = car.step(x, u)
        worst = torch.minimum(worst, car.margin(x[:, None], scenes)[:, 0])
        if bool(car.success(x, goals).all()):
            break
    return car, x, worst


@pytest.mark.parametrize("name", ["train", "test"])
def test_pure_pursuit_laps_the_shipped_tracks_without_leaving_them(name):
    car, x, worst = drive_a_lap(shipped_track(name))
    assert (x[:, 5] >= car.track.length_m).all()  # a full lap of progress from every start
    assert worst.min() > 0.5  # measured 1.03 m (train), 0.94 m (test) of the 1.1 m half-width


@pytest.mark.skipif(not SPIELBERG.is_dir(), reason="the F1TENTH Spielberg track is not in ../shared here")
def test_pure_pursuit_laps_the_real_spielberg_track():
    car, x, worst = drive_a_lap(SPIELBERG / "Spielberg_centerline.csv", starts=4)
    assert (x[:, 5] >= car.track.length_m).all() and worst.min() > 0.3  # measured 0.72 m


def test_observation_is_the_lidar_only():
    car = make_system("racecar")
    x = torch.from_numpy(car.evaluation_starts(car.track_scene(), 3))
    obs = car.observe(x, SceneBatch.from_scenes([car.track_scene()]).expand(3), None)
    assert obs.shape == (3, 108) == (3, car.n_obs) and car.observation_names[0] == "lidar_000_m"
    assert (obs > 0).all() and (obs <= 10.0).all()
    # beams to the sides see the walls about 1.1 m away, the one straight ahead sees much farther
    assert (obs[:, [0, 107]] < 3).all() and (obs[:, 54] > 2.0).all()


def test_training_starts_are_on_the_track_and_seeded():
    import numpy as np

    car = make_system("racecar")
    scene = car.track_scene()
    a = np.stack([car.sample_start(np.random.default_rng(s), scene) for s in range(20)])
    b = np.stack([car.sample_start(np.random.default_rng(s), scene) for s in range(20)])
    np.testing.assert_array_equal(a, b)
    margin = car.margin(torch.from_numpy(a)[:, None], SceneBatch.from_scenes([scene]).expand(20))[:, 0]
    assert (margin > 1.1 * 0.9).all()  # within 5 % of the half-width from the centerline


def test_adversary_pushes_toward_the_nearest_edge():
    from safegil_data.mppi import MPPIAdversary, MPPIConfig

    car = make_system("racecar")
    scene = car.track_scene()
    start = torch.from_numpy(car.evaluation_starts(scene, 1))
    left = start.clone()
    left[:, :2] += 0.6 * torch.stack((-torch.sin(start[:, 2]), torch.cos(start[:, 2])), dim=1)  # near the left edge
    adversary = MPPIAdversary(car, MPPIConfig(num_samples=200, horizon=50, top_k=10))
    result = adversary.solve(left, SceneBatch.from_scenes([scene]), 0.08, generator=torch.Generator().manual_seed(0))
    assert result.first_action[0, 0] < 0  # the safest steering is away from the left edge (to the right) ...
    assert result.disturbance[0, 0] > 0  # ... so the adversary steers left, into it
