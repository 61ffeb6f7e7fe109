"""The one episode engine: a batch of episodes stepped together until each collides, succeeds or times out.

Collection (the expert and an adversary, in one of the system's worlds) and evaluation (a policy, in a world seen
by sensors) differ only in what happens within a step: that is a :class:`Stepper`. The engine owns what they
share: which episodes still run, how each ends (``system.step_end``), and dropping the finished ones from the
batch, so both end an episode by the same rule at the same step.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import torch

from safegil_data.scenes import SceneBatch
from safegil_data.systems.task import TaskBatch, TaskSystem


class Stepper(Protocol):
    def step(self, t: int, x: torch.Tensor, active: torch.Tensor, scenes: SceneBatch,
             task: TaskBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """Advance the running episodes ``active`` (A,) one step from ``x`` (A, nx), recording what the stage
        keeps; returns (the next state (A, nx), its safety margin (A,))."""

    def keep(self, keep: torch.Tensor) -> None:
        """Drop the per-episode state of the episodes that just ended: ``keep`` (A',) are the positions, among the
        A that ran this step, of those that go on."""


@dataclass
class Ends:
    lengths: np.ndarray  # (B,) steps each episode ran
    terminations: list[str]  # (B,) "success", "collision" or "timeout"
    final_states: np.ndarray  # (B, nx) the state each ended in


def run_episodes(system: TaskSystem, starts: torch.Tensor, scenes_all: SceneBatch, task_all: TaskBatch,
                 max_steps: int, stepper: Stepper, *, on_step: Callable[[int], None] | None = None,
                 on_finish: Callable[[str], None] | None = None) -> Ends:
    """Step ``starts`` (B, nx), episode b in scene b of ``scenes_all`` with task b of ``task_all``, until every
    episode has ended. ``on_step(A)``: after each step, the A episodes it advanced; ``on_finish(termination)``:
    as each ends."""
    batch = len(starts)
    lengths = np.zeros(batch, np.int64)
    terminations = [""] * batch
    final_states = np.zeros((batch, starts.shape[1]), torch.empty(0, dtype=starts.dtype).numpy().dtype)
    active = torch.arange(batch, device=starts.device)  # (A,) episodes still running
    x = starts  # (A, nx)
    for t in range(max_steps):
        scenes, task = scenes_all.index(active), task_all.index(active)
        nxt, margin = stepper.step(t, x, active, scenes, task)  # (A, nx), (A,)
        end = system.step_end(nxt, margin, task.goals, t + 1, max_steps)
        if on_step is not None:
            on_step(len(active))
        done = end.done  # (A,)
        if not bool(done.any()):
            x = nxt
            continue
        rows, x_np = active.tolist(), nxt.cpu().numpy()
        for j in torch.nonzero(done)[:, 0].tolist():
            i = rows[j]
            lengths[i], final_states[i], terminations[i] = t + 1, x_np[j], end.termination(j)
            if on_finish is not None:
                on_finish(terminations[i])
        keep = torch.nonzero(~done)[:, 0]  # (A',)
        active, x = active[keep], nxt[keep]
        stepper.keep(keep)
        if active.numel() == 0:
            break
    return Ends(lengths, terminations, final_states)
