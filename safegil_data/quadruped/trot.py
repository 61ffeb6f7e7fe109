"""A model-based trot, batched over robots: (v, omega) commands -> 12 joint targets at the command rate.

2.5 Hz trot, duty factor 0.5, diagonal pairs (FR + RL, FL + RR). In stance a foot moves at -(v + omega x r)
under its hip, in the trunk frame; in swing it travels to a Raibert landing point (half a stance stride ahead,
shifted by the measured forward speed error and the measured sideways speed) on a half-sine of 8 cm. The
command is rate-limited inside the controller: without it, abrupt switches throw the robot. The controller's
state (gait phase, filtered command, filtered velocity) is per robot, so a copy of the world copies it.
"""

from __future__ import annotations

import math

import numpy as np

from safegil_data.quadruped.model import HIP_OFFSET_M, STAND_HEIGHT_M, hips, leg_ik, sides, yaw_of

PERIOD_S = 0.4  # 2.5 Hz
DUTY = 0.5
PHASE_OFFSETS = np.array([0.0, 0.5, 0.5, 0.0])  # FR, FL, RR, RL
CLEARANCE_M = 0.08
RAIBERT_GAIN_S = 0.03  # landing-point shift per m/s of speed error
LATERAL_GAIN_S = 0.15  # the same, sideways (there is no sideways command): it catches the slide of fast turns
RATE_LIMIT = np.array([2.0, 4.0])  # m/s^2 and rad/s^2 on the command
VELOCITY_FILTER_S = 0.1  # the trot rocks the trunk: the speed feedback is low-passed
COMMAND_BOX = ((-0.5, 1.5), (-1.0, 1.0))  # m/s, rad/s


def heading_velocity(qpos: np.ndarray, qvel: np.ndarray, *, lateral: bool = False) -> np.ndarray:
    """(M, 2) forward speed along the trunk's heading and yaw rate, from free-joint qpos (M, 7), qvel (M, 6);
    ``lateral``: (M, 3) with the sideways speed (to the left) last."""
    yaw = yaw_of(qpos)
    c, s = np.cos(yaw), np.sin(yaw)
    out = [c * qvel[:, 0] + s * qvel[:, 1], qvel[:, 5]]
    if lateral:
        out.append(-s * qvel[:, 0] + c * qvel[:, 1])
    return np.stack(out, axis=1)


class Trot:
    """A ``worlds.mujoco_rollout.Controller``: joint targets once per 50 Hz command, held by the joint PD."""

    state_names = ("phase", "command_v", "command_omega", "measured_v", "measured_omega", "measured_lateral")
    memory_size = len(state_names)  # per robot, carried in the world state

    def __init__(self, layout: dict[str, slice], command_period_s: float = 1 / 50) -> None:
        """``command_period_s``: how long a task's command is held; the trot updates at 50 Hz within it."""
        from safegil_data.quadruped.model import PHYSICS_DT_S

        self.physics_steps_per_update = round(1 / (COMMAND_RATE_HZ * PHYSICS_DT_S))
        self.physics_steps_per_command = self.physics_steps_per_update * max(
            1, round(command_period_s * COMMAND_RATE_HZ))
        self.dt_s = self.physics_steps_per_update * PHYSICS_DT_S  # one update of the gait
        self.qpos, self.qvel = layout["qpos"], layout["qvel"]
        self.hips, self.sides = hips(), sides()

    def __call__(self, state: np.ndarray, target: np.ndarray, mem: np.ndarray) -> np.ndarray:
        """state (M, nstate), target (M, 2) (v, omega), mem (M, 6) advanced in place -> joint targets (M, 12)."""
        qpos, qvel, dt_s = state[:, self.qpos], state[:, self.qvel], self.dt_s
        step = RATE_LIMIT * dt_s
        mem[:, 1:3] += np.clip(target - mem[:, 1:3], -step, step)
        mem[:, 0] = (mem[:, 0] + dt_s / PERIOD_S) % 1.0
        measured = heading_velocity(qpos[:, :7], qvel[:, :6], lateral=True)  # (M, 3)
        mem[:, 3:6] += (measured - mem[:, 3:6]) * min(1.0, dt_s / VELOCITY_FILTER_S)
        v, omega = mem[:, 1], mem[:, 2]
        stance_s = PERIOD_S * DUTY
        joints = np.empty((len(v), 12))
        for leg in range(4):  # four legs, each vectorized over robots
            s = (mem[:, 0] + PHASE_OFFSETS[leg]) % 1.0
            hip = self.hips[leg]
            half = np.stack((v - omega * hip[1], omega * hip[0]), axis=1) * stance_s / 2  # (M, 2)
            in_stance = s < DUTY
            u = np.where(in_stance, s / DUTY, (s - DUTY) / (1 - DUTY))  # progress through stance or swing
            # Raibert: land ahead of the neutral point by the speed error, forward and sideways (no sideways command)
            land = half + np.stack((RAIBERT_GAIN_S * (mem[:, 3] - v), LATERAL_GAIN_S * mem[:, 5]), axis=1)
            blend = ((1 - np.cos(math.pi * u)) / 2)[:, None]
            xy = np.where(in_stance[:, None], half * (1 - 2 * u[:, None]), -half + (land + half) * blend)
            z = -STAND_HEIGHT_M + np.where(in_stance, 0.0, CLEARANCE_M * np.sin(math.pi * u))
            foot = np.stack((xy[:, 0], self.sides[leg] * HIP_OFFSET_M + xy[:, 1], z), axis=1)
            joints[:, 3 * leg:3 * leg + 3] = leg_ik(foot, self.sides[leg])
        return joints


FALL_HEIGHT_M = 0.15  # trunk center below this, or
FALL_UPRIGHT = 0.5  # the trunk's z axis this far from vertical (cos 60 degrees): fallen
COMMAND_RATE_HZ = 50


def is_fallen(pose):
    """pose (..., >= 7): trunk position and quaternion (w, x, y, z) -> fallen (...) bool; numpy or torch."""
    upright = 1 - 2 * (pose[..., 4] ** 2 + pose[..., 5] ** 2)  # z component of the trunk's z axis
    return (pose[..., 2] < FALL_HEIGHT_M) | (upright < FALL_UPRIGHT)


def random_switching(rng: np.random.Generator, robots: int):
    """``targets`` for ``simulate``: each robot switches to a new command uniform in ``COMMAND_BOX`` every U(0.2, 1) s
    (the benchmark's and the tests' stress of the trot; every draw from ``rng``)."""
    switch = rng.uniform(0.2, 1.0, robots)  # (M,) when each robot next switches
    (v0, v1), (w0, w1) = COMMAND_BOX

    def targets(t: float, previous: np.ndarray) -> np.ndarray:
        due = t >= switch
        out = previous.copy()
        out[due] = np.stack((rng.uniform(v0, v1, due.sum()), rng.uniform(w0, w1, due.sum())), axis=1)
        switch[due] = t + rng.uniform(0.2, 1.0, due.sum())
        return out

    return targets


def simulate(targets, robots: int, seconds: float, *, nthread: int = 0) -> dict:
    """Walk ``robots`` copies for ``seconds`` on flat ground; ``targets(t, previous (M, 2)) -> (M, 2)`` gives each
    robot's (v, omega) command at time t. The MuJoCo black box steps them, one command at a time, with the trot
    as its controller (its memory in the world state). Returns per-command logs:
    ``t`` (T,), ``velocity`` (T, M, 2), ``command`` (T, M, 2), and ``fallen`` (M,) with ``fall_time_s``."""
    import mujoco

    from safegil_data.quadruped.model import quadruped_mjcf, set_down
    from safegil_data.worlds.mujoco_rollout import MujocoRollout, state_layout

    model = mujoco.MjModel.from_xml_string(quadruped_mjcf())
    layout = state_layout(model)
    controller = Trot(layout)
    kernel = MujocoRollout(model, controller, nthread=nthread)
    initial = np.zeros(kernel.width)  # the full physics state, then the trot's memory (zero: phase 0, at rest)
    initial[:kernel.nstate] = set_down(model)
    world = np.tile(initial, (robots, 1))  # (M, width)
    qpos, qvel = layout["qpos"], layout["qvel"]
    command = np.zeros((robots, 2))
    log = {"t": [], "velocity": [], "command": []}
    fall_time = np.full(robots, np.nan)
    try:
        for k in range(round(seconds / controller.dt_s)):
            t = k * controller.dt_s
            command = targets(t, command)
            world = kernel.run(world, command[:, None])[:, 0]  # (M, width) one command later
            pose = world[:, qpos]  # (M, 19): trunk position, quaternion (w, x, y, z), joints
            down = is_fallen(pose)
            fall_time[down & np.isnan(fall_time)] = t + controller.dt_s
            log["t"].append(t + controller.dt_s)
            log["velocity"].append(heading_velocity(pose[:, :7], world[:, qvel][:, :6]))
            log["command"].append(command.copy())
    finally:
        kernel.close()
    return {"t": np.array(log["t"]), "velocity": np.array(log["velocity"]), "command": np.array(log["command"]),
            "fallen": ~np.isnan(fall_time), "fall_time_s": fall_time}
