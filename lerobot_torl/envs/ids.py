"""Names of the latch-box tasks and their gymnasium ids, in a module light enough for LeRobot's plugin
loader (no mujoco, no torch): the EnvConfig and the gym registration both read it."""

from __future__ import annotations

GYM_NAMESPACE = "lerobot_torl"
TASK_IDS = {
    "coffee_cup": "LatchBox-CoffeeCup-v0",
    "latch": "LatchBox-Latch-v0",
    "egg": "LatchBox-Egg-v0",
    "full_task": "LatchBox-FullTask-v0",
}
# meta/info.json robot_type of a twin recording: the rig's name would let a sim dataset pass for real-robot data.
SIM_ROBOT_TYPE = "piper_pika_sim"
EPISODE_STEPS = {"coffee_cup": 400, "latch": 400, "egg": 400, "full_task": 1200}  # 20 s / 60 s at 20 Hz
# The refined stages (schema.DEFAULT_STAGE_LABELS less "base") each task's episodes pass through.
TASK_STAGES = {
    "coffee_cup": ("cup_insert",),
    "latch": ("latch_lock",),
    "egg": ("egg_grasp", "egg_place"),
    "full_task": ("cup_insert", "latch_lock", "egg_grasp", "egg_place"),
}


def gym_id(task: str) -> str:
    if task not in TASK_IDS:
        raise ValueError(f"unknown latch-box task {task!r}; expected one of {list(TASK_IDS)}")
    return f"{GYM_NAMESPACE}/{TASK_IDS[task]}"
