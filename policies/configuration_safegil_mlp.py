"""The MLP behavior-cloning policy as a lerobot plugin: the config, registered with lerobot's policy registry."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.optim import AdamConfig, OptimizerConfig
from lerobot.utils.constants import ACTION, OBS_STATE

from safegil_data.mlp import ACTIVATIONS


@OptimizerConfig.register_subclass("safegil_adam")
@dataclass
class ForeachAdamConfig(AdamConfig):
    """lerobot's Adam preset run as torch's multi-tensor (``foreach``) Adam.

    On CPU torch picks the single-tensor Adam, a Python loop of about eight small operations per parameter, which
    for a small MLP is a visible part of a step. The multi-tensor Adam does the same arithmetic in the same order,
    a few operations over all parameters, so the weights are the same bit for bit (tested).
    """

    foreach: bool = True


@PreTrainedConfig.register_subclass("safegil_mlp")
@dataclass
class SafegilMLPConfig(PreTrainedConfig):
    """observation.state -> action. Default: the authors' Crazyflie network, 10 -> 64 -> 64 -> 64 -> 2, tanh.

    Only ``observation.state`` (the policy's sensors) is an input; the privileged
    ``observation.environment_state`` of safegil datasets is never fed to the network.
    """

    hidden_dims: list[int] = field(default_factory=lambda: [64, 64, 64])
    activation: str = "tanh"
    dropout: float = 0.0
    optimizer_lr: float = 1e-3
    optimizer_weight_decay: float = 0.0
    system: str = ""  # the safegil system the training data came from (checked at evaluation)
    normalization_mapping: dict[str, NormalizationMode] = field(default_factory=lambda: {
        "STATE": NormalizationMode.MEAN_STD, "ENV": NormalizationMode.MEAN_STD,
        "ACTION": NormalizationMode.MEAN_STD, "VISUAL": NormalizationMode.IDENTITY})

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"activation={self.activation!r} must be one of {', '.join(ACTIVATIONS)}")
        if not self.hidden_dims or min(self.hidden_dims) < 1:
            raise ValueError(f"hidden_dims={self.hidden_dims} must be one or more positive sizes")
        if not 0 <= self.dropout < 1:
            raise ValueError(f"dropout={self.dropout} must be in [0, 1)")

    @property
    def observation_delta_indices(self) -> None:
        return None

    @property
    def action_delta_indices(self) -> None:
        return None

    @property
    def reward_delta_indices(self) -> None:
        return None

    def get_optimizer_preset(self) -> ForeachAdamConfig:
        return ForeachAdamConfig(lr=self.optimizer_lr, weight_decay=self.optimizer_weight_decay)

    def get_scheduler_preset(self) -> None:
        return None

    def validate_features(self) -> None:
        if OBS_STATE not in self.input_features or ACTION not in self.output_features:
            raise ValueError(f"safegil_mlp needs '{OBS_STATE}' as input and '{ACTION}' as output; got inputs "
                             f"{sorted(self.input_features)} and outputs {sorted(self.output_features)}")
