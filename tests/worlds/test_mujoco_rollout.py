"""The MuJoCo black box behind the adversary: the 6-DoF quadrotor rolled out by mujoco.rollout.

Oracles: an evaluation stepped in the world one command at a time equals one rollout of the whole horizon; B states
at once equal one at a time; a fixed seed gives the same d*; and where the geometry leaves no doubt, the full-order
adversary pushes the way the 4D model's does.
"""

import numpy as np
import pytest
import torch

pytest.importorskip("mujoco")

from safegil_data.mppi import MPPIAdversary, MPPIConfig  # noqa: E402
from safegil_data.registry import make_system  # noqa: E402
from safegil_data.scenes import Obstacle, Scene, SceneBatch  # noqa: E402
from safegil_data.worlds.mujoco_rollout import MujocoRollout  # noqa: E402

FAR = Scene((Obstacle(30.0, 30.0, 0.5),), name="far")
AHEAD = Scene((Obstacle(2.0, 2.5, 0.5),), name="ahead")


@pytest.fixture(scope="module")
def quadrotor():
    return make_system("quadrotor")


@pytest.fixture(scope="module")
def full(quadrotor):
    dynamics = quadrotor.adversary_dynamics()["mujoco"]()
    yield dynamics
    dynamics.rollout.close()


def test_evaluation_in_the_world_steps_exactly_as_one_rollout_of_the_whole_horizon(quadrotor, full):
    x = torch.tensor([[0.0, 2.5, 1.0, 0.0], [0.5, 1.0, 0.5, -0.3], [1.0, 4.0, 0.0, 0.8]])
    commands = (torch.rand(3, 12, 2, generator=torch.Generator().manual_seed(0)) - 0.5) * 0.3  # rad
    plant = quadrotor.evaluation_worlds()["mujoco"](FAR, 0)  # the world collection runs in, sensed by MuJoCo
    plant.reset(x.numpy())
    stepped, rows = x, torch.arange(3)
    trajectory = []
    for k in range(12):  # one command at a time, as evaluation runs it; rows 0 and 2 only after step 5
        rows = torch.tensor([0, 2]) if k == 6 else rows
        stepped = plant.step(stepped[[0, 2]] if k == 6 else stepped, commands[rows, k], rows)
        trajectory.append(stepped)
    plant.close()
    states = full.rollout.run(full.adversary_state(x).numpy(), commands.double().numpy())  # (3, 12, nstate)
    planar = torch.from_numpy(states[:, :, [1, 2, 8, 9]]).float()  # px, py, vx, vy of the free joint
    assert torch.equal(torch.stack(trajectory[:6], dim=1), planar[:, :6])
    assert torch.equal(torch.stack(trajectory[6:], dim=1), planar[[0, 2], 6:])  # a finished episode leaves the rest


def test_the_full_order_body_lags_the_4d_model_but_stays_close(quadrotor, full):
    x = torch.tensor([[0.0, 2.5, 1.0, 0.0]])
    commands = torch.full((1, 15, 2), 0.1)  # 1 s of a constant tilt
    model = quadrotor.rollout(x, commands)[:, 1:]  # (1, 15, 4)
    states = torch.from_numpy(full.rollout.run(full.adversary_state(x).numpy(), commands.double().numpy()))
    gap = (states[..., [1, 2, 8, 9]].float() - model).abs().amax()
    assert 0.005 < gap < 0.15  # the attitude loop's lag is real (not the same model) but small


def test_min_margin_along_batched_equals_one_state_at_a_time(quadrotor, full):
    x = torch.tensor([[0.5, 2.0, 1.0, 0.2], [1.0, 3.0, 0.8, -0.4], [0.0, 2.5, 1.2, 0.0]])
    scenes = SceneBatch.from_scenes([AHEAD, FAR, AHEAD])
    controls = (torch.rand(3, 6, 5, 2, generator=torch.Generator().manual_seed(1)) - 0.5) * 0.3
    together = full.min_margin_along(full.adversary_state(x), controls, scenes)  # (3, 6)
    alone = torch.cat([full.min_margin_along(full.adversary_state(x[i:i + 1]), controls[i:i + 1],
                                             scenes.index(slice(i, i + 1))) for i in range(3)])
    assert together.shape == (3, 6)
    assert torch.equal(together, alone)
    assert bool((together <= quadrotor.margin(x[:, None], scenes)).all())  # the current state is included


def test_a_fixed_seed_gives_the_same_disturbance_and_each_state_its_own_stream(full):
    adversary = MPPIAdversary(full, MPPIConfig(num_samples=24, horizon=6, top_k=4))
    x = full.adversary_state(torch.tensor([[1.0, 2.2, 1.0, 0.0], [0.8, 3.0, 1.0, 0.1]]))
    scenes = SceneBatch.from_scenes([AHEAD, AHEAD])

    def solve(states, rows, seeds):
        return adversary.solve(states, scenes.index(rows), 0.08,
                               generator=[torch.Generator().manual_seed(s) for s in seeds])

    first, again = solve(x, slice(0, 2), (3, 4)), solve(x, slice(0, 2), (3, 4))
    assert torch.equal(first.disturbance, again.disturbance) and torch.equal(first.sequence, again.sequence)
    alone = solve(x[1:], slice(1, 2), (4,))
    assert torch.equal(alone.sequence[0], first.sequence[1])


def test_heading_at_a_cylinder_both_adversaries_push_into_it(quadrotor, full):
    # Flying at +x just below a cylinder's center line: the worst push is up (+y: vy' = -g tan(roll), so a
    # negative roll) and forward (+x: positive pitch); the full-order world must find the same.
    x = torch.tensor([[1.0, 2.2, 1.0, 0.0]])
    scenes = SceneBatch.from_scenes([AHEAD])
    config = MPPIConfig(num_samples=200, horizon=15, top_k=20)
    gens = [torch.Generator().manual_seed(0)]
    model = MPPIAdversary(quadrotor, config).solve(x, scenes, 0.08, generator=gens).disturbance
    gens = [torch.Generator().manual_seed(0)]
    simulated = MPPIAdversary(full, config).solve(full.adversary_state(x), scenes, 0.08, generator=gens).disturbance
    assert torch.equal(torch.sign(model), torch.tensor([[-1.0, 1.0]]))
    assert torch.equal(torch.sign(simulated), torch.sign(model))


def test_a_controller_hold_that_does_not_divide_a_command_is_refused(full):
    class Odd:
        physics_steps_per_command, physics_steps_per_update, memory_size = 33, 2, 0

        def __call__(self, state, command, memory):  # pragma: no cover - never reached
            raise AssertionError

    with pytest.raises(Exception, match="must divide the 33 steps"):
        MujocoRollout(full.rollout.model, Odd(), nthread=0)


def test_compile_is_refused_for_a_simulator(full):
    with pytest.raises(Exception, match="is a simulator"):
        MPPIAdversary(full, MPPIConfig(num_samples=8, horizon=2, top_k=2), compile=True)


def test_controller_memory_is_part_of_the_world_state_the_samples_copy(full):
    """A controller with memory (here a filtered command, as the quadruped's rate limit): a world state copied
    mid-rollout, memory included, continues exactly as the rollout did; without the memory it does not."""
    from safegil_data.mujoco_quadrotor import cascade_thrusts

    class Filtered:
        physics_steps_per_command, physics_steps_per_update, memory_size = 33, 1, 2

        def __call__(self, state, command, memory):
            memory += 0.05 * (command - memory)  # (M, 2) in place
            return cascade_thrusts(state[:, 1:8], state[:, 8:14], memory)

    kernel = MujocoRollout(full.rollout.model, Filtered(), nthread=0)
    x = torch.tensor([[0.0, 2.5, 1.0, 0.0], [0.5, 1.0, 0.5, -0.3]])
    initial = np.concatenate((full.adversary_state(x).numpy(), np.zeros((2, 2))), axis=1)  # (2, nstate + 2)
    commands = np.random.default_rng(0).uniform(-0.15, 0.15, (2, 8, 2))
    whole = kernel.run(initial, commands)  # (2, 8, nstate + 2)
    assert whole.shape == (2, 8, kernel.nstate + 2) and np.abs(whole[:, -1, -2:]).max() > 0.01
    resumed = kernel.run(whole[:, 3], commands[:, 4:])
    assert np.array_equal(resumed, whole[:, 4:])
    forgetful = whole[:, 3].copy()
    forgetful[:, -2:] = 0.0
    assert not np.allclose(kernel.run(forgetful, commands[:, 4:])[:, :, 1:3], whole[:, 4:, 1:3], atol=1e-4)
