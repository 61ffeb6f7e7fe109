import numpy as np
import pytest
import torch

from safegil_data.collection import CollectionConfig, collect, episode_seeds
from safegil_data.errors import SafegilError
from safegil_data.injectors import injector_names, make_injector
from safegil_data.mppi import MPPIConfig
from safegil_data.registry import make_system
from safegil_data.scenes import Obstacle, Scene, SceneBatch, save_scene

FAST_ADVERSARY = MPPIConfig(num_samples=200, horizon=20, top_k=20)


def arrays(episodes):
    return [(e.index, e.termination, e.observation, e.action, e.disturbance, e.applied_action, e.safety_margin)
            for e in episodes]


def assert_same(a, b):
    assert len(a) == len(b)
    for x, y in zip(arrays(a), arrays(b), strict=True):
        assert x[:2] == y[:2]
        for u, v in zip(x[2:], y[2:], strict=True):
            np.testing.assert_array_equal(u, v)


@pytest.mark.parametrize(("system", "episodes", "min_success"), [("unicycle", 16, 0.9), ("quadrotor", 16, 0.85)])
def test_expert_alone_reaches_the_goal_safely(system, episodes, min_success):
    # Measured 80/80 successes, 0 collisions, for both systems (seed 0); the guard allows a few failures.
    result = collect(CollectionConfig(system, "none", episodes, seed=0))
    terminations = [e.termination for e in result]
    assert terminations.count("collision") == 0
    assert terminations.count("success") / episodes >= min_success


def test_guided_data_comes_closer_to_obstacles_than_vanilla():
    # Measured (12 episodes, seed 0, this adversary): mean closest approach ~0.45 m guided vs ~0.65 m vanilla.
    kwargs = {"adversary": FAST_ADVERSARY, "seed": 0}
    guided = collect(CollectionConfig("quadrotor", "mpc-safegil", 12, **kwargs))
    vanilla = collect(CollectionConfig("quadrotor", "none", 12, **kwargs))
    closest = {name: np.mean([e.safety_margin.min() for e in eps]) for name, eps in
               (("guided", guided), ("vanilla", vanilla))}
    assert closest["guided"] < closest["vanilla"] - 0.05, closest


def test_labels_are_the_expert_actions_and_the_applied_action_is_clipped():
    system = make_system("unicycle")
    episodes = collect(CollectionConfig("unicycle", "mpc-safegil", 3, seed=1, adversary=FAST_ADVERSARY))
    d_bar_max = (system.preset.d_bar_max_fraction * system.u_half_range).numpy()
    for e in episodes:
        expected = np.clip(e.action + e.disturbance, system.u_low.numpy(), system.u_high.numpy())
        np.testing.assert_allclose(e.applied_action, expected, atol=1e-6)
        # bang-bang: |d| equals the sampled bound, which lies in [0, d_bar_max]
        np.testing.assert_allclose(np.abs(e.disturbance), e.disturbance_bound, atol=1e-6)
        assert (e.disturbance_bound <= d_bar_max + 1e-6).all() and (e.disturbance_bound >= 0).all()
        assert not np.allclose(e.action, e.applied_action)
        assert e.termination in ("collision", "success", "timeout")
        # d_bar ~ U(0, d_bar_max) is drawn every step (Algorithm 1), not once per episode
        fraction = e.disturbance_bound[:, 0] / d_bar_max[0]  # (T,)
        assert len(np.unique(fraction)) > 0.9 * e.length
        assert abs(fraction.mean() - 0.5) < 0.5 / np.sqrt(3 * e.length) * 4  # within 4 standard errors of U(0,1)
    assert [e.index for e in episodes] == [0, 1, 2]


def test_same_seed_same_data_and_batching_does_not_matter():
    config = CollectionConfig("quadrotor", "mpc-safegil", 5, seed=3, adversary=FAST_ADVERSARY, batch_size=5)
    first, again = collect(config), collect(config)
    assert_same(first, again)
    split = collect(CollectionConfig("quadrotor", "mpc-safegil", 5, seed=3, adversary=FAST_ADVERSARY, batch_size=2))
    for a, b in zip(first, split, strict=True):
        np.testing.assert_allclose(a.action, b.action, atol=1e-5)
        assert a.termination == b.termination
    other = collect(CollectionConfig("quadrotor", "mpc-safegil", 5, seed=4, adversary=FAST_ADVERSARY))
    assert not np.array_equal(first[0].observation, other[0].observation)


def test_a_scene_file_fixes_every_episode(tmp_path):
    scene = Scene((Obstacle(5.0, 0.4, 0.6),), bounds=((-1.0, 11.0), (-4.0, 4.0)), start=(0.0, 0.0, 0.0),
                  goal=(10.0, 0.0))
    path = save_scene(scene, tmp_path / "s.json")
    episodes = collect(CollectionConfig("unicycle", "none", 2, scene=path))
    assert all(e.scene == scene for e in episodes)


def test_episode_seeds_are_distinct_and_stable():
    seeds = episode_seeds(0, 50)
    assert len(set(seeds)) == 50 and seeds == episode_seeds(0, 50) and seeds[:3] == episode_seeds(0, 3)


@pytest.mark.parametrize("name", injector_names())
def test_every_injector_reports_a_bounded_disturbance(name, four_cylinders):
    system = make_system("quadrotor")
    d_bar_max = 0.5 * system.u_half_range
    options = {"mppi": FAST_ADVERSARY} if name == "mpc-safegil" else {}
    injector = make_injector(name, system, d_bar_max, **options)
    x = torch.tensor([[0.0, 2.0, 1.0, 0.0]] * 6)
    gens = [torch.Generator().manual_seed(i) for i in range(6)]
    d, bound, _ = injector.disturb(x, SceneBatch.from_scenes([four_cylinders]).expand(6), gens,
                                   injector.initial_state(6))
    assert d.shape == (6, 2) and bound.shape == (6, 2)
    assert (d.abs() <= bound + 1e-6).all() and (bound <= d_bar_max + 1e-6).all()
    assert (d == 0).all() if name == "none" else (d != 0).any()


@pytest.mark.parametrize(("kwargs", "fragment"), [
    ({"system": "boat"}, "unknown system 'boat'"),
    ({"system": "dubins"}, "has no task"),
    ({"method": "adversarial"},
     "unknown method 'adversarial'; choose one of: dagger, dart, gaussian, mpc-safegil, none, uniform"),
    ({"d_bar_max_fraction": 1.0}, "d_bar_max=1.0 x u_bar must be in [0, 1)"),
    ({"episodes": 0}, "episodes=0"),
])
def test_bad_collection_configs(kwargs, fragment):
    base = {"system": "unicycle", "method": "none", "episodes": 1}
    with pytest.raises(SafegilError) as err:
        CollectionConfig(**{**base, **kwargs})
    assert fragment in str(err.value)


def test_device_auto_resolves_to_what_torch_sees():
    config = CollectionConfig("unicycle", "none", 1, device="auto")
    assert config.device == ("cuda" if torch.cuda.is_available() else "cpu")
