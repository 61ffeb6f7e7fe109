import pytest
import torch
from lerobot.configs.types import FeatureType, PolicyFeature

import policies  # noqa: F401
from policies.configuration_safegil_mlp import SafegilMLPConfig
from policies.modeling_safegil_mlp import SafegilMLPPolicy


def make_policy(seed=0):
    torch.manual_seed(seed)
    config = SafegilMLPConfig(device="cpu", push_to_hub=False, system="quadrotor")
    config.input_features = {"observation.state": PolicyFeature(type=FeatureType.STATE, shape=(10,))}
    config.output_features = {"action": PolicyFeature(type=FeatureType.ACTION, shape=(2,))}
    return SafegilMLPPolicy(config)


def test_default_is_the_authors_onboard_network():
    policy = make_policy()
    linears = [m for m in policy.net if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [(10, 64), (64, 64), (64, 64), (64, 2)]
    assert sum(isinstance(m, torch.nn.Tanh) for m in policy.net) == 3


def test_save_and_reload_exactly(tmp_path):
    policy = make_policy()
    policy.save_pretrained(tmp_path)
    loaded = SafegilMLPPolicy.from_pretrained(tmp_path)
    for (k, a), (k2, b) in zip(policy.state_dict().items(), loaded.state_dict().items(), strict=True):
        assert k == k2 and torch.equal(a, b)
    x = torch.randn(7, 10)
    assert torch.equal(policy.select_action({"observation.state": x}), loaded.select_action({"observation.state": x}))
    assert loaded.config.system == "quadrotor" and loaded.config.hidden_dims == [64, 64, 64]


def test_forward_is_the_mse_loss():
    policy = make_policy()
    batch = {"observation.state": torch.randn(5, 10), "action": torch.randn(5, 2)}
    loss, info = policy.forward(batch)
    expected = ((policy.net(batch["observation.state"]) - batch["action"]) ** 2).mean()
    torch.testing.assert_close(loss, expected)
    assert info["mse"] == loss.item()


def test_bad_config_values():
    import pytest

    with pytest.raises(ValueError, match="activation='sigmoid'"):
        SafegilMLPConfig(activation="sigmoid")
    with pytest.raises(ValueError, match="hidden_dims"):
        SafegilMLPConfig(hidden_dims=[])


def test_an_observation_of_another_system_is_a_clear_error():
    import pytest

    policy = make_policy()
    with pytest.raises(ValueError, match=r"system 'quadrotor'\) reads 10 observation values; the environment gives 58"):
        policy.select_action({"observation.state": torch.zeros(2, 58)})


@pytest.mark.parametrize("weight_decay", [0.0, 0.01])
def test_the_foreach_adam_preset_steps_bit_identically_to_torchs_single_tensor_adam(weight_decay):
    from policies.configuration_safegil_mlp import ForeachAdamConfig

    def trained(make_optimizer):
        torch.manual_seed(0)
        net = torch.nn.Sequential(torch.nn.Linear(10, 32), torch.nn.Tanh(), torch.nn.Linear(32, 2))
        optimizer = make_optimizer(net.parameters())
        data = torch.Generator().manual_seed(1)
        for _ in range(30):
            x, y = torch.randn(64, 10, generator=data), torch.randn(64, 2, generator=data)
            torch.nn.functional.mse_loss(net(x), y).backward()
            optimizer.step()
            optimizer.zero_grad()
        return [p.detach().clone() for p in net.parameters()]

    preset = ForeachAdamConfig(lr=3e-3, weight_decay=weight_decay)
    loop = trained(lambda p: torch.optim.Adam(p, lr=3e-3, weight_decay=weight_decay, foreach=False))
    multi = trained(preset.build)
    assert preset.build([torch.nn.Parameter(torch.zeros(1))]).defaults["foreach"] is True
    assert all(torch.equal(a, b) for a, b in zip(loop, multi, strict=True))
    # the comparison can tell implementations apart: the fused Adam rounds differently
    assert not torch.equal(loop[0], trained(lambda p: torch.optim.Adam(p, lr=3e-3, weight_decay=weight_decay,
                                                                        fused=True))[0])
