"""A MuJoCo model as the adversary's black box: B x N copies stepped by one persistent ``mujoco.rollout`` pool.

The kernel knows nothing about the robot. It takes an MJCF model, a closed-loop controller that turns a high-level
command into actuator controls (run between chunks of physics steps, vectorized over all copies), a margin
function l(state) and a lift from the task's reduced state to a full physics state. ``min_margin_along`` is then
J = min_k l(x_k) over every sampled command sequence, exactly what MPPI maximizes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np
import torch

from safegil_data.errors import SafegilError
from safegil_data.scenes import SceneBatch
from safegil_data.systems.base import BoxControls, WorldState


class Controller(Protocol):
    """The low-level loop between a command and the actuators, vectorized over copies."""

    physics_steps_per_command: int  # physics steps per control step of the task (dt / timestep)
    physics_steps_per_update: int  # physics steps the actuator controls are held for (1 = every step)
    memory_size: int  # values of controller state per copy (gait phase, filters); 0 for a memoryless loop

    def __call__(self, state: np.ndarray, command: np.ndarray, memory: np.ndarray) -> np.ndarray:
        """state (M, nstate) full physics states, command (M, nu), memory (M, memory_size) updated in place ->
        actuator controls (M, nctrl)."""


def state_layout(model) -> dict[str, slice]:
    """Where time, qpos and qvel sit in a full physics state (``mjSTATE_FULLPHYSICS``) of ``model``."""
    import mujoco

    nstate = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    layout = {"time": slice(0, 1), "qpos": slice(1, 1 + model.nq), "qvel": slice(1 + model.nq, 1 + model.nq + model.nv)}
    if layout["qvel"].stop > nstate:  # pragma: no cover - a MuJoCo whose state no longer starts with these
        raise RuntimeError(f"unexpected mjSTATE_FULLPHYSICS layout (size {nstate})")
    return layout


_SIMULATOR_THREADS: int | None = None  # None: torch's thread count of this process


def set_simulator_threads(threads: int | None) -> None:
    """Threads of every MuJoCo pool built after this call in this process (a Ray worker sets its share).

    The result never depends on it: each copy is stepped on its own, whatever thread runs it.
    """
    global _SIMULATOR_THREADS
    _SIMULATOR_THREADS = threads


class MujocoRollout:
    """Closed-loop rollouts of M copies of one model: ``run(initial, commands)`` -> states after each command.

    One ``mujoco.rollout.Rollout`` (a thread pool, one thread per core the process may use) lives as long as
    this object; each call advances all M copies by ``physics_steps_per_update`` steps with held actuator
    controls, and the controller runs on all M states in between (one numpy call, no loop over copies).
    """

    def __init__(self, model, controller: Controller, *, nthread: int | None = None) -> None:
        import mujoco
        import mujoco.rollout

        self.model, self.controller = model, controller
        self.nstate = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        self.nsensor = model.nsensordata
        per_command, per_update = controller.physics_steps_per_command, controller.physics_steps_per_update
        if per_update < 1 or per_command % per_update:
            raise SafegilError(f"controller holds its output {per_update} physics steps, which must divide the "
                               f"{per_command} steps of one command")
        self.updates_per_command = per_command // per_update
        threads = nthread if nthread is not None else _SIMULATOR_THREADS or torch.get_num_threads()
        self.pool = mujoco.rollout.Rollout(nthread=threads if threads > 1 else 0)
        self.datas = [mujoco.MjData(model) for _ in range(max(1, threads if threads > 1 else 1))]

    def close(self) -> None:
        self.pool.close()

    @property
    def width(self) -> int:
        """Values per copy of a world state: the full physics state, then the controller's memory."""
        return self.nstate + self.controller.memory_size

    def run(self, initial: np.ndarray, commands: np.ndarray) -> np.ndarray:
        """initial (M, width), commands (M, H, nu) -> world states after each of the H commands (M, H, width)."""
        copies, horizon, _ = commands.shape
        hold = self.controller.physics_steps_per_update
        out = np.empty((copies, horizon, self.width))
        buffers = [np.empty((copies, hold, self.nstate)), np.empty((copies, hold, self.nstate))]
        control = np.empty((copies, hold, self.model.nu))
        sensors = np.empty((copies, hold, self.nsensor))
        memory = np.array(initial[:, self.nstate:], dtype=np.float64)  # (M, memory_size) a copy: updated in place
        state = np.ascontiguousarray(initial[:, :self.nstate], dtype=np.float64)  # (M, nstate)
        models = [self.model] * copies  # skip_checks takes one model per copy (no singleton expansion)
        turn = 0
        for k in range(horizon):
            command = commands[:, k]  # (M, nu)
            for _ in range(self.updates_per_command):
                control[:] = self.controller(state, command, memory)[:, None]  # (M, hold, nctrl) held
                self.pool.rollout(models, self.datas, state, control, nstep=hold, state=buffers[turn],
                                  sensordata=sensors, skip_checks=True)
                state = buffers[turn][:, -1]  # (M, nstate) a view; the next call writes the other buffer
                turn ^= 1
            out[:, k, :self.nstate] = state
            out[:, k, self.nstate:] = memory
        return out

    def raw_steps_per_s(self, copies: int, steps: int, min_time_s: float = 1.0) -> float:
        """Open-loop physics steps per second of this pool on this model: the limit of any closed loop."""
        import time

        state = np.tile(self._neutral_state(), (copies, 1))
        control = np.zeros((copies, steps, self.model.nu))
        buffer = np.empty((copies, steps, self.nstate))
        sensors = np.empty((copies, steps, self.nsensor))
        models = [self.model] * copies
        calls, start = 0, time.perf_counter()
        while True:
            self.pool.rollout(models, self.datas, state, control, nstep=steps, state=buffer, sensordata=sensors,
                              skip_checks=True)
            calls += 1
            elapsed = time.perf_counter() - start
            if elapsed >= min_time_s:
                return calls * copies * steps / elapsed

    def _neutral_state(self) -> np.ndarray:
        import mujoco

        data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, data)
        state = np.empty(self.nstate)
        mujoco.mj_getState(self.model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        return state


class MujocoDynamics(BoxControls):
    """The black box as the MPPI kernel sees it: world states (float64: the full physics state, then the
    controller's memory, so the N samples copy both) and a box of commands.

    ``margin(states (B, ..., width), scenes) -> (B, ...)``, ``lift(x (B, nx)) -> (B, width)`` and
    ``project(states (B, width)) -> x (B, nx)`` (the task state: what the expert, the sensors and the dataset see)
    are the only task-specific parts; the scene enters only through the margin, so one model serves every scene.
    It is also a world: ``collect --dynamics`` and ``eval --dynamics`` step episodes through ``step``.
    """

    state_dtype = torch.float64
    # Sample-steps per chunk of states: each closed-loop physics step is one pool call over the chunk's copies,
    # so a larger chunk amortizes the call (memory: chunk_sample_steps * nstate * 8 bytes of states).
    chunk_sample_steps = 2**19

    def __init__(self, name: str, model, controller: Controller, *, control_names: Sequence[str],
                 u_low: torch.Tensor, u_high: torch.Tensor, margin: Callable[[torch.Tensor, SceneBatch], torch.Tensor],
                 lift: Callable[[torch.Tensor], torch.Tensor], project: Callable[[torch.Tensor], torch.Tensor],
                 nthread: int | None = None) -> None:
        self.name = name
        self.rollout = MujocoRollout(model, controller, nthread=nthread)
        self.control_names = tuple(control_names)
        self.u_low, self.u_high = u_low.float(), u_high.float()  # (nu,)
        self.margin, self.lift, self.project = margin, lift, project
        self.nx, self.nu = self.rollout.width, len(self.control_names)

    def close(self) -> None:
        """Stops the simulator's thread pool (a world that is no longer used)."""
        self.rollout.close()

    def adversary_state(self, x: torch.Tensor, world: WorldState | None = None) -> torch.Tensor:
        """The state the adversary copies into its samples: this simulator's own state when the episodes run in it,
        else the task state x (B, nx_task) lifted."""
        if world is not None and world.name == self.name:
            return world.states  # (B, width)
        return self.lift(x)  # (B, width)

    def step(self, states: torch.Tensor, command: torch.Tensor) -> torch.Tensor:
        """The world's own step, for episodes that run in it: states (B, width), command (B, nu) -> (B, width)."""
        out = self.rollout.run(states.detach().cpu().double().numpy(), command.detach().cpu().double()[:, None].numpy())
        return torch.from_numpy(out[:, 0])  # (B, width)

    def min_margin_along(self, x0: torch.Tensor, controls: torch.Tensor, scenes: SceneBatch) -> torch.Tensor:
        """x0 (B, nstate), controls (B, N, H, nu) -> (B, N): min over k in {0..H} of l(x_k) through the simulator."""
        batch, samples, horizon, nu = controls.shape
        initial = x0.detach().cpu().double().numpy()  # (B, nstate)
        copies = np.repeat(initial, samples, axis=0)  # (B * N, nstate)
        commands = controls.detach().cpu().double().reshape(batch * samples, horizon, nu).numpy()  # (B * N, H, nu)
        states = torch.from_numpy(self.rollout.run(copies, commands))  # (B * N, H, nstate)
        along = self.margin(states.view(batch, samples, horizon, -1), scenes.to("cpu"))  # (B, N, H)
        start = self.margin(x0.detach().cpu().double()[:, None], scenes.to("cpu"))  # (B, 1)
        return torch.minimum(along.amin(dim=2), start).to(controls.device, torch.float32)  # (B, N)

    def describe(self) -> dict:
        controller = self.rollout.controller
        return {"name": self.name, "simulator": "mujoco", "nstate": self.rollout.nstate,
                "controller_memory": controller.memory_size,
                "physics_timestep_s": float(self.rollout.model.opt.timestep),
                "physics_steps_per_command": controller.physics_steps_per_command,
                "physics_steps_per_update": controller.physics_steps_per_update}
