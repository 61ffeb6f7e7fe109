"""The quadruped task: the 92-D observation, the footprint margin, LiDAR against MuJoCo's rays, the full-order
adversary (batched equals a per-state loop) and the expert alone reaching the goal on the robot."""

import math

import numpy as np
import pytest
import torch

mujoco = pytest.importorskip("mujoco")

from safegil_data.mppi import MPPIAdversary, MPPIConfig  # noqa: E402
from safegil_data.quadruped.model import yaw_of  # noqa: E402
from safegil_data.quadruped.world import placed, to_task, to_world  # noqa: E402
from safegil_data.registry import make_system  # noqa: E402
from safegil_data.scenes import Obstacle, Scene, SceneBatch, default_test_scene, load_scene  # noqa: E402
from safegil_data.systems.quadruped import FALLEN_MARGIN_M, FOOTPRINT_HALF_M  # noqa: E402


@pytest.fixture(scope="module")
def quadruped():
    return make_system("quadruped")


def pose(px, py, yaw, height=0.27):
    """(1, 1, 7) an upright trunk at (px, py) heading ``yaw``: what the margin reads of a state."""
    return torch.tensor([[[px, py, height, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]]], dtype=torch.float64)


def test_observation_is_the_papers_92_values_with_names(quadruped):
    names = quadruped.observation_names
    assert len(names) == len(set(names)) == 92
    groups = {"lidar_": 54, "goal_": 2, "_foot_contact": 4, "gravity_": 3, "tracked_command_": 2}
    for key, count in groups.items():
        assert sum(key in n for n in names) == count, key
    assert sum(n.endswith("_rad") for n in names) == 12
    assert sum(n.endswith("_rad_s") for n in names) == 12 + 2  # joints, yaw rate, tracked command
    scene = load_scene(default_test_scene("quadruped"))
    start = torch.from_numpy(quadruped.evaluation_starts(scene, 3))  # (3, 44) standing robots
    obs = quadruped.observe(start, SceneBatch.from_scenes([scene] * 3), torch.tensor([[10.0, 0.0]] * 3))
    assert obs.shape == (3, 92) and torch.isfinite(obs).all()
    named = dict(zip(names, obs[1].tolist(), strict=True))
    assert [named[f"{leg}_foot_contact"] for leg in ("FR", "FL", "RR", "RL")] == [1.0] * 4  # standing on all four
    assert named["gravity_z_body"] < -0.99  # upright
    # the goal 10 m ahead, seen in the body frame: the settled stance faces +x within a few degrees
    heading = float(yaw_of(start[1]))
    assert abs(heading) < 0.1
    assert math.hypot(named["goal_x_body_m"], named["goal_y_body_m"]) == pytest.approx(10.0, abs=0.05)
    assert math.atan2(named["goal_y_body_m"], named["goal_x_body_m"]) == pytest.approx(-heading, abs=5e-3)


def test_footprint_margin_is_the_rectangles_signed_distance_and_a_fall_fails(quadruped):
    half_long, half_wide = FOOTPRINT_HALF_M
    scenes = SceneBatch.from_scenes([Scene((Obstacle(2.0, 0.0, 0.5),), name="one")])

    def margin(px, py, yaw):
        return float(quadruped.margin(pose(px, py, yaw), scenes)[0, 0])

    assert margin(0.0, 0.0, 0.0) == pytest.approx(2.0 - half_long - 0.5, abs=2e-3)  # nose toward it
    assert margin(0.0, 0.0, math.pi / 2) == pytest.approx(2.0 - half_wide - 0.5, abs=2e-3)  # side toward it
    assert margin(2.0, 1.0, 0.0) == pytest.approx(1.0 - half_wide - 0.5, abs=2e-3)
    assert margin(2.0, 0.2, 0.0) == pytest.approx(0.2 - half_wide - 0.5, abs=2e-3)  # overlapping
    assert margin(2.0, 0.05, 0.0) == pytest.approx(0.05 - half_wide - 0.5, abs=2e-3)  # its center inside
    assert float(quadruped.margin(pose(0.0, 0.0, 0.0, height=0.1), scenes)[0, 0]) == FALLEN_MARGIN_M  # on the floor
    tilted = pose(0.0, 0.0, 0.0)
    tilted[..., 3:7] = torch.tensor([math.cos(0.6), math.sin(0.6), 0.0, 0.0])  # rolled 69 degrees
    assert float(quadruped.margin(tilted, scenes)[0, 0]) == FALLEN_MARGIN_M


def test_lidar_equals_mujocos_rays_in_the_scene(quadruped):
    from safegil_data.mujoco_scene import scene_mjcf

    scene = load_scene(default_test_scene("quadruped"))
    model = mujoco.MjModel.from_xml_string(scene_mjcf(scene, quadruped))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    robot = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "robot")
    x = torch.from_numpy(np.stack([placed(quadruped.stance(), 1.5, 0.4, 0.3), placed(quadruped.stance(), 6.0, -2.5,
                                                                                       1.2)]))
    ours = quadruped.observe(x, SceneBatch.from_scenes([scene] * 2), torch.tensor([[10.0, 0.0]] * 2))[:, :54]
    angles = quadruped.ray_angles(x).double().numpy()  # (2, 54)
    for b in range(2):
        directions = np.stack((np.cos(angles[b]), np.sin(angles[b]), np.zeros(54)), axis=1)
        dist, geomid = np.empty(54), np.empty(54, np.int32)
        origin = np.array([x[b, 0].item(), x[b, 1].item(), 0.3])
        mujoco.mj_multiRay(model, data, origin, directions.ravel(), None, 1, robot, geomid, dist, None, 54,
                           quadruped.ray_max_range_m)
        theirs = np.where(dist < 0, quadruped.ray_max_range_m, np.minimum(dist, quadruped.ray_max_range_m))
        assert (theirs < quadruped.ray_max_range_m).any()  # some rays do hit cylinders
        np.testing.assert_allclose(ours[b].numpy(), theirs, atol=1e-4)


def test_world_state_round_trips_and_a_copy_continues_exactly(quadruped):
    x = torch.from_numpy(quadruped.sample_state(np.random.default_rng(1), quadruped.sample_scene(
        np.random.default_rng(1))))[None]
    assert torch.equal(to_task(to_world(x)), x)
    u = torch.tensor([[1.0, 0.5]])
    a, b = quadruped.step(x, u), quadruped.step(x.clone(), u)
    assert a.dtype == torch.float64 and torch.equal(a, b)
    memoryless = x.clone()
    memoryless[:, -6:] = 0.0  # the trot's memory is part of the state: without it the robot moves differently
    assert not torch.equal(quadruped.step(memoryless, u)[:, :2], a[:, :2])


def test_full_order_adversary_batched_equals_a_per_state_loop(quadruped):
    rng = np.random.default_rng(0)
    scenes_list = [quadruped.sample_scene(rng) for _ in range(3)]
    x = torch.from_numpy(np.stack([quadruped.sample_state(rng, s) for s in scenes_list]))  # (3, 44)
    scenes = SceneBatch.from_scenes(scenes_list)
    adversary = MPPIAdversary(quadruped, MPPIConfig(num_samples=8, horizon=4, top_k=3))
    d_bar = 0.7 * quadruped.u_half_range

    def generators(idx):
        return [torch.Generator().manual_seed(100 + i) for i in idx]

    batched = adversary.solve(x, scenes, d_bar, generator=generators(range(3)))
    for i in range(3):
        alone = adversary.solve(x[i:i + 1], scenes.index(slice(i, i + 1)), d_bar, generator=generators([i]))
        assert torch.equal(alone.disturbance, batched.disturbance[i:i + 1])
        assert torch.equal(alone.best_value, batched.best_value[i:i + 1])
    d_bar_f32 = torch.tensor(0.7).item()
    assert set(batched.disturbance.abs().unique().tolist()) <= {0.0, d_bar_f32}


def test_reduced_order_adversary_is_the_footprint_along_the_unicycles_poses(quadruped):
    reduced = quadruped.adversary_dynamics()["unicycle"]()
    unicycle = quadruped.expert_model
    rng = np.random.default_rng(2)
    scene = quadruped.sample_scene(rng)
    scenes = SceneBatch.from_scenes([scene] * 2)
    x = torch.from_numpy(np.stack([quadruped.sample_state(rng, scene) for _ in range(2)]))
    x0 = reduced.adversary_state(x)  # (2, 5)
    controls = unicycle.u_low + (unicycle.u_high - unicycle.u_low) * torch.rand(2, 6, 12, 2, generator=torch.Generator()
                                                                               .manual_seed(0))
    fast = reduced.min_margin_along(x0, controls, scenes)  # (2, 6)
    for b in range(2):
        for n in range(6):
            state, worst = x0[b:b + 1], float("inf")
            for k in range(13):
                at = pose(*state[0, :3].double().tolist())
                worst = min(worst, float(quadruped.margin(at, scenes.index(slice(b, b + 1)))[0, 0]))
                if k < 12:
                    state = unicycle.step(state, controls[b:b + 1, n, k])
            assert fast[b, n].item() == pytest.approx(worst, abs=1e-3)


def test_the_expert_alone_walks_to_the_goal_on_the_robot(quadruped):
    from safegil_data.evaluation import ExpertController, rollout

    scene = load_scene(default_test_scene("quadruped"))
    starts = quadruped.evaluation_starts(scene, 3)
    result = rollout(quadruped, ExpertController(quadruped, 3, seed=0), starts, scene, max_steps=200)
    assert result.outcome == ["success"] * 3
    assert (result.min_margin > 0).all()
