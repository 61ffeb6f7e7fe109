"""DAgger rounds: the aggregate grows by one round of learner-visited, expert-relabeled episodes per round."""

import numpy as np
import pytest
import torch

from safegil_data.collection import CollectionConfig, collect
from safegil_data.dagger import DaggerConfig, MixingActor, run_dagger
from safegil_data.errors import SafegilError
from safegil_data.registry import make_system


class SwerveLeft:
    """A poor learner: always full left lock at 4 m/s."""

    def __call__(self, x, obs, scenes, task):
        return torch.tensor([0.4, 4.0]).expand(x.shape[0], -1)


def test_aggregate_grows_by_one_round_of_relabeled_states_per_round():
    config = CollectionConfig(system="racecar", method="dagger", episodes=3, seed=5, max_steps=40)
    seen = []

    def train(aggregate, round_index):
        seen.append((round_index, len(aggregate), sum(e.length for e in aggregate)))
        return SwerveLeft()

    episodes = run_dagger(config, DaggerConfig(rounds=3, beta=0.5), train)
    assert [e.extra["round"] for e in episodes] == [0, 0, 0, 1, 1, 1, 2, 2, 2]
    assert [e.index for e in episodes] == list(range(9))
    # the learner of round r was trained on exactly the r rounds before it
    frames = np.cumsum([sum(e.length for e in episodes if e.extra["round"] == r) for r in range(3)])
    assert seen == [(1, 3, frames[0]), (2, 6, frames[1])]
    car = make_system("racecar")
    expert = car.make_expert(car.preset.expert)
    for episode in episodes:
        x = torch.from_numpy(episode.state)
        relabeled, _ = expert.act(x, None, None, expert.initial_plan(len(x)))
        np.testing.assert_allclose(episode.action, relabeled.numpy(), atol=1e-6)  # labels are the expert's
    round0 = [e for e in episodes if e.extra["round"] == 0]
    assert all(np.array_equal(e.applied_action, e.action) for e in round0)  # round 0: the expert drives
    later = np.concatenate([e.applied_action for e in episodes if e.extra["round"] > 0])
    learner_steps = np.isclose(later, [0.4, 4.0]).all(axis=1).mean()
    assert 0.5 < learner_steps < 0.95  # rounds 1, 2 mix with expert probabilities 0.5 and 0.25


def test_round_zero_is_the_vanilla_data_of_the_same_seed():
    config = CollectionConfig(system="racecar", method="dagger", episodes=2, seed=3, max_steps=20)
    dagger = run_dagger(config, DaggerConfig(rounds=1), lambda aggregate, r: SwerveLeft())
    vanilla = collect(CollectionConfig(system="racecar", method="none", episodes=2, seed=3, max_steps=20))
    for a, b in zip(dagger, vanilla, strict=True):
        np.testing.assert_array_equal(a.observation, b.observation)


def test_mixing_actor_draws_from_each_episode_generator():
    label = torch.zeros(4, 2)
    actor = MixingActor(SwerveLeft(), expert_probability=0.0)
    out = actor(torch.zeros(4, 4), torch.zeros(4, 108), label, [torch.Generator().manual_seed(i) for i in range(4)])
    assert torch.equal(out, torch.tensor([0.4, 4.0]).expand(4, -1))
    always = MixingActor(SwerveLeft(), expert_probability=1.0)
    assert torch.equal(always(torch.zeros(4, 4), None, label, [torch.Generator()] * 4), label)


def test_dagger_needs_the_rounds_runner_and_valid_settings():
    with pytest.raises(SafegilError, match="rolls out a learner"):
        collect(CollectionConfig(system="racecar", method="dagger", episodes=1, max_steps=5))
    with pytest.raises(SafegilError, match="beta=1.5 must be in"):
        DaggerConfig(beta=1.5)
    with pytest.raises(SafegilError, match="rounds=0 must be >= 1"):
        DaggerConfig(rounds=0)
