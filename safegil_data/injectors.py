"""Disturbance injectors by name: what is added to the expert's action while demonstrating.

Every injector returns the disturbance it applied and the bound it used, per episode. Random draws come from
each episode's own generator, so an episode's data never depends on which episodes share its batch.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence

import torch

from safegil_data.errors import SafegilError
from safegil_data.methods import MethodInfo, register_method
from safegil_data.mppi import MPPIAdversary, MPPIConfig, RolloutModel, shift_warm_start
from safegil_data.scenes import SceneBatch
from safegil_data.systems.base import System, WorldState

_INJECTORS: dict[str, type[Injector]] = {}


def register_injector(name: str, *, label: str, description: str, order: int):
    """Register an injector class under ``name``, with how reports and dataset cards call it."""

    def add(cls):
        cls.name = name
        _INJECTORS[name] = cls
        register_method(MethodInfo(name, label, description, order))
        return cls

    return add


def injector_names() -> list[str]:
    return sorted(_INJECTORS)


class Injector(ABC):
    name: str
    uses_adversary = False  # takes the MPPI adversary's options (mppi=..., compile=..., dynamics=...)

    def __init__(self, system: System, d_bar_max: torch.Tensor, device: torch.device | str = "cpu") -> None:
        self.system = system
        self.device = torch.device(device)
        self.d_bar_max = d_bar_max.to(self.device)  # (nu,) absolute bound per control dimension

    def initial_state(self, batch: int) -> torch.Tensor | None:
        """Per-episode memory carried between steps (a warm start), indexed like the batch."""
        return None

    @abstractmethod
    def disturb(self, x: torch.Tensor, scenes: SceneBatch, generators: Sequence[torch.Generator],
                state: torch.Tensor | None, world: WorldState | None = None
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """x (B, nx) -> disturbance (B, nu), bound used (B, nu), next state. ``world``: the simulator's own state
        when the episodes run in one (an adversary on that simulator starts its samples from it)."""

    def _uniform(self, generators: Sequence[torch.Generator], width: int) -> torch.Tensor:
        """(B, width) U(0, 1) draws, one row from each episode's generator."""
        return torch.stack([torch.rand(width, generator=g) for g in generators]).to(self.device)


@register_injector("none", label="BC", order=1,
                   description="vanilla expert demonstrations (behavior-cloning baseline)")
class NoInjector(Injector):
    """Vanilla behavior-cloning data: the expert's own actions."""

    def disturb(self, x, scenes, generators, state, world=None):
        zeros = torch.zeros(x.shape[0], self.system.nu, device=self.device)  # (B, nu)
        return zeros, zeros, state


@register_injector("uniform", label="Uniform", order=4,
                   description="expert demonstrations with uniform action noise, U(-d_bar_max, d_bar_max)")
class UniformInjector(Injector):
    """d ~ U(-d_bar_max, d_bar_max) per dimension and step."""

    def disturb(self, x, scenes, generators, state, world=None):
        u = self._uniform(generators, self.system.nu)  # (B, nu)
        bound = self.d_bar_max.expand(x.shape[0], -1)  # (B, nu)
        return (2 * u - 1) * bound, bound, state


@register_injector("gaussian", label="Gaussian", order=3,
                   description="expert demonstrations with Gaussian action noise, N(0, (d_bar_max/2)^2) clipped to "
                               "+-d_bar_max")
class GaussianInjector(Injector):
    """d ~ N(0, (d_bar_max / 2)^2) per dimension and step, clipped to +-d_bar_max."""

    std_fraction = 0.5

    def disturb(self, x, scenes, generators, state, world=None):
        z = torch.stack([torch.randn(self.system.nu, generator=g) for g in generators]).to(self.device)  # (B, nu)
        bound = self.d_bar_max.expand(x.shape[0], -1)  # (B, nu)
        return torch.maximum(torch.minimum(z * self.std_fraction * bound, bound), -bound), bound, state


@register_injector("mpc-safegil", label="MPC-SafeGIL", order=2,
                   description="MPC-SafeGIL: expert demonstrations under the MPPI adversarial disturbance")
class MPCSafeGILInjector(Injector):
    """The paper's adversary: d_bar ~ U(0, d_bar_max) per step, then d* from MPPI (warm-started per episode)."""

    uses_adversary = True

    def __init__(self, system, d_bar_max, device="cpu", *, mppi: MPPIConfig, compile: bool = False,
                 dynamics: Callable[[], RolloutModel] | None = None) -> None:
        super().__init__(system, d_bar_max, device)
        self.dynamics = system if dynamics is None else dynamics()  # what the N samples are rolled out through
        self.adversary = MPPIAdversary(self.dynamics, mppi, device=device, compile=compile)

    def disturb(self, x, scenes, generators, state, world=None):
        fraction = self._uniform(generators, 1)  # (B, 1) one draw per episode and step
        d_bar = fraction * self.d_bar_max  # (B, nu)
        result = self.adversary.solve(self.dynamics.adversary_state(x, world), scenes, d_bar,
                                      generator=list(generators), warm_start=state)
        return result.disturbance, d_bar, shift_warm_start(result.sequence)


def make_injector(name: str, system: System, d_bar_max: torch.Tensor, device="cpu", **options) -> Injector:
    if name not in _INJECTORS:
        raise SafegilError(f"unknown method {name!r}; choose one of: {', '.join(injector_names())}")
    cls = _INJECTORS[name]
    return cls(system, d_bar_max, device, **(options if cls.uses_adversary else {}))


def injector_class(name: str) -> type[Injector] | None:
    return _INJECTORS.get(name)
