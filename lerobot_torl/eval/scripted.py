"""The sim twin's scripted expert as a protocol actor (a sanity ceiling for the protocol; it reads the
privileged ``environment_state``, which no learned policy gets)."""

from __future__ import annotations

import numpy as np


class ScriptedExpertActor:
    name = "scripted expert"

    def __init__(self, task: str):
        from lerobot_torl.envs.expert import Imperfection, ScriptedExpert

        self.expert = ScriptedExpert(task, Imperfection.none())
        self._episode = 0

    def reset(self) -> None:
        self.expert.reset(seed=self._episode)
        self._episode += 1

    def act(self, observation, info) -> np.ndarray:
        return self.expert.act(observation)
