"""The MPC-SafeGIL adversary: sampling-based MPC (MPPI) for the worst-case disturbance (paper Sec. III-B).

The two-player game max_u min_d min_k l(x_k) with x' = f(x, u + d), |u| <= u_bar, |d| <= d_bar is reduced to
one player, w = u + d with |w| <= u_bar - d_bar (exact for control-affine dynamics, paper appendix). MPPI
maximizes J(w) = min_{k in t..t+H} l(x_k) over N sampled sequences, averages the top K with temperature
weights, and the sign of its first action gives the disturbance: d* = -d_bar * sign(w* - center).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Protocol

import torch

from safegil_data.errors import SafegilError
from safegil_data.scenes import SceneBatch
from safegil_data.systems.base import System


@dataclass(frozen=True)
class MPPIConfig:
    num_samples: int = 1000  # N sampled control sequences per state
    horizon: int = 20  # H control steps (H * dt seconds)
    top_k: int = 10  # K highest-J sequences averaged
    temperature: float = 0.05  # lambda, meters (J is a distance); smaller trusts the very best more
    noise_std: float = 1.0  # sampling std as a fraction of the |w| bound, per control dimension
    chunk_states: int = 0  # states per batched rollout; 0 = about 2**18 sample-steps on CPU, 2**26 on GPU

    def __post_init__(self) -> None:
        if self.num_samples < 1:
            raise SafegilError(f"num_samples N={self.num_samples} must be >= 1")
        if self.horizon < 1:
            raise SafegilError(f"horizon H={self.horizon} must be >= 1 step")
        if not 1 <= self.top_k <= self.num_samples:
            raise SafegilError(f"top_k K={self.top_k} must be in [1, N={self.num_samples}]")
        if not self.temperature > 0:
            raise SafegilError(f"temperature lambda={self.temperature} must be > 0")
        if not self.noise_std > 0:
            raise SafegilError(f"noise_std={self.noise_std} must be > 0 (fraction of the |w| bound)")
        if self.chunk_states < 0:
            raise SafegilError(f"chunk_states={self.chunk_states} must be >= 0 (0 = automatic)")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class AdversaryResult:
    disturbance: torch.Tensor  # (B, nu) d*, each entry in {-d_bar, 0, +d_bar}
    first_action: torch.Tensor  # (B, nu) w*, first action of the weighted sequence
    sequence: torch.Tensor  # (B, H, nu) weighted sequence; shift it for the next warm start
    best_value: torch.Tensor  # (B,) max over samples of J, meters


Generators = torch.Generator | Sequence[torch.Generator]


class RolloutModel(Protocol):
    """What the adversary rolls out: a System (its own model), or a black-box simulator (``worlds``)."""

    nx: int  # width of the state the samples start from
    nu: int
    control_names: tuple[str, ...]
    u_center: torch.Tensor  # (nu,)
    u_half_range: torch.Tensor  # (nu,)
    state_dtype: torch.dtype
    chunk_sample_steps: int | None  # sample-steps per chunk of states; None = the device's default

    def min_margin_along(self, x0: torch.Tensor, controls: torch.Tensor, scenes: SceneBatch) -> torch.Tensor:
        """x0 (B, nx), controls (B, N, H, nu) -> (B, N) min over k in {0..H} of l(x_k)."""


class MPPIKernel:
    """The one MPPI update: clipped samples around a mean, and their temperature-weighted average.

    Used by the adversary (top K of J, maximized), the expert's sampling MPC (every sample of -cost) and the
    safety filter's safest controller (the adversary with d_bar = 0). Options are settled here, so ``combine``
    has no branch on the caller.
    """

    def __init__(self, top_k: int | None, temperature: float, *, keep_mean_sample: bool = False) -> None:
        self.top_k = top_k  # None: weight every sample, in sample order
        self.temperature = temperature  # lambda, in the units of the value
        self.keep_mean_sample = keep_mean_sample  # sample 0 is the mean itself (no noise), never lost to sampling

    def sample(self, mean: torch.Tensor, noise: torch.Tensor, std: torch.Tensor, low: torch.Tensor,
               high: torch.Tensor) -> torch.Tensor:
        """mean (B, H, nu), standard noise (B, N, H, nu), std / low / high broadcastable to (B, N, H, nu)."""
        if self.keep_mean_sample:
            noise = noise.clone()
            noise[:, 0] = 0.0
        return torch.addcmul(mean[:, None], std, noise).clamp_(low, high)  # (B, N, H, nu), noise's memory layout

    def combine(self, controls: torch.Tensor, value: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """controls (B, N, H, nu), value (B, N) to maximize -> weighted sequence (B, H, nu), best value (B,)."""
        if self.top_k is None:
            best = value.amax(dim=1, keepdim=True)  # (B, 1)
            weights = torch.softmax((value - best) / self.temperature, dim=1)  # (B, N)
            return torch.einsum("bn,bnhu->bhu", weights, controls), best[:, 0]
        top_value, top_idx = torch.topk(value, self.top_k, dim=1)  # (B, K)
        weights = torch.softmax((top_value - top_value[:, :1]) / self.temperature, dim=1)  # (B, K)
        top = torch.gather(controls, 1, top_idx[:, :, None, None].expand(-1, -1, *controls.shape[2:]))  # (B, K, H, nu)
        return torch.einsum("bk,bkhu->bhu", weights, top), top_value[:, 0]


class MPPIAdversary:
    """Solves B states at once: one (B, N, H) batched rollout per call, no Python loop over states.

    The paper prints the weights as exp(-J / lambda) although J is maximized; here the top K are weighted by
    softmax(+J / lambda), so a safer sequence (higher J) counts more, consistent with maximizing J.

    Large batches run as chunks of ``chunk_states`` states, so that each (chunk, N, H) tensor stays in cache
    on a CPU; the chunk size is fixed by the config and the device, never by the batch size.

    ``compile=True`` runs the rollout through ``torch.compile`` (fused kernels, about 2x faster on a CPU,
    after a one-off compilation of tens of seconds): worth it for long runs, not for a few calls.
    """

    def __init__(self, system: System | RolloutModel, config: MPPIConfig, device: torch.device | str = "cpu", *,
                 compile: bool = False) -> None:
        self.system = system  # the rollout model: a System or a black-box simulator
        self.config = config
        self.device = torch.device(device)
        self.center = system.u_center.to(self.device)  # (nu,)
        self.half_range = system.u_half_range.to(self.device)  # (nu,)
        self.state_dtype = system.state_dtype
        # Sample-steps per chunk: cache-sized for a torch model on a CPU, unless the rollout model says otherwise.
        budget = system.chunk_sample_steps or (2**26 if self.device.type == "cuda" else 2**18)
        self.chunk = config.chunk_states or max(1, budget // (config.num_samples * config.horizon))
        if compile and not isinstance(system, System):
            raise SafegilError(f"compile=True compiles a torch model's rollout; {type(system).__name__} is a "
                               "simulator: use it without compile")
        self.kernel = MPPIKernel(config.top_k, config.temperature)
        self.compiled = compile
        self._values = torch.compile(self._sample_values, dynamic=False) if compile else self._sample_values

    def solve(self, x0: torch.Tensor, scenes: SceneBatch, d_bar: torch.Tensor | float, *,
              generator: Generators, warm_start: torch.Tensor | None = None) -> AdversaryResult:
        """x0 (B, nx); d_bar scalar, (nu,), (B,) or (B, nu); warm_start (B, H, nu) sampling mean or None.

        ``generator`` is one torch.Generator for the whole batch, or one per state (then each state's samples
        depend only on its own generator, whatever the batch around it).
        """
        x0, d_bar = self._validate(x0, d_bar)
        batch = x0.shape[0]
        scenes = scenes.to(self.device).expand(batch)
        per_state = not isinstance(generator, torch.Generator)
        if per_state and len(generator) != batch:
            raise SafegilError(f"got {len(generator)} generators for {batch} states; pass one or one per state")
        parts = []
        for lo in range(0, batch, self.chunk):
            hi = min(lo + self.chunk, batch)
            noise = self.sample_noise(hi - lo, generator[lo:hi] if per_state else generator)  # (b, N, H, nu)
            parts.append(self._solve_chunk(x0[lo:hi], scenes.index(slice(lo, hi)), d_bar[lo:hi], noise,
                                           None if warm_start is None else warm_start[lo:hi]))
        return _concat(parts)

    def sample_noise(self, batch: int, generator: Generators) -> torch.Tensor:
        """Standard normal noise (B, N, H, nu), drawn on the generator's device then moved.

        It is stored horizon-major, (B, H, N, nu) in memory, so that reductions over the horizon run over
        contiguous slabs of samples; the returned view has the logical (B, N, H, nu) order.
        """
        return standard_noise(batch, self.config.num_samples, self.config.horizon, self.system.nu, generator,
                              self.device)  # (B, N, H, nu)

    def solve_with_noise(self, x0: torch.Tensor, scenes: SceneBatch, d_bar: torch.Tensor | float,
                         noise: torch.Tensor, *, warm_start: torch.Tensor | None = None) -> AdversaryResult:
        """The deterministic core, given standard normal noise (B, N, H, nu)."""
        x0, d_bar = self._validate(x0, d_bar)
        scenes = scenes.to(self.device).expand(x0.shape[0])
        return self._solve_chunk(x0, scenes, d_bar, noise.to(self.device), warm_start)

    def _solve_chunk(self, x0: torch.Tensor, scenes: SceneBatch, d_bar: torch.Tensor, noise: torch.Tensor,
                     warm_start: torch.Tensor | None) -> AdversaryResult:
        cfg = self.config
        batch = x0.shape[0]
        if self.compiled and batch < self.chunk:
            # Compiled kernels have static shapes: pad a short chunk by repeating its last state, then slice.
            pad = torch.full((self.chunk,), batch - 1, device=x0.device)
            pad[:batch] = torch.arange(batch, device=x0.device)
            result = self._solve_chunk(x0[pad], SceneBatch(scenes.obstacles[pad], scenes.mask[pad]), d_bar[pad],
                                       noise.transpose(1, 2)[pad].transpose(1, 2),
                                       None if warm_start is None else warm_start[pad])
            return AdversaryResult(*(t[:batch] for t in (result.disturbance, result.first_action,
                                                         result.sequence, result.best_value)))
        bound = self.half_range - d_bar  # (B, nu) |w - center| bound
        mean = self.center.expand(batch, cfg.horizon, -1) if warm_start is None else warm_start.to(self.device)
        w, value = self._values(x0, noise, mean, bound, scenes)  # (B, N, H, nu), (B, N)
        sequence, best = self.kernel.combine(w, value)  # (B, H, nu), (B,)
        first = sequence[:, 0]  # (B, nu)
        disturbance = -d_bar * torch.sign(first - self.center)  # (B, nu)
        return AdversaryResult(disturbance, first, sequence, best)

    def _sample_values(self, x0: torch.Tensor, noise: torch.Tensor, mean: torch.Tensor, bound: torch.Tensor,
                       scenes: SceneBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """Clipped samples w = clamp(mean + std * noise) and their values J = min_k l(x_k)."""
        low = (self.center - bound)[:, None, None, :]  # (B, 1, 1, nu)
        high = (self.center + bound)[:, None, None, :]  # (B, 1, 1, nu)
        std = (self.config.noise_std * bound)[:, None, None, :]  # (B, 1, 1, nu)
        w = self.kernel.sample(mean, noise, std, low, high)  # (B, N, H, nu)
        return w, self.system.min_margin_along(x0, w, scenes)  # (B, N, H, nu), (B, N)

    def _validate(self, x0: torch.Tensor, d_bar: torch.Tensor | float) -> tuple[torch.Tensor, torch.Tensor]:
        nx, nu = self.system.nx, self.system.nu
        x0 = torch.as_tensor(x0, dtype=self.state_dtype, device=self.device)
        if x0.ndim != 2 or x0.shape[1] != nx:
            raise SafegilError(f"states must have shape (B, {nx}), got {tuple(x0.shape)}")
        if not bool(torch.isfinite(x0).all()):
            bad = torch.nonzero(~torch.isfinite(x0).all(dim=1))[0].item()
            raise SafegilError(f"state {bad} is not finite: {x0[bad].tolist()}")
        d_bar = torch.as_tensor(d_bar, dtype=torch.float32, device=self.device)
        batch = x0.shape[0]
        if d_bar.ndim == 1 and d_bar.shape[0] == batch == nu > 1:
            raise SafegilError(f"d_bar of shape ({batch},) is ambiguous when B == nu; pass (B, nu)")
        if d_bar.ndim == 1 and d_bar.shape[0] == batch:
            d_bar = d_bar[:, None]  # one bound per state, shared by every control dimension
        try:
            d_bar = torch.broadcast_to(d_bar, (batch, nu)).contiguous()  # (B, nu)
        except RuntimeError:
            raise SafegilError(f"d_bar of shape {tuple(d_bar.shape)} must be a scalar, (nu,), (B,) or (B, nu) "
                               f"with B={batch}, nu={nu}") from None
        if not bool(torch.isfinite(d_bar).all()) or bool((d_bar < 0).any()):
            raise SafegilError(f"d_bar must be finite and >= 0, got min {d_bar.min().item()}")
        over = d_bar >= self.half_range  # (B, nu)
        if bool(over.any()):
            b, i = torch.nonzero(over)[0].tolist()
            raise SafegilError(f"d_bar={d_bar[b, i].item():g} must be < u_bar={self.half_range[i].item():g} "
                               f"(half-range of {self.system.control_names[i]}); |w| <= u_bar - d_bar needs room")
        return x0, d_bar


def standard_noise(batch: int, samples: int, horizon: int, nu: int, generator: Generators,
                   device: torch.device) -> torch.Tensor:
    """Standard normal (B, N, H, nu) as a view of horizon-major (B, H, N, nu) memory; one generator for the
    batch, or one per state (each state's draws then depend on its own generator only)."""
    shape = (horizon, samples, nu)
    if isinstance(generator, torch.Generator):
        noise = torch.randn((batch, *shape), generator=generator, device=generator.device)  # (B, H, N, nu)
    else:
        if len(generator) != batch:
            raise SafegilError(f"got {len(generator)} generators for {batch} states; pass one or one per state")
        noise = torch.stack([torch.randn(shape, generator=g, device=g.device) for g in generator])
    return noise.to(device).transpose(1, 2)  # (B, N, H, nu) view


def _concat(parts: list[AdversaryResult]) -> AdversaryResult:
    if len(parts) == 1:
        return parts[0]
    return AdversaryResult(*(torch.cat([getattr(p, f) for p in parts]) for f in
                             ("disturbance", "first_action", "sequence", "best_value")))


def shift_warm_start(sequence: torch.Tensor) -> torch.Tensor:
    """Shift a solved sequence (B, H, nu) one step ahead, repeating its last action, as the next sampling mean."""
    return torch.cat((sequence[:, 1:], sequence[:, -1:]), dim=1)  # (B, H, nu)
