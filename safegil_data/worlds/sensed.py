"""What evaluation runs a policy in: one of the system's registered worlds, seen through a set of sensors.

The worlds are the ones collection runs in (``system.worlds()``: the system's own model, or a simulator world such
as the 6-DoF MuJoCo quadrotor), so no dynamics exist for evaluation alone. A plant is

- ``reset(starts, seed=None)``: the episodes' task states (B, nx); a seed restarts the sensors' noise,
- ``step(x, u, rows) -> x'``: one control step of the episodes ``rows`` still running (A of the B),
- ``sense(x, scenes, goals, rows) -> (obs (A, n_obs), margin (A,))``,
- ``close()``: frees what the world holds (a simulator's thread pool),
- ``describe()``: the world and sensors, for the evaluation's metrics.

A world other than the model keeps its own states (B, width): the full physics state and the controller's memory,
of which the task state x is only a projection, so an episode in it is the simulator's trajectory, not the model's
one lifted again each step. The sensors are the system's own (``AnalyticSensors``) or a simulator's
(``safegil_data.mujoco_scene.MujocoSceneSensors``: rangefinders, contacts and sensor noise).
"""

from __future__ import annotations

import numpy as np
import torch

from safegil_data.scenes import SceneBatch


class AnalyticSensors:
    """The system's own sensors and margin, noiseless."""

    def __init__(self, system) -> None:
        self.system = system

    def reset(self, seed: int | None) -> None:
        pass  # noiseless: nothing to reseed

    def sense(self, x: torch.Tensor, scenes: SceneBatch, goals: torch.Tensor, rows: torch.Tensor):
        return self.system.observe(x, scenes, goals), self.system.margin(x[:, None], scenes)[:, 0]


class WorldPlant:
    """Episodes in ``world`` (an entry of ``system.worlds()``: the system itself, or a world with ``lift``,
    ``step`` and ``project``), seen by ``sensors``."""

    def __init__(self, system, world, sensors) -> None:
        self.system, self.world, self.sensors = system, world, sensors
        self.states: torch.Tensor | None = None  # (B, width) the world's own states, for a simulator world

    def reset(self, starts: np.ndarray, seed: int | None = None) -> None:
        self.sensors.reset(seed)
        if self.world is not self.system:
            self.states = self.world.lift(torch.from_numpy(np.asarray(starts)))  # (B, width)

    def step(self, x: torch.Tensor, u: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        if self.world is self.system:
            return self.system.step(x, u)  # (A, nx)
        index = rows.cpu()
        stepped = self.world.step(self.states[index], u)  # (A, width)
        self.states[index] = stepped
        return self.world.project(stepped).to(x.device, x.dtype)  # (A, nx)

    def sense(self, x: torch.Tensor, scenes: SceneBatch, goals: torch.Tensor, rows: torch.Tensor):
        return self.sensors.sense(x, scenes, goals, rows)

    def close(self) -> None:
        if self.world is not self.system:
            self.world.close()

    def describe(self) -> dict:
        """What an evaluation ran in, for its metrics: the world (a simulator describes itself) and the sensors."""
        world = {"name": "model"} if self.world is self.system else self.world.describe()
        return {"world": world, "sensors": type(self.sensors).__name__}


class ModelPlant(WorldPlant):
    """The world the data came from by default: the system's own model, seen by its analytic sensors."""

    def __init__(self, system) -> None:
        super().__init__(system, system, AnalyticSensors(system))
