"""What the protocol runs: anything with ``reset()`` and ``act(observation, info) -> (7,) action``.

``LeRobotPolicyActor`` drives a LeRobot checkpoint exactly as ``lerobot-eval`` does (LeRobot's
``preprocess_observation``, the checkpoint's own pre/post-processors, ``select_action``), one env at a time.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol

import numpy as np


class RolloutActor(Protocol):
    """Anything that picks the env action in a protocol rollout (a LeRobot policy, the scripted expert); not the
    Stage II refiner's actor network (``rl.refiner.networks.Actor``)."""

    name: str

    def reset(self) -> None: ...

    def act(self, observation: dict[str, Any], info: dict[str, Any]) -> np.ndarray: ...


class LeRobotPolicyActor:
    """A LeRobot policy checkpoint (``pretrained_model`` dir or Hub id) as a protocol actor."""

    def __init__(self, path: str | Path, task_description: str, device: str = "cpu", name: str | None = None):
        """``task_description`` is the prompt, exactly as lerobot-eval takes it from the env
        (``env.task_description``, the dataset's task string), not the env's task id."""
        from lerobot.configs.policies import PreTrainedConfig
        from lerobot.policies.factory import get_policy_class, make_pre_post_processors

        import lerobot_policy_torl  # noqa: F401 - registers our policy types and processor steps

        self.path = str(path)
        self.task_description = task_description
        self.name = name or Path(self.path).parent.parent.name
        config = PreTrainedConfig.from_pretrained(self.path)
        config.device = device
        self.policy = get_policy_class(config.type).from_pretrained(self.path, config=config)
        self.policy.eval()
        self.preprocessor, self.postprocessor = make_pre_post_processors(
            config, pretrained_path=self.path, preprocessor_overrides={"device_processor": {"device": device}}
        )

    def reset(self) -> None:
        self.policy.reset()
        self.preprocessor.reset()
        self.postprocessor.reset()

    def act(self, observation: dict[str, Any], info: dict[str, Any]) -> np.ndarray:
        import torch
        from lerobot.envs.utils import preprocess_observation

        batch = preprocess_observation(observation)
        batch["task"] = [self.task_description]
        batch = self.preprocessor(batch)
        with torch.inference_mode():
            action = self.policy.select_action(batch)
        action = self.postprocessor(action)
        return action.detach().cpu().numpy().reshape(-1)
