"""The MLP behavior-cloning policy: lerobot's PreTrainedPolicy contract (forward -> loss, select_action)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION, OBS_STATE
from torch import nn

from policies.configuration_safegil_mlp import SafegilMLPConfig

_ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU, "gelu": nn.GELU, "elu": nn.ELU}


class SafegilMLPPolicy(PreTrainedPolicy):
    config_class = SafegilMLPConfig
    name = "safegil_mlp"

    def __init__(self, config: SafegilMLPConfig, **kwargs) -> None:
        super().__init__(config)
        config.validate_features()
        self.config = config
        width = config.input_features[OBS_STATE].shape[0]
        layers: list[nn.Module] = []
        for hidden in config.hidden_dims:
            layers += [nn.Linear(width, hidden), _ACTIVATIONS[config.activation]()]
            if config.dropout:
                layers.append(nn.Dropout(config.dropout))
            width = hidden
        layers.append(nn.Linear(width, config.output_features[ACTION].shape[0]))
        self.net = nn.Sequential(*layers)

    def get_optim_params(self):
        return self.parameters()

    def reset(self) -> None:
        """Stateless: nothing to reset between episodes."""

    def forward(self, batch: dict[str, torch.Tensor], reduction: str = "mean"):
        """Mean squared error on normalized actions (the preprocessor normalized the batch)."""
        loss = F.mse_loss(self.net(batch[OBS_STATE]), batch[ACTION], reduction="none").mean(-1)  # (B,)
        if reduction == "none":
            return loss, {}
        mean = loss.mean()
        return mean, {"mse": mean.item()}

    def _observation(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        obs = batch[OBS_STATE]
        width = self.config.input_features[OBS_STATE].shape[0]
        if obs.shape[-1] != width:  # e.g. lerobot-eval of a quadrotor checkpoint in the ground robot's env
            trained = f" (trained on system {self.config.system!r})" if self.config.system else ""
            raise ValueError(f"this safegil_mlp checkpoint{trained} reads {width} observation values; the "
                             f"environment gives {obs.shape[-1]}: evaluate it in its own system's env")
        return obs

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, torch.Tensor], **kwargs) -> torch.Tensor:
        return self.net(self._observation(batch)).unsqueeze(1)  # (B, 1, A)

    @torch.no_grad()
    def select_action(self, batch: dict[str, torch.Tensor], **kwargs) -> torch.Tensor:
        return self.net(self._observation(batch))  # (B, A), normalized; the postprocessor unnormalizes
