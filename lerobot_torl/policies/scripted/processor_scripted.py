"""Processors of ``torl_scripted``: nothing to normalise; rename (lerobot-eval overrides it), batch, device."""

from __future__ import annotations

from typing import Any

from lerobot_torl.policies.inference_only import make_passthrough_pre_post_processors

from .configuration_scripted import TorlScriptedConfig


def make_torl_scripted_pre_post_processors(
    config: TorlScriptedConfig, dataset_stats: dict | None = None, **kwargs: Any
):
    return make_passthrough_pre_post_processors(config.device)
