"""The real robot as the online loop's ``ChunkEnv`` (``lerobot_torl.rl.interfaces``), human in the loop.

``execute`` runs one (K, 7) chunk of absolute joint/gripper targets at ``fps``; at every step the
teleoperator's ``is_intervention`` decides who commands the robot (the leader's action replaces the
chunk's while the human holds control). Success/failure/termination come from the teleop keys. Every
command passes the robot's safety layer, and the outcome reports what was actually sent.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

from lerobot_torl.data.schema import ACTION_NAMES

logger = logging.getLogger(__name__)


class PiperPikaChunkEnv:
    def __init__(self, robot, teleop, stage: str, fps: int = 20, max_episode_steps: int = 600, connect: bool = True):
        self.robot = robot
        self.teleop = teleop
        self.stage = stage
        self.fps = fps
        self.max_episode_steps = max_episode_steps
        self.steps = 0
        if connect:
            if not teleop.is_connected:
                teleop.connect()
            if not robot.is_connected:
                robot.connect()

    def _events(self) -> dict[str, bool]:
        return {getattr(k, "value", k): bool(v) for k, v in self.teleop.get_teleop_events().items()}

    def reset(self, seed: int | None = None) -> dict[str, Any]:
        """The human sets the scene up (the arm follows the leader while in control); starts when they hand
        control back to the policy, or at once when they are not holding it."""
        self.steps = 0
        period = 1.0 / self.fps
        while self._events().get("is_intervention", False):
            tick = time.perf_counter()
            self.robot.send_action(self.teleop.get_action())
            time.sleep(max(0.0, period - (time.perf_counter() - tick)))
        return self.robot.get_observation()

    def execute(self, chunk: np.ndarray, *, allow_intervention: bool = True):
        from lerobot_torl.rl.interfaces import ChunkOutcome

        chunk = np.asarray(chunk, dtype=np.float64)
        if chunk.ndim != 2 or chunk.shape[1] != len(ACTION_NAMES):
            raise ValueError(f"chunk must be (K, {len(ACTION_NAMES)}) absolute {list(ACTION_NAMES)}, got {chunk.shape}")
        period = 1.0 / self.fps
        executed, is_human, rewards = [], [], []
        terminated = success = truncated = False
        obs = None
        for target in chunk:
            tick = time.perf_counter()
            events = self._events()
            human = allow_intervention and events.get("is_intervention", False)
            command = self.teleop.get_action() if human else dict(zip(ACTION_NAMES, target.tolist(), strict=True))
            sent = self.robot.send_action(command)
            executed.append([sent[k] for k in ACTION_NAMES])
            is_human.append(1.0 if human else 0.0)
            success = bool(events.get("success", False))
            rewards.append(1.0 if success else 0.0)
            self.steps += 1
            time.sleep(max(0.0, period - (time.perf_counter() - tick)))
            obs = self.robot.get_observation()
            if events.get("terminate_episode", False) or events.get("failure", False):
                terminated = True
                break
            if self.steps >= self.max_episode_steps:
                truncated = True
                break
        info = {"guard_active": self.robot.driver.guard_active, "refused_stale_steps": self.robot.driver.refused_stale_steps}
        return obs, ChunkOutcome(
            executed=np.asarray(executed, dtype=np.float32),
            is_human=np.asarray(is_human, dtype=np.float32),
            rewards=np.asarray(rewards, dtype=np.float32),
            terminated=terminated,
            truncated=truncated,
            success=success,
            info=info,
        )

    def close(self) -> None:
        self.robot.disconnect()
        self.teleop.disconnect()
