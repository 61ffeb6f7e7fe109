import math

import pytest
import torch

from safegil_data.errors import SafegilError
from safegil_data.mppi import MPPIAdversary, MPPIConfig, shift_warm_start
from safegil_data.registry import make_system
from safegil_data.scenes import Obstacle, Scene, SceneBatch
from safegil_data.systems.base import System

SMALL = MPPIConfig(num_samples=128, horizon=12, top_k=8)


class WallLine(System):
    """1-D point x' = x + dt * u with a wall at x = 0 and asymmetric bounds u in [-1, 3] (center 1)."""

    name = "wall_line"
    state_names = ("x_m",)
    control_names = ("u_m_s",)
    dt = 0.1

    def __init__(self):
        super().__init__(torch.tensor([-1.0]), torch.tensor([3.0]))

    def step(self, x, u):
        return x + self.dt * u

    def margin(self, x, scenes):
        return x[..., 0]


def random_states(batch, gen):
    return torch.rand(batch, 3, generator=gen) * torch.tensor([10.0, 10.0, 2 * math.pi]) - torch.tensor(
        [0.0, 0.0, math.pi])


def test_batched_solve_equals_a_loop_over_states(four_cylinders):
    car = make_system("dubins")
    adversary = MPPIAdversary(car, SMALL)
    x0 = random_states(9, torch.Generator().manual_seed(1))
    d_bar = torch.linspace(0.1, 0.6, 9)  # one bound per state, as collection samples it
    scenes = SceneBatch.from_scenes([four_cylinders])

    def generators():
        return [torch.Generator().manual_seed(100 + i) for i in range(9)]

    batched = adversary.solve(x0, scenes, d_bar, generator=generators())
    for i, g in enumerate(generators()):
        alone = adversary.solve(x0[i:i + 1], scenes, d_bar[i:i + 1], generator=[g])
        torch.testing.assert_close(batched.sequence[i:i + 1], alone.sequence)
        torch.testing.assert_close(batched.disturbance[i:i + 1], alone.disturbance)


def test_chunked_solve_equals_one_chunk(four_cylinders):
    car = make_system("dubins")
    x0 = random_states(10, torch.Generator().manual_seed(2))
    scenes = SceneBatch.from_scenes([four_cylinders])
    noise = MPPIAdversary(car, SMALL).sample_noise(10, torch.Generator().manual_seed(3))
    one = MPPIAdversary(car, SMALL).solve_with_noise(x0, scenes, 0.5, noise)
    gens = [torch.Generator().manual_seed(3 + i) for i in range(10)]
    chunked = MPPIAdversary(car, MPPIConfig(128, 12, 8, chunk_states=3)).solve(x0, scenes, 0.5, generator=gens)
    whole = MPPIAdversary(car, SMALL).solve(x0, scenes, 0.5,
                                            generator=[torch.Generator().manual_seed(3 + i) for i in range(10)])
    torch.testing.assert_close(chunked.sequence, whole.sequence)
    # the noise one generator draws is exactly what solve() uses with that generator
    single = MPPIAdversary(car, SMALL).solve(x0, scenes, 0.5, generator=torch.Generator().manual_seed(3))
    torch.testing.assert_close(one.sequence, single.sequence, rtol=0, atol=0)
    assert not torch.equal(one.sequence, whole.sequence)  # per-state generators draw other noise


def test_same_seed_same_disturbance_other_seed_differs(four_cylinders):
    car = make_system("dubins")
    adversary = MPPIAdversary(car, SMALL)
    x0 = random_states(64, torch.Generator().manual_seed(4))
    scenes = SceneBatch.from_scenes([four_cylinders])
    a = adversary.solve(x0, scenes, 0.5, generator=torch.Generator().manual_seed(7))
    b = adversary.solve(x0, scenes, 0.5, generator=torch.Generator().manual_seed(7))
    c = adversary.solve(x0, scenes, 0.5, generator=torch.Generator().manual_seed(8))
    assert torch.equal(a.sequence, b.sequence) and torch.equal(a.disturbance, b.disturbance)
    assert not torch.equal(a.sequence, c.sequence)


def test_disturbance_is_bang_bang_and_samples_respect_the_reduced_bound(four_cylinders, gen):
    car = make_system("dubins")
    adversary = MPPIAdversary(car, SMALL)
    x0 = random_states(32, gen)
    result = adversary.solve(x0, SceneBatch.from_scenes([four_cylinders]), 0.3, generator=gen)
    allowed = torch.tensor([-0.3, 0.0, 0.3])
    assert torch.isin(result.disturbance, allowed).all()
    assert result.sequence.abs().max() <= 1.0 - 0.3 + 1e-6  # |w| <= u_bar - d_bar
    # d* opposes the sign of w*
    nonzero = result.first_action != 0
    assert (torch.sign(result.disturbance[nonzero]) == -torch.sign(result.first_action[nonzero])).all()


def test_adversary_pushes_toward_the_obstacle():
    """Heading east with a cylinder just left of the path: turning right is safer, so w* < 0 and d* = +d_bar."""
    car = make_system("dubins")
    scenes = SceneBatch.from_scenes([Scene((Obstacle(2.0, 0.9, 0.5),))])
    x0 = torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    x0[1, 1] = 1.8  # mirrored: cylinder just right of the path
    result = MPPIAdversary(car, MPPIConfig(500, 20, 10)).solve(x0, scenes, 0.5,
                                                              generator=torch.Generator().manual_seed(0))
    assert result.first_action[0, 0] < 0 and result.disturbance[0, 0] == 0.5
    assert result.first_action[1, 0] > 0 and result.disturbance[1, 0] == -0.5


def test_asymmetric_bounds_use_center_and_half_range():
    line = WallLine()
    adversary = MPPIAdversary(line, MPPIConfig(256, 10, 16))
    x0 = torch.tensor([[0.5]])
    result = adversary.solve(x0, SceneBatch.from_scenes([Scene(())]), 0.5,
                             generator=torch.Generator().manual_seed(0))
    # w in [center - (2 - 0.5), center + (2 - 0.5)] = [-0.5, 2.5]; moving away from the wall is safest.
    assert result.sequence.min() >= -0.5 - 1e-6 and result.sequence.max() <= 2.5 + 1e-6
    assert result.first_action[0, 0] > 1.0  # above the center
    assert result.disturbance[0, 0] == -0.5  # the adversary pushes toward the wall


def test_higher_value_sequences_get_more_weight():
    """With K = N the result is a weighted average; a low temperature makes it follow the best sample."""
    line = WallLine()
    scenes = SceneBatch.from_scenes([Scene(())])
    x0 = torch.tensor([[1.0]])
    hot = MPPIAdversary(line, MPPIConfig(64, 5, 64, temperature=1e3)).solve(
        x0, scenes, 0.0, generator=torch.Generator().manual_seed(0))
    cold = MPPIAdversary(line, MPPIConfig(64, 5, 64, temperature=1e-4)).solve(
        x0, scenes, 0.0, generator=torch.Generator().manual_seed(0))
    assert cold.first_action[0, 0] > hot.first_action[0, 0]
    assert (cold.sequence - hot.sequence).abs().max() > 0.05  # the temperature changes the weighted sequence


def test_only_the_top_k_samples_shape_the_result():
    """N = 8, K = 2 on the wall line: samples 0 and 1 move away from the wall (the highest J), the rest toward it.
    A hot temperature weighs every sample it averages almost alike, so with K = N the others would count; with
    K = 2, pushing them even faster changes nothing, while changing a top sample does."""
    line = WallLine()
    scenes = SceneBatch.from_scenes([Scene(())])
    x0 = torch.tensor([[1.0]])
    adversary = MPPIAdversary(line, MPPIConfig(8, 3, 2, temperature=10.0))
    noise = torch.full((1, 8, 3, 1), -0.6)  # w = 1 + 2 * noise: -0.2 m/s, toward the wall
    noise[0, :2] = torch.tensor([-0.1, -0.2])[:, None, None]  # w = 0.8 and 0.6 m/s: away from it, J = x0
    base = adversary.solve_with_noise(x0, scenes, 0.0, noise)
    faster = noise.clone()
    faster[0, 2:] = -0.9  # w = -0.8 m/s
    assert torch.equal(adversary.solve_with_noise(x0, scenes, 0.0, faster).sequence, base.sequence)
    other_top = noise.clone()
    other_top[0, 1] = -0.05
    assert not torch.equal(adversary.solve_with_noise(x0, scenes, 0.0, other_top).sequence, base.sequence)
    every = MPPIAdversary(line, MPPIConfig(8, 3, 8, temperature=10.0))  # the control: K = N sees the change
    assert not torch.equal(every.solve_with_noise(x0, scenes, 0.0, faster).sequence,
                           every.solve_with_noise(x0, scenes, 0.0, noise).sequence)


def test_warm_start_shifts_the_sampling_mean(four_cylinders):
    seq = torch.arange(6.0).reshape(1, 6, 1)
    assert shift_warm_start(seq).flatten().tolist() == [1.0, 2.0, 3.0, 4.0, 5.0, 5.0]
    car = make_system("dubins")
    adversary = MPPIAdversary(car, MPPIConfig(16, 6, 4, noise_std=1e-3))
    x0 = torch.tensor([[5.0, 5.0, 0.0]])
    mean = torch.full((1, 6, 1), 0.25)
    result = adversary.solve(x0, SceneBatch.from_scenes([four_cylinders]), 0.5, generator=torch.Generator(),
                             warm_start=mean)
    torch.testing.assert_close(result.sequence, mean, atol=1e-2, rtol=0)


@pytest.mark.parametrize(("kwargs", "fragment"), [
    ({"num_samples": 10, "top_k": 11}, "top_k K=11 must be in [1, N=10]"),
    ({"horizon": 0}, "horizon H=0 must be >= 1"),
    ({"num_samples": 0}, "num_samples N=0"),
    ({"temperature": 0.0}, "temperature"),
])
def test_bad_configs(kwargs, fragment):
    with pytest.raises(SafegilError, match=fragment.replace("[", r"\[").replace("]", r"\]")):
        MPPIConfig(**kwargs)


@pytest.mark.parametrize(("x0", "d_bar", "fragment"), [
    ([[0.0, 0.0, 0.0]], 1.0, "d_bar=1 must be < u_bar=1"),
    ([[0.0, 0.0, 0.0]], 1.5, "d_bar=1.5 must be < u_bar=1"),
    ([[0.0, 0.0, 0.0]], -0.1, "d_bar must be finite and >= 0"),
    ([[0.0, float("nan"), 0.0]], 0.5, "state 0 is not finite"),
    ([[0.0, 0.0]], 0.5, r"states must have shape \(B, 3\)"),
    ([[0.0, 0.0, 0.0]] * 2, [0.1, 0.2, 0.3], "d_bar of shape"),
])
def test_bad_inputs_give_clear_errors(four_cylinders, x0, d_bar, fragment):
    adversary = MPPIAdversary(make_system("dubins"), SMALL)
    with pytest.raises(SafegilError, match=fragment):
        adversary.solve(torch.tensor(x0), SceneBatch.from_scenes([four_cylinders]), d_bar,
                        generator=torch.Generator())


def test_wrong_number_of_generators(four_cylinders):
    adversary = MPPIAdversary(make_system("dubins"), SMALL)
    with pytest.raises(SafegilError, match="got 1 generators for 2 states"):
        adversary.solve(torch.zeros(2, 3), SceneBatch.from_scenes([four_cylinders]), 0.5,
                        generator=[torch.Generator()])


def test_the_one_kernel_every_sample_or_top_k_and_the_kept_mean():
    """The expert (every sample, sample 0 = the mean) and the adversary (top K) share MPPIKernel."""
    from safegil_data.mppi import MPPIKernel

    gen = torch.Generator().manual_seed(0)
    mean = torch.rand(3, 4, 2, generator=gen) - 0.5  # (B, H, nu)
    noise = torch.randn(3, 16, 4, 2, generator=gen)  # (B, N, H, nu)
    low, high = torch.tensor([-0.4, -0.4]), torch.tensor([0.4, 0.4])
    kept = MPPIKernel(None, 0.1, keep_mean_sample=True).sample(mean, noise, torch.tensor([0.3, 0.3]), low, high)
    assert torch.equal(kept[:, 0], mean.clamp(low, high)) and bool((kept.abs() <= 0.4).all())
    assert not torch.equal(kept[:, 1], mean.clamp(low, high))
    value = torch.randn(3, 16, generator=gen)  # (B, N)
    every, best = MPPIKernel(None, 0.1).combine(kept, value)
    top_all, best_k = MPPIKernel(16, 0.1).combine(kept, value)
    assert torch.allclose(every, top_all, atol=1e-6) and torch.equal(best, best_k)  # K = N: same up to sum order
    cold, _ = MPPIKernel(3, 1e-6).combine(kept, value)  # a cold temperature keeps only the best sample
    assert torch.allclose(cold, kept[torch.arange(3), value.argmax(dim=1)])
