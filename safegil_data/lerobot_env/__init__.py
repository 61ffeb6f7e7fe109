"""lerobot env plugin package: ``--env.discover_packages_path=safegil_data.lerobot_env --env.type=safegil``.

Importing it also registers the ``safegil_mlp`` policy, so lerobot-eval can load safegil checkpoints by path.
"""

import policies  # noqa: F401
from safegil_data.gym_env import SafegilEnvConfig, SafegilNavEnv

__all__ = ["SafegilEnvConfig", "SafegilNavEnv"]
