import gymnasium as gym
import numpy as np
import torch

import safegil_data.lerobot_env  # noqa: F401  (registers the env and the lerobot plugin)
from safegil_data.evaluation import rollout
from safegil_data.registry import make_system


def test_the_env_passes_gymnasiums_checker():
    from gymnasium.utils.env_checker import check_env

    env = gym.make("safegil/Quadrotor-v0", render_mode="rgb_array").unwrapped
    check_env(env)
    assert env.render().shape == (96, 96, 3) and env.observation_space["agent_pos"].shape == (10,)
    assert gym.make("safegil/Quadrotor-v0").unwrapped.render_mode is None  # gymnasium's default
    box = env.observation_space["agent_pos"]
    assert (box.low[:8] == 0).all() and (box.high[:8] == 4.0).all() and np.isinf(box.high[8:]).all()


def test_reset_with_a_seed_reseeds_the_sensor_noise():
    env = gym.make("safegil/Quadrotor-v0", dynamics="mujoco")
    first, _ = env.reset(seed=0)
    again, _ = env.reset(seed=0)
    other, _ = env.reset(seed=1)
    assert np.array_equal(first["agent_pos"], again["agent_pos"])
    assert not np.array_equal(first["agent_pos"], other["agent_pos"])


def test_gym_make_with_the_module_prefix_needs_no_prior_import():
    import subprocess
    import sys

    code = ("import gymnasium as gym; env = gym.make('safegil_data.gym_env:safegil/Unicycle-v0'); "
            "print(env.reset(seed=0)[0]['agent_pos'].shape)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "(58,)"


def test_env_episodes_match_safegil_rollouts():
    """Episode i of the env starts at the i-th protocol start; the same controls give the same outcome."""

    system = make_system("unicycle")
    env = gym.make("safegil/Unicycle-v0", starts=5, max_episode_steps=80)
    ours = rollout(system, lambda x, o, s, t: torch.tensor([[1.0, 0.2]]).expand(x.shape[0], 2),
                   system.evaluation_starts(env.unwrapped.scene, 5), env.unwrapped.scene, max_steps=80)
    for i in (0, 2, 4):
        obs, _ = env.reset(seed=i)
        for step in range(80):  # noqa: B007 (step is read after the loop)
            obs, _, terminated, truncated, info = env.step(np.array([1.0, 0.2], np.float32))
            if terminated or truncated:
                break
        outcome = "success" if info["is_success"] else "collision" if info["collision"] else "timeout"
        assert outcome == ours.outcome[i] and step + 1 == ours.steps[i]


def test_lerobot_builds_the_env_from_its_config():
    from lerobot.envs.factory import make_env

    from safegil_data.gym_env import SafegilEnvConfig

    config = SafegilEnvConfig(task="Quadrotor-v0", episode_length=20)
    envs = make_env(config, n_envs=2, use_async_envs=False)
    vector_env = next(iter(next(iter(envs.values())).values()))
    obs, _ = vector_env.reset(seed=0)
    assert obs["agent_pos"].shape == (2, 10)
    vector_env.close()
