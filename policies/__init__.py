"""The lerobot policy plugin of safegil. Importing it registers ``--policy.type=safegil_mlp``."""

from safegil_data.dataset import quiet_lerobot

quiet_lerobot()

from policies.configuration_safegil_mlp import SafegilMLPConfig  # noqa: E402

__all__ = ["SafegilMLPConfig"]
