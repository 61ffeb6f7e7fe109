import gymnasium as gym
import numpy as np
import torch

import safegil_data.lerobot_env  # noqa: F401  (registers the env and the lerobot plugin)
from safegil_data.evaluation import rollout
from safegil_data.registry import make_system


def test_the_env_passes_gymnasiums_checker():
    from gymnasium.utils.env_checker import check_env

    env = gym.make("safegil/Quadrotor-v0").unwrapped
    check_env(env)
    assert env.render().shape == (96, 96, 3) and env.observation_space["agent_pos"].shape == (10,)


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
