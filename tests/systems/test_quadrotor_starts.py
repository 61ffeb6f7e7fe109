"""Quadrotor scenes and starts: a scene that walls off every start is drawn again; a narrow gap is still found."""

import numpy as np
import pytest

from safegil_data.errors import SafegilError
from safegil_data.registry import make_system
from safegil_data.scenes import Obstacle, Scene
from safegil_data.systems.quadrotor import START_CLEARANCE_M, START_GRID


def _first_draw(rng: np.random.Generator) -> Scene:  # the distribution's draw, as sample_scene makes it
    count = int(rng.integers(1, 11))
    centers, radii = rng.uniform(0.5, 4.5, size=(count, 2)), rng.uniform(0.1, 0.8, size=count)
    return Scene(tuple(Obstacle(float(x), float(y), float(r)) for (x, y), r in zip(centers, radii, strict=True)),
                 bounds=((-0.5, 5.5), (0.0, 5.0)), goal=(4.0, 2.5), name="quadrotor_random")


def test_a_scene_without_a_clear_start_is_drawn_again_and_others_are_kept():
    quadrotor = make_system("quadrotor")
    walled = _first_draw(np.random.default_rng(843))  # cylinders across every start of the line px = 0
    assert quadrotor._start_clearance(walled, START_GRID).max() <= START_CLEARANCE_M
    with pytest.raises(SafegilError, match="has no start on the line px = 0"):
        quadrotor.sample_start(np.random.default_rng(0), walled)
    redrawn = quadrotor.sample_scene(np.random.default_rng(843))
    assert redrawn.obstacles != walled.obstacles
    start = quadrotor.sample_start(np.random.default_rng(0), redrawn)
    assert quadrotor._start_clearance(redrawn, start[1:2])[0] > START_CLEARANCE_M
    for seed in range(20):  # a scene with a clear start is the first draw, as before the check
        assert quadrotor.sample_scene(np.random.default_rng(seed)).obstacles == \
            _first_draw(np.random.default_rng(seed)).obstacles


def test_a_gap_that_random_heights_miss_is_found_on_the_grid():
    quadrotor = make_system("quadrotor")
    # four cylinders at x = 0.5 that leave only heights within 0.1 mm of 2.5 m clear enough
    scene = Scene((Obstacle(0.5, 1.0, 0.2), Obstacle(0.5, 2.0, 0.1999), Obstacle(0.5, 3.0, 0.1999),
                   Obstacle(0.5, 4.0, 0.2)), bounds=((-0.5, 5.5), (0.0, 5.0)), goal=(4.0, 2.5))
    start = quadrotor.sample_start(np.random.default_rng(0), scene)
    assert start[1] == np.float32(START_GRID[2000])  # 2.5 m: the grid's height, not a random draw near it
    assert quadrotor._start_clearance(scene, start[1:2])[0] > START_CLEARANCE_M
