"""Experts come from a registry keyed by their config's type, not from checks on the system or the config."""

from dataclasses import dataclass

import pytest
import torch

from safegil_data.errors import SafegilError
from safegil_data.expert import SamplingMPCExpert, register_expert
from safegil_data.registry import make_system


@dataclass(frozen=True)
class HoldStillConfig:
    description = "holds the control center"


@register_expert(HoldStillConfig)
class HoldStill:
    def __init__(self, system, config, device="cpu"):
        self.system = system

    def initial_plan(self, batch):
        return torch.zeros(batch, 1, self.system.nu)

    def act(self, x, scenes, task, plan, generator=None):
        return self.system.u_center.expand(x.shape[0], -1), plan


def test_the_config_type_picks_the_expert_on_any_system():
    for name in ("quadrotor", "unicycle"):
        system = make_system(name)
        assert isinstance(system.make_expert(system.preset.expert), SamplingMPCExpert)
        expert = system.make_expert(HoldStillConfig())
        action, _ = expert.act(torch.zeros(3, system.nx), None, None, expert.initial_plan(3))
        assert torch.equal(action, system.u_center.expand(3, -1))
    racecar = make_system("racecar")
    assert type(racecar.make_expert(racecar.preset.expert)).__name__ == "PurePursuitExpert"


def test_an_unregistered_config_type_is_one_clear_error():
    @dataclass(frozen=True)
    class Nobody:
        pass

    with pytest.raises(SafegilError, match="no expert is registered for a Nobody; registered: .*ExpertConfig"):
        make_system("unicycle").make_expert(Nobody())
    with pytest.raises(KeyError, match="already registered for HoldStillConfig"):
        register_expert(HoldStillConfig)(SamplingMPCExpert)
