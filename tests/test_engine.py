"""The one episode engine: a batch steps as its episodes would one at a time, and finished episodes leave it."""

import numpy as np
import pytest
import torch

from safegil_data.engine import run_episodes
from safegil_data.registry import make_system, system_names
from safegil_data.scenes import SceneBatch


class Steer:
    """Random commands of each episode's own (saturating, so that episodes end at different steps) that mixing up
    rows would show; it also carries per-episode state (which episode each row is) that ``keep`` must drop in
    step with the engine."""

    def __init__(self, system, commands: torch.Tensor, episodes: torch.Tensor) -> None:
        self.system, self.commands, self.episodes = system, commands, episodes  # (B, T, nu), (B,)
        self.calls = 0

    def step(self, t, x, active, scenes, task):
        assert torch.equal(self.episodes, active)  # each row's own state, still aligned after the drops
        self.calls += 1
        nxt = self.system.step(x, self.system.clip_control(self.commands[active, t]))
        return nxt, self.system.margin(nxt[:, None, :], scenes)[:, 0]

    def keep(self, keep):
        self.episodes = self.episodes[keep]


def _batch(system, count: int, steps: int, seed: int):
    rng = np.random.default_rng(seed)
    scenes = [system.sample_scene(rng) for _ in range(count)]
    starts = torch.from_numpy(np.stack([system.sample_start(rng, s) for s in scenes]))
    commands = torch.from_numpy(rng.uniform(-3, 3, (count, steps, system.nu)).astype(np.float32)).to(starts.dtype)
    return scenes, starts, commands


@pytest.mark.parametrize("name", system_names(tasks_only=True))
def test_a_batch_ends_each_episode_as_it_would_alone(name):
    system = make_system(name)
    max_steps = 100
    scenes, starts, commands = _batch(system, 5, max_steps, seed=0)
    steps, finished = [], []
    together = run_episodes(system, starts, SceneBatch.from_scenes(scenes), system.task_batch(scenes), max_steps,
                            Steer(system, commands, torch.arange(5)), on_step=steps.append,
                            on_finish=finished.append)
    for i in range(5):
        alone = run_episodes(system, starts[i:i + 1], SceneBatch.from_scenes(scenes[i:i + 1]),
                             system.task_batch(scenes[i:i + 1]), max_steps,
                             Steer(system, commands[i:i + 1], torch.arange(1)))
        assert together.lengths[i] == alone.lengths[0] and together.terminations[i] == alone.terminations[0]
        np.testing.assert_allclose(together.final_states[i], alone.final_states[0], rtol=1e-5, atol=1e-5)
    assert sum(steps) == together.lengths.sum()
    by_end = sorted(range(5), key=lambda i: (together.lengths[i], i))  # as they end; a step's in batch order
    assert finished == [together.terminations[i] for i in by_end]
    assert set(together.terminations) <= {"success", "collision", "timeout"} and together.lengths.min() >= 1


@pytest.mark.parametrize("name", ["quadrotor", "unicycle"])  # where saturating random commands end episodes early
def test_an_ended_episode_leaves_the_batch_at_its_last_step(name):
    system = make_system(name)
    max_steps = 100
    scenes, starts, commands = _batch(system, 5, max_steps, seed=0)
    steer, steps = Steer(system, commands, torch.arange(5)), []
    ends = run_episodes(system, starts, SceneBatch.from_scenes(scenes), system.task_batch(scenes), max_steps, steer,
                        on_step=steps.append)
    assert len(set(ends.lengths.tolist())) >= 3  # the test means something: episodes end at different steps
    assert steps == [int((ends.lengths > t).sum()) for t in range(ends.lengths.max())]
    assert steer.calls == ends.lengths.max()
