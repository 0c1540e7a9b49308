"""Processors of ``torl``: the parts normalise for themselves; here only rename, batch and device."""

from __future__ import annotations

from typing import Any

from lerobot_torl.policies.inference_only import make_passthrough_pre_post_processors

from .configuration_torl import TorlConfig


def make_torl_pre_post_processors(config: TorlConfig, dataset_stats: dict | None = None, **kwargs: Any):
    return make_passthrough_pre_post_processors(config.device)
