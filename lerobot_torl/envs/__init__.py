"""MuJoCo sim twin of the latch-box benchmark (Piper arm, Pika-like gripper, tactile fingertips).

Importing this package registers the gymnasium ids ``lerobot_torl/LatchBox-<Task>-v0`` (Task in CoffeeCup,
Latch, Egg, FullTask). Pieces: ``model`` (MjSpec rig and scene), ``physics`` (control step, latch detent,
contact bookkeeping), ``sensing`` (taxels, pad wrench, sensor realism), ``tasks`` (resets, randomisation,
success/failure detectors), ``latchbox_env`` (gymnasium wrapper), ``expert`` / ``supervisor`` (scripted
controllers), ``configuration_latchbox`` (LeRobot EnvConfig; imports lerobot lazily, not from here).
No torch, lerobot or mujoco import happens here (the env class loads on first use).
"""

from __future__ import annotations

import gymnasium as gym

from lerobot_torl.envs.ids import EPISODE_STEPS, GYM_NAMESPACE, TASK_IDS, gym_id

for _task, _name in TASK_IDS.items():
    if gym_id(_task) not in gym.registry:
        gym.register(
            id=gym_id(_task),
            entry_point="lerobot_torl.envs.latchbox_env:LatchBoxEnv",
            kwargs={"task": _task},
            max_episode_steps=EPISODE_STEPS[_task],
        )


def __getattr__(name: str):
    # The env class pulls in mujoco: imported on first use, so the EnvConfig (a submodule) stays light.
    if name == "LatchBoxEnv":
        from lerobot_torl.envs.latchbox_env import LatchBoxEnv

        return LatchBoxEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["LatchBoxEnv", "gym_id", "TASK_IDS", "EPISODE_STEPS", "GYM_NAMESPACE"]
