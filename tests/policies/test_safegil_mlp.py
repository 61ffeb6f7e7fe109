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
