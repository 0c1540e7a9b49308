"""MuJoCo sim twin of the latch-box benchmark (Piper arm, Pika-like gripper, tactile fingertips).

Importing this package registers the gymnasium ids ``lerobot_torl/LatchBox-<Task>-v0`` (Task in CoffeeCup,
Latch, Egg, FullTask). Pieces: ``model`` (MjSpec rig and scene), ``physics`` (control step, latch detent,
contact bookkeeping), ``sensing`` (taxels, pad wrench, sensor realism), ``tasks`` (resets, randomisation,
success/failure detectors), ``latchbox_env`` (gymnasium wrapper), ``expert`` / ``supervisor`` (scripted
controllers), ``configuration_latchbox`` (LeRobot EnvConfig; imports lerobot lazily, not from here).
No torch or lerobot import happens here.
"""

from __future__ import annotations

import gymnasium as gym

from lerobot_torl.envs.latchbox_env import EPISODE_STEPS, LatchBoxEnv

GYM_NAMESPACE = "lerobot_torl"
TASK_IDS = {"coffee_cup": "LatchBox-CoffeeCup-v0", "latch": "LatchBox-Latch-v0", "egg": "LatchBox-Egg-v0",
            "full_task": "LatchBox-FullTask-v0"}


def gym_id(task: str) -> str:
    if task not in TASK_IDS:
        raise ValueError(f"unknown latch-box task {task!r}; expected one of {list(TASK_IDS)}")
    return f"{GYM_NAMESPACE}/{TASK_IDS[task]}"


for _task, _name in TASK_IDS.items():
    if gym_id(_task) not in gym.registry:
        gym.register(id=gym_id(_task), entry_point="lerobot_torl.envs.latchbox_env:LatchBoxEnv",
                     kwargs={"task": _task}, max_episode_steps=EPISODE_STEPS[_task])

__all__ = ["LatchBoxEnv", "gym_id", "TASK_IDS", "EPISODE_STEPS"]
