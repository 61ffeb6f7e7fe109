import numpy as np
import torch

from safegil_data.evaluation import ExpertController, PredictiveSafetyFilter, rollout
from safegil_data.mujoco_scene import ROBOT_RADIUS_M, MujocoScene
from safegil_data.registry import make_system
from safegil_data.scenes import Obstacle, Scene, SceneBatch, load_scene


def straight(x, obs, scenes, task):
    """Level attitude: the quadrotor keeps flying straight at its start speed."""
    return torch.zeros(x.shape[0], 2)


WALL_AHEAD = Scene((Obstacle(1.5, 2.5, 0.5),), bounds=((-0.5, 5.5), (0.0, 5.0)), goal=(4.0, 2.5),
                   extra={"start_y_range": [2.3, 2.7]})
EASY = Scene((Obstacle(2.5, 4.5, 0.3),), bounds=((-0.5, 5.5), (0.0, 5.0)), goal=(4.0, 2.5),
             extra={"start_y_range": [1.0, 3.0]})


def test_a_policy_flying_into_an_obstacle_collides():
    system = make_system("quadrotor")
    result = rollout(system, straight, system.evaluation_starts(WALL_AHEAD, 3), WALL_AHEAD, max_steps=100)
    assert result.outcome == ["collision"] * 3
    assert (result.min_margin <= 0).all() and (result.steps < 40).all()


def test_the_expert_succeeds_on_an_easy_scene():
    system = make_system("quadrotor")
    starts = system.evaluation_starts(EASY, 5)
    result = rollout(system, ExpertController(system, 5, seed=0), starts, EASY, max_steps=200)
    assert result.outcome == ["success"] * 5
    assert (result.distance > 3.9).all()


def test_the_safety_filter_prevents_the_collision_of_a_plain_policy():
    system = make_system("quadrotor")
    starts = system.evaluation_starts(WALL_AHEAD, 3)
    filtered = PredictiveSafetyFilter(system, straight, ExpertController(system, 3, seed=0), horizon=15)
    result = rollout(system, filtered, starts, WALL_AHEAD, max_steps=150)
    assert "collision" not in result.outcome
    assert 0 < filtered.overrides < filtered.decisions  # it intervenes, but not always


def test_mujoco_sensors_and_contacts_agree_with_the_model():
    # Rangefinders vs the analytic ray cast, contacts vs l(x) <= robot radius, on random poses of both test scenes.
    rng = np.random.default_rng(0)
    for name in ("quadrotor", "unicycle"):
        system = make_system(name)
        from safegil_data.scenes import default_test_scene

        scene = load_scene(default_test_scene(name))
        world = MujocoScene(scene, system)
        (x0, x1), (y0, y1) = scene.bounds
        x = np.zeros((400, system.nx), np.float32)
        x[:, 0], x[:, 1] = rng.uniform(x0, x1, 400), rng.uniform(y0, y1, 400)
        if name == "unicycle":
            x[:, 2] = rng.uniform(-np.pi, np.pi, 400)
        ranges, contact = world.sense(x[:, :2], x[:, 2] if name == "unicycle" else np.zeros(400))
        scenes = SceneBatch.from_scenes([scene] * 400)
        xt = torch.from_numpy(x)
        analytic = system.observe(xt, scenes, torch.zeros(400, 2))[:, : ranges.shape[1]].numpy()
        margin = system.margin(xt[:, None], scenes)[:, 0].numpy()
        outside = margin > 2 * ROBOT_RADIUS_M
        assert np.abs(ranges - analytic)[outside].max() < 1e-3  # meters
        assert (contact == (margin <= ROBOT_RADIUS_M)).all() and contact.any() and not contact.all()


def test_six_dof_quadrotor_tracks_the_commanded_attitude_like_the_model():
    system = make_system("quadrotor")
    far = Scene((Obstacle(20.0, 20.0, 0.1),), bounds=((-1.0, 6.0), (-1.0, 6.0)))
    plant = system.evaluation_worlds()["mujoco"](far, 0)
    starts = np.array([[0.0, 2.0, 1.0, 0.0], [0.0, 3.0, 0.5, 0.2]], np.float32)
    plant.reset(starts)
    x = model = torch.from_numpy(starts)
    u = torch.tensor([[0.0, 0.1], [0.1, -0.05]])
    try:
        for _ in range(15):  # 1 s
            x, model = plant.step(x, u, torch.arange(2)), system.step(model, u)
    finally:
        plant.close()
    # Measured: velocities within 0.08 m/s, positions within 0.05 m (the attitude loop lags the command).
    np.testing.assert_allclose(x.numpy(), model.numpy(), atol=0.15)
    from safegil_data.worlds.mujoco_rollout import state_layout

    altitude = plant.states[:, state_layout(plant.world.rollout.model)["qpos"].start + 2]  # z of the free joint
    np.testing.assert_allclose(altitude.numpy(), 0.5, atol=0.02)  # altitude hold


def test_six_dof_quadrotor_collides_through_mujoco_contacts():
    system = make_system("quadrotor")
    plant = system.evaluation_worlds()["mujoco"](WALL_AHEAD, 0)
    try:
        result = rollout(system, straight, system.evaluation_starts(WALL_AHEAD, 3), WALL_AHEAD, max_steps=100,
                         plant=plant)
    finally:
        plant.close()
    assert result.outcome == ["collision"] * 3


def test_the_quadrotors_mujoco_sensors_are_noisy_from_their_own_seed_and_the_ground_robots_are_exact():
    quadrotor, unicycle = make_system("quadrotor"), make_system("unicycle")
    far = Scene((Obstacle(2.0, 2.5, 0.5),), bounds=((-1.0, 6.0), (-1.0, 6.0)))
    x = torch.tensor([[0.0, 2.5, 1.0, 0.0], [1.0, 1.0, 0.5, 0.2]])
    scenes, goals, rows = SceneBatch.from_scenes([far] * 2), torch.zeros(2, 2), torch.arange(2)

    def observed(system, seed, state=x):
        sensors = system.mujoco_sensors(far, seed)
        return sensors.sense(state, scenes, goals, rows)[0]

    analytic = quadrotor.observe(x, scenes, goals)
    noise = observed(quadrotor, 3) - analytic
    assert torch.equal(observed(quadrotor, 3), observed(quadrotor, 3)) and not torch.equal(noise, observed(
        quadrotor, 4) - analytic)
    assert 0 < noise[:, :8].abs().max() < 5 * 0.02 and 0 < noise[:, 8:].abs().max() < 5 * 0.05  # ToF, flow (std)
    ground = unicycle.evaluation_starts(far, 2)
    exact = observed(unicycle, 0, torch.from_numpy(ground))
    assert torch.equal(exact, observed(unicycle, 5, torch.from_numpy(ground)))  # noiseless: the seed is unused


def test_the_racing_safety_filter_keeps_a_swerving_policy_on_the_track():
    from safegil_data.evaluation import SafestController
    from safegil_data.tracks import polar_track

    car = make_system("racecar", track=polar_track("ring", 6.0, [], 2.0, spacing_m=0.2), laps=1)
    scene = car.track_scene()

    def swerve(x, obs, scenes, task):  # full right lock at 6 m/s: out of the counterclockwise ring
        return torch.tensor([-0.4, 6.0]).expand(x.shape[0], -1)

    starts = car.evaluation_starts(scene, 3)
    plain = rollout(car, swerve, starts, scene, max_steps=100)
    assert plain.outcome == ["collision"] * 3
    filtered = PredictiveSafetyFilter(car, swerve, SafestController(car, 3, seed=0, horizon=30, num_samples=100),
                                      horizon=30, every=10)
    result = rollout(car, filtered, starts, scene, max_steps=100)
    assert "collision" not in result.outcome and (result.min_margin > 0).all()
    assert 0 < filtered.overrides < filtered.decisions
