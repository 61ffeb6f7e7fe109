"""GAIL: the discriminator, a short run in the unicycle's world, determinism, and the checkpoint through the stages."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from pipelines.cli import app
from safegil_data.collection import CollectionConfig, collect
from safegil_data.gail.config import GailConfig
from safegil_data.gail.trainer import Discriminator, make_gail_loss, mlp, train_gail, update_discriminator
from safegil_data.registry import make_system


def test_the_discriminator_separates_expert_from_random_actions():
    g = torch.Generator().manual_seed(0)

    def expert(obs):  # a deterministic expert of the observation
        return torch.tanh(obs[:, :2] - 0.5 * obs[:, 2:])

    obs = torch.randn(2048, 4, generator=g)
    discriminator = Discriminator(4, 2, (32, 32))
    loss = make_gail_loss(discriminator, GailConfig().gradient_penalty)
    optimizer = torch.optim.Adam(discriminator.parameters(), lr=3e-3)
    for _ in range(40):
        update_discriminator(loss, discriminator, optimizer, obs, torch.rand(2048, 2, generator=g) * 2 - 1, obs,
                             expert(obs), 256, g)
    held_out = torch.randn(1000, 4, generator=g)
    with torch.no_grad():
        p_expert = discriminator(held_out, expert(held_out))
        p_random = discriminator(held_out, torch.rand(1000, 2, generator=g) * 2 - 1)
    accuracy = ((p_expert > 0.5).float().mean() + (p_random < 0.5).float().mean()) / 2
    assert accuracy > 0.85, accuracy  # chance is 0.5; it reaches about 0.95 here


@pytest.fixture(scope="module")
def demonstrations():
    episodes = collect(CollectionConfig("unicycle", "none", 6, seed=0))
    obs = torch.from_numpy(np.concatenate([e.observation for e in episodes]))
    action = torch.from_numpy(np.concatenate([e.action for e in episodes]))
    o_mean, o_std, a_mean, a_std = obs.mean(0), obs.std(0) + 1e-6, action.mean(0), action.std(0)
    return {"obs": (obs - o_mean) / o_std, "action": (action - a_mean) / a_std,
            "normalize": lambda o: (o.float() - o_mean) / o_std, "unnormalize": lambda a: a * a_std + a_mean}


SHORT = GailConfig(env_steps=32 * 32 * 40, num_envs=32, rollout_steps=32, ppo_epochs=5, minibatch=512, max_steps=80)


def _run(demonstrations, seed=0, config=SHORT):
    system = make_system("unicycle")
    torch.manual_seed(seed)
    net = mlp(system.n_obs, (64, 64), system.nu)
    result = train_gail(system, net, demonstrations["obs"], demonstrations["action"], demonstrations["normalize"],
                        demonstrations["unnormalize"], config, seed)
    return net, result


def test_a_short_gail_run_raises_the_discriminator_reward_of_the_policys_rollouts(demonstrations):
    _, result = _run(demonstrations)
    # each judged by a discriminator trained afresh on its rollouts (the same scenes, starts and noise): after 40
    # PPO iterations the policy's rollouts earn more than the random initial policy's (0.40 -> 0.56 nats with this
    # seed; +0.06 and +0.09 with seeds 1 and 2; 300,000 steps reach 96 % success in the test scene, docs)
    assert result.reward_after > result.reward_before + 0.05, (result.reward_before, result.reward_after)
    assert result.env_steps == SHORT.env_steps and len(result.iterations) == 40
    finished = result.iterations[-1]
    assert finished["collision"] + finished["success"] + finished["timeout"] > 16  # episodes restart when they end


def test_the_same_seed_trains_the_same_weights_bit_for_bit(demonstrations):
    config = GailConfig(env_steps=8 * 16 * 3, num_envs=8, rollout_steps=16, ppo_epochs=2, minibatch=64, max_steps=40,
                        bc_steps=20)
    first, a = _run(demonstrations, 3, config)
    second, b = _run(demonstrations, 3, config)
    other, _ = _run(demonstrations, 4, config)
    for p, q in zip(first.state_dict().values(), second.state_dict().values(), strict=True):
        assert torch.equal(p, q)
    assert not all(torch.equal(p, r) for p, r in zip(first.state_dict().values(), other.state_dict().values(),
                                                     strict=True))
    assert a.iterations == b.iterations


def test_train_gail_writes_a_checkpoint_that_eval_report_and_lerobot_eval_accept(tmp_path):
    runner = CliRunner()

    def invoke(*args):
        result = runner.invoke(app, [str(a) for a in args])
        assert result.exit_code == 0, result.output
        return result

    invoke("collect", "--system", "unicycle", "--method", "none", "--episodes", "3", "--out", tmp_path / "data",
           "--no-record")
    for run in ("gail", "again"):  # the same seed from the command line: the same weights (initial ones included)
        invoke("train", "--dataset", tmp_path / "data", "--method", "gail", "--env-steps", 1024, "--gail-envs", 16,
               "--out", tmp_path / run)
    ckpt = tmp_path / "gail" / "seed_0" / "checkpoints" / "last" / "pretrained_model"
    again = tmp_path / "again" / "seed_0" / "checkpoints" / "last" / "pretrained_model"
    assert (ckpt / "model.safetensors").read_bytes() == (again / "model.safetensors").read_bytes()
    provenance = json.loads((ckpt / "safegil_provenance.json").read_text())
    assert (provenance["method"], provenance["data_method"], provenance["demonstrations"]) == ("gail", "none", 3)
    assert json.loads((tmp_path / "gail" / "seed_0" / "gail.json").read_text())["env_steps"] == 1024

    from lerobot.policies.factory import make_pre_post_processors

    from policies.modeling_safegil_mlp import SafegilMLPPolicy

    policy = SafegilMLPPolicy.from_pretrained(ckpt)  # the BC policy's class, config and processors
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(ckpt))
    assert post(policy.select_action(pre({"observation.state": torch.zeros(2, 58)}))).shape == (2, 2)

    invoke("eval", "--policy", tmp_path / "gail", "--system", "unicycle", "--starts", "2", "--max-steps", "20",
           "--out", tmp_path / "eval", "--no-record")
    metrics = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    assert metrics["checkpoints"][0]["method"] == "gail"
    invoke("report", "--runs", tmp_path / "eval", "--out", tmp_path / "report")
    assert "| GAIL |" in (tmp_path / "report" / "report.md").read_text()

    lerobot_eval = os.path.join(os.path.dirname(sys.executable), "lerobot-eval")
    done = subprocess.run([lerobot_eval, "--env.discover_packages_path=safegil_data.lerobot_env", "--env.type=safegil",
                           "--env.task=Unicycle-v0", "--env.episode_length=10", f"--policy.path={ckpt}",
                           "--policy.device=cpu", "--eval.n_episodes=1", "--eval.batch_size=1",
                           "--eval.use_async_envs=false", f"--output_dir={tmp_path / 'lerobot_eval'}"],
                          capture_output=True, text=True, env={**os.environ, "HF_HUB_OFFLINE": "1"}, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
