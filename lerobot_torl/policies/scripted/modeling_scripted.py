"""``TorlScriptedPolicy``: one ``ScriptedExpert`` per batch row, driven from LeRobot observation batches."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import OBS_ENV_STATE, OBS_STATE
from torch import Tensor

from lerobot_torl.data.schema import WRENCH
from lerobot_torl.envs.expert import Imperfection, ScriptedExpert
from lerobot_torl.envs.tasks import TASK_DESCRIPTIONS

from .configuration_scripted import TorlScriptedConfig

_TASK_OF_DESCRIPTION = {description: task for task, description in TASK_DESCRIPTIONS.items()}


class TorlScriptedPolicy(PreTrainedPolicy):
    config_class = TorlScriptedConfig
    name = "torl_scripted"

    def __init__(self, config: TorlScriptedConfig, **kwargs) -> None:
        super().__init__(config)
        config.validate_features()
        self.config = config
        # A buffer so the checkpoint has something to hold (the expert has no learned weights).
        self.register_buffer("episodes_started", torch.zeros((), dtype=torch.int64))
        self._experts: list[ScriptedExpert] = []

    def get_optim_params(self) -> list:
        return []

    def reset(self) -> None:
        for expert in self._experts:
            expert.reset(self.config.seed + int(self.episodes_started))
            self.episodes_started += 1

    def forward(self, batch: dict[str, Tensor], reduction: str = "mean"):
        raise NotImplementedError("torl_scripted is a scripted controller; there is nothing to train")

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        return self.select_action(batch).unsqueeze(1)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        for key in (OBS_STATE, WRENCH, OBS_ENV_STATE):
            if key not in batch:
                raise KeyError(f"torl_scripted needs '{key}' in the observation (got {sorted(batch)})")
        self._check_task(batch.get("task"))
        state = batch[OBS_STATE].detach().cpu().numpy()
        batch_size = state.shape[0]
        while len(self._experts) < batch_size:
            imperfection = Imperfection() if self.config.imperfect else Imperfection.none()
            self._experts.append(
                ScriptedExpert(
                    self.config.task, imperfection, seed=self.config.seed + int(self.episodes_started)
                )
            )
            self.episodes_started += 1
        wrench = batch[WRENCH].detach().cpu().numpy()
        env_state = batch[OBS_ENV_STATE].detach().cpu().numpy()
        actions = np.stack(
            [
                self._experts[i].act(
                    {"agent_pos": state[i], "wrench": wrench[i], "environment_state": env_state[i]}
                )
                for i in range(batch_size)
            ]
        )
        return torch.from_numpy(actions.astype(np.float32)).to(batch[OBS_STATE].device)

    def _check_task(self, descriptions) -> None:
        """One task's plan run in another task's scene scores 0 % without an error; lerobot-eval passes the env's
        task description as ``batch["task"]``, so a latch-box description names the env's task. Other prompts
        (a caller's own) are not checked."""
        if descriptions is None:
            return
        for description in [descriptions] if isinstance(descriptions, str) else descriptions:
            env_task = _TASK_OF_DESCRIPTION.get(description)
            if env_task is not None and env_task != self.config.task:
                raise ValueError(
                    f"torl_scripted was made for --policy.task={self.config.task} but the env runs the "
                    f"{env_task!r} task (--env.task={env_task}): give both the same task"
                )


def save_scripted_policy(directory: str | Path, task: str, imperfect: bool = False, seed: int = 0) -> Path:
    """Write a ``torl_scripted`` checkpoint (config, buffer, identity processors) for ``--policy.path``."""
    from lerobot_torl.policies.inference_only import save_inference_only_policy

    return save_inference_only_policy(
        TorlScriptedPolicy(TorlScriptedConfig(task=task, imperfect=imperfect, seed=seed)), directory
    )


__all__ = ["TorlScriptedPolicy", "save_scripted_policy"]
