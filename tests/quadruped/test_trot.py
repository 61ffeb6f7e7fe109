"""The Go1-class robot and its trot: kinematics against MuJoCo's, and walking that follows the command."""

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from safegil_data.quadruped.model import LEGS, hips, leg_fk, leg_ik, quadruped_mjcf  # noqa: E402
from safegil_data.quadruped.trot import simulate  # noqa: E402


def test_leg_ik_inverts_fk_and_fk_is_mujocos():
    rng = np.random.default_rng(0)
    q = np.stack((rng.uniform(-0.5, 0.5, 500), rng.uniform(0.2, 1.2, 500), rng.uniform(-2.5, -1.0, 500)), axis=1)
    for side in (1.0, -1.0):
        assert np.abs(leg_ik(leg_fk(q, side), side) - q).max() < 1e-9
    model = mujoco.MjModel.from_xml_string(quadruped_mjcf())
    data = mujoco.MjData(model)
    data.qpos[2], data.qpos[3] = 0.5, 1.0
    data.qpos[7:] = np.tile(q[0], 4)
    mujoco.mj_kinematics(model, data)
    for leg, (name, _, side) in enumerate(LEGS):
        foot = data.geom(f"{name}_foot").xpos - data.body("trunk").xpos
        assert np.abs(foot - (hips()[leg] + leg_fk(q[:1], side)[0])).max() < 1e-9


@pytest.mark.parametrize("command", [(0.5, 0.0), (1.0, 0.0), (0.0, 1.0), (-0.5, 0.0)])
def test_the_trot_follows_a_command_without_falling(command):
    def targets(t, previous):
        return np.array([command if t >= 0.5 else (0.0, 0.0)])

    log = simulate(targets, robots=1, seconds=4.0)
    assert not log["fallen"].any()
    steady = log["velocity"][log["t"] > 2.5, 0]  # (T, 2) after the rate-limited ramp and a settling second
    # generous: the open-loop trot has a known backward bias of about 0.2 m/s (docs/quadruped.md has the table)
    assert np.abs(steady.mean(axis=0) - np.array(command)).max() < 0.3


def test_random_command_switching_over_the_box_does_not_throw_it():
    from safegil_data.quadruped.trot import random_switching

    log = simulate(random_switching(np.random.default_rng(0), 8), robots=8, seconds=6.0)
    assert not log["fallen"].any()
    assert np.abs(log["command"]).max() > 0.9  # the commands did reach the box's corners
