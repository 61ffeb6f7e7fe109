"""Pre/post processors of the MLP policy: lerobot's defaults (normalize inputs and actions with dataset stats)."""

from __future__ import annotations

from lerobot.processor import make_default_pre_post_processors


def make_safegil_mlp_pre_post_processors(config, dataset_stats=None):
    return make_default_pre_post_processors(config, dataset_stats)
