"""DAgger (Ross et al. 2011), the paper's on-policy baseline: roll out the learner, relabel with the expert, repeat.

Round 0 is the expert's own demonstrations (the BC data of the same seed). In round r >= 1 the learner trained
on the aggregate so far drives; at each step the expert's action is executed instead with probability
beta**r (the mixing policy of the DAgger paper). Every visited state is labeled with the expert's action, and
the round's episodes join the aggregate, which is the dataset.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from safegil_data.collection import CollectionConfig, Episode, collect
from safegil_data.errors import SafegilError
from safegil_data.methods import MethodInfo, register_method


@dataclass(frozen=True)
class DaggerConfig:
    rounds: int = 4  # including round 0, the expert's demonstrations
    beta: float = 0.5  # round r executes the expert's action with probability beta**r
    train_steps: int = 1000  # lerobot steps for each intermediate learner
    train_seed: int = 0
    hidden_dims: tuple[int, ...] = (64, 64, 64)  # the intermediate learners' MLP (use the final policy's)

    def __post_init__(self) -> None:
        if self.rounds < 1:
            raise SafegilError(f"dagger rounds={self.rounds} must be >= 1")
        if not 0 <= self.beta <= 1:
            raise SafegilError(f"dagger beta={self.beta} must be in [0, 1]")
        if self.train_steps < 1:
            raise SafegilError(f"dagger train_steps={self.train_steps} must be >= 1")


class MixingActor:
    """Executes the expert's label with probability ``expert_probability`` (one draw per episode and step from
    the episode's generator), otherwise the learner's action."""

    def __init__(self, learner, expert_probability: float) -> None:
        self.learner, self.expert_probability = learner, float(expert_probability)

    def __call__(self, x, obs, label, generators):
        action = self.learner(x, obs, None, None)  # (A, nu)
        draws = torch.stack([torch.rand((), generator=g) for g in generators]).to(x.device)  # (A,)
        return torch.where((draws < self.expert_probability)[:, None], label, action)  # (A, nu)


def round_seed(seed: int, round_index: int) -> int:
    """Round 0 keeps the collection seed (its data equals BC's); later rounds get independent seeds."""
    if round_index == 0:
        return seed
    return int(np.random.SeedSequence((seed, round_index)).generate_state(1, np.uint64)[0] >> np.uint64(1))


def run_dagger(config: CollectionConfig, dagger: DaggerConfig, train: Callable[[list[Episode], int], object],
               on_round: Callable[[int, list[Episode]], None] | None = None, **callbacks) -> list[Episode]:
    """``config.episodes`` episodes per round; ``train(aggregate, round)`` returns the round's learner (a
    controller ``(x, obs, scenes, task) -> u``). Returns the aggregate, episodes numbered in round order, each
    with ``extra["round"]``."""
    aggregate: list[Episode] = []
    for r in range(dagger.rounds):
        round_config = dataclasses.replace(config, seed=round_seed(config.seed, r),
                                           method="none" if r == 0 else config.method)
        actor = None if r == 0 else MixingActor(train(aggregate, r), dagger.beta ** r)
        episodes = collect(round_config, actor=actor, first_index=len(aggregate), **callbacks)
        for episode in episodes:
            episode.extra["round"] = r
        aggregate.extend(episodes)
        if on_round is not None:
            on_round(r, aggregate)
    return aggregate


register_method(MethodInfo("dagger", "DAgger", "DAgger: rounds of learner rollouts (mixed with the expert) "
                           "relabeled by the expert, aggregated", order=5, on_policy=True, run_rounds=run_dagger,
                           settings="dagger",
                           how="the current learner drives (the expert's action is executed with probability "
                               "beta**round); `disturbance` is what the learner added to the label"))
