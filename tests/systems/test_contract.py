"""Contract tests over every registered system."""

import numpy as np
import pytest
import torch

from safegil_data.errors import SafegilError
from safegil_data.registry import make_system, system_names
from safegil_data.scenes import SceneBatch
from safegil_data.systems.base import System

SYSTEMS = system_names()


def random_states(system, batch, gen):
    """The system's own random states where it draws them (a legged robot's state is not any vector), else
    standard normal states with positions around the middle of a 10 m square."""
    try:
        rng = np.random.default_rng(int(torch.randint(2**31, (1,), generator=gen)))
        scene = system.sample_scene(rng)
        return torch.from_numpy(np.stack([system.sample_state(rng, scene) for _ in range(batch)]))
    except (AttributeError, NotImplementedError):  # no task (dubins) or no random states
        x = torch.randn(batch, system.nx, generator=gen)
        x[:, :2] = x[:, :2] * 2 + 5
        return x


def random_controls(system, shape, gen):
    u = torch.rand(*shape, system.nu, generator=gen)
    return system.u_low + (system.u_high - system.u_low) * u


@pytest.mark.parametrize("name", SYSTEMS)
def test_step_is_batched_in_the_state_dtype_and_equals_a_loop(name, gen):
    system = make_system(name)
    x, u = random_states(system, 6, gen), random_controls(system, (6,), gen)
    nxt = system.step(x, u)
    assert nxt.shape == (6, system.nx) and nxt.dtype == system.state_dtype and torch.isfinite(nxt).all()
    loop = torch.cat([system.step(x[i:i + 1], u[i:i + 1]) for i in range(6)])
    torch.testing.assert_close(nxt, loop)


@pytest.mark.parametrize("name", SYSTEMS)
def test_min_margin_along_equals_the_reference_loop(name, gen, four_cylinders):
    system = make_system(name)
    x0 = random_states(system, 4, gen)
    controls = random_controls(system, (4, 16, 8), gen)
    scenes = SceneBatch.from_scenes([four_cylinders]).expand(4)
    fast = system.min_margin_along(x0, controls, scenes)
    reference = System.min_margin_along(system, x0, controls, scenes)
    assert fast.shape == (4, 16)
    torch.testing.assert_close(fast, reference, atol=1e-4, rtol=0)


@pytest.mark.parametrize("name", SYSTEMS)
def test_rollout_matches_repeated_steps(name, gen):
    system = make_system(name)
    x0 = random_states(system, 3, gen)
    controls = random_controls(system, (3, 5), gen)
    states = system.rollout(x0, controls)
    assert states.shape == (3, 6, system.nx)
    x = x0
    for k in range(5):
        x = system.step(x, controls[:, k])
    torch.testing.assert_close(states[:, -1], x)


@pytest.mark.parametrize("name", SYSTEMS)
def test_names_and_bounds(name):
    system = make_system(name)
    assert len(system.state_names) == system.nx and len(system.control_names) == system.nu
    assert (system.u_low < system.u_high).all() and system.dt > 0
    assert torch.equal(system.clip_control(system.u_high + 1), system.u_high)


def test_unknown_system_lists_the_choices():
    with pytest.raises(SafegilError, match="unknown system 'car'; choose one of: ") as err:
        make_system("car")
    listed = str(err.value).split("choose one of: ")[1].split(", ")
    assert listed == system_names() and {"dubins", "quadrotor", "quadruped", "racecar", "unicycle"} <= set(listed)


TASK_SYSTEMS = system_names(tasks_only=True)


@pytest.mark.parametrize("name", TASK_SYSTEMS)
def test_every_evaluation_world_runs_in_a_registered_world_and_senses_as_the_system_observes(name):
    """Evaluation has no dynamics of its own: each --dynamics choice steps as its registered world does."""
    system = make_system(name)
    scene = system.track_scene() if system.track_bound else system.sample_scene(np.random.default_rng(0))
    starts = system.evaluation_starts(scene, 2)
    scenes, task = SceneBatch.from_scenes([scene] * 2), system.task_batch([scene] * 2)
    u = ((system.u_low + system.u_high) / 2).expand(2, -1)
    for dynamics, make_plant in system.evaluation_worlds().items():
        plant = make_plant(scene, 0)
        plant.reset(starts)
        x = torch.from_numpy(starts)
        try:
            nxt = plant.step(x, u, torch.arange(2))
            obs, margin = plant.sense(nxt, scenes, task.goals, torch.arange(2))
        finally:
            plant.close()
        assert nxt.shape == x.shape and nxt.dtype == x.dtype and torch.isfinite(nxt).all(), dynamics
        assert obs.shape == (2, system.n_obs) and margin.shape == (2,), dynamics
        if plant.world is system:  # the model: one of the system's own steps
            assert torch.equal(nxt, system.step(x, u)), dynamics
        else:  # the world that collection runs in under the same name, stepped from the same states
            registered = system.worlds()[system.mujoco_world]()
            try:
                expected = registered.project(registered.step(registered.lift(x), u)).to(x.dtype)
            finally:
                registered.close()
            assert torch.equal(nxt, expected), dynamics
