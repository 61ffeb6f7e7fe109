import math

import numpy as np
import pytest
import torch

from safegil_data.errors import SafegilError
from safegil_data.hj import HJConfig, scene_bounds, solve_dubins_brt
from safegil_data.mppi import MPPIAdversary, MPPIConfig
from safegil_data.registry import make_system
from safegil_data.scenes import Obstacle, Scene, SceneBatch

# Measured on the four-cylinder scene at 41^3, low accuracy: about 90% sign agreement over 400 states
# (the paper's 101^3 figure, MSE 0.19, is about 81%). The guard leaves a wide margin for seeds and platforms.
MIN_AGREEMENT = 0.80
GRAD_THRESHOLD = 0.01  # m/rad


@pytest.fixture(scope="module")
def small_solution():
    scene = Scene((Obstacle(3.0, 3.0, 1.0), Obstacle(7.0, 6.5, 1.2), Obstacle(3.5, 7.5, 0.8),
                   Obstacle(7.5, 2.5, 0.7)), bounds=((0.0, 10.0), (0.0, 10.0)))
    solution = solve_dubins_brt(scene, speed=1.0, omega_max=1.0, d_bar=0.5,
                                config=HJConfig(grid_shape=(41, 41, 41), accuracy="low"))
    return scene, solution


def test_value_is_the_margin_far_from_obstacles_and_below_it_near(small_solution):
    scene, solution = small_solution
    grid = np.asarray(solution.grid.states)
    margin = np.min([np.hypot(grid[..., 0] - o.x, grid[..., 1] - o.y) - o.radius for o in scene.obstacles], axis=0)
    # The tube value never exceeds l(x) (the minimum over time includes now), up to the scheme's error.
    assert (solution.values <= margin + 0.05).all()
    assert (solution.values < margin - 0.1).any()  # heading into an obstacle lowers the value


def test_mppi_disturbance_agrees_with_hj_on_a_small_grid(small_solution):
    scene, solution = small_solution
    rng = np.random.default_rng(0)
    states = rng.uniform([0, 0, -math.pi], [10, 10, math.pi], size=(3000, 3)).astype(np.float32)
    car = make_system("dubins")
    scenes = SceneBatch.from_scenes([scene])
    free = car.margin(torch.from_numpy(states)[None], scenes)[0].numpy() > 0
    d_hj, grad = solution.disturbance_at(states, GRAD_THRESHOLD)
    keep = free & (np.abs(grad) > GRAD_THRESHOLD)
    states, d_hj = states[keep][:400], d_hj[keep][:400]
    adversary = MPPIAdversary(car, MPPIConfig(num_samples=500, horizon=20, top_k=10))
    d_mppi = adversary.solve(torch.from_numpy(states), scenes, 0.5,
                             generator=torch.Generator().manual_seed(0)).disturbance[:, 0].numpy()
    agreement = np.mean(np.sign(d_mppi) == np.sign(d_hj))
    print(f"agreement {agreement:.3f}")
    assert len(states) == 400 and agreement >= MIN_AGREEMENT, agreement


def test_hj_sign_rule_on_a_head_on_state(small_solution):
    _, solution = small_solution
    # North of the cylinder at (3, 3), heading east: it lies on the right, so the adversary turns right.
    d, grad = solution.disturbance_at(np.array([[1.0, 3.6, 0.0]], np.float32))
    assert grad[0] > 0 and d[0] == -0.5


def test_bad_hj_settings():
    with pytest.raises(SafegilError, match="accuracy='ultra'"):
        HJConfig(accuracy="ultra")
    with pytest.raises(SafegilError, match="grid_shape"):
        HJConfig(grid_shape=(3, 3, 3))
    with pytest.raises(SafegilError, match="neither bounds nor obstacles"):
        scene_bounds(Scene(()))
