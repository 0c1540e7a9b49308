"""Scripted supervisor: the stand-in for the Stage II human operator on the sim twin.

It watches a running policy and takes over (control source = human) when failure looks imminent — a
fingertip force near the limit of the current object, an object held misaligned over its goal, a stalled
stage, or a wild action — after a realistic reaction delay; the scripted expert then recovers from the
current state and control is handed back once its subtask is done and the alarm has stayed clear for a
while (or after ``max_intervention_steps``).

    supervisor = ScriptedSupervisor("egg", seed=0)
    obs, info = env.reset(seed=0); supervisor.reset(seed=0)
    action, is_intervention = supervisor.act(obs, info, policy_action)

``obs`` must carry the privileged ``environment_state`` (``include_environment_state=True``); strip it
before giving the observation to the policy.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lerobot_torl.envs.expert import IDX, Imperfection, ScriptedExpert
from lerobot_torl.envs.model import SceneLayout


@dataclass(frozen=True)
class SupervisorConfig:
    force_limit: float = 20.0  # N of pad normal force that makes the operator grab the arm (cup, latch)
    egg_force_limit: float = 7.0  # N; the egg breaks at 10-14 N
    misalignment_tolerance: float = 0.006  # m of held-object offset from its goal while lowering onto it
    stall_steps: int = 80  # control steps (4 s) without tool motion or stage change
    max_action_jump: float = 0.6  # rad between the state and a commanded joint target
    reaction_delay: tuple[int, int] = (2, 6)  # control steps between noticing and taking over
    miss_probability: float = 0.05  # chance an alarm goes unnoticed (re-checked every step)
    calm_steps_to_hand_back: tuple[int, int] = (5, 15)  # clear steps after the subtask is done before handing back
    max_intervention_steps: int = 300
    imperfection: Imperfection = field(default_factory=Imperfection)


class ScriptedSupervisor:
    def __init__(self, task: str, config: SupervisorConfig = SupervisorConfig(), seed: int | None = None,
                 layout: SceneLayout = SceneLayout()) -> None:
        self.task = task
        self.config = config
        self.layout = layout
        self.expert = ScriptedExpert(task, config.imperfection, seed=seed, layout=layout)
        self.reset(seed)

    def reset(self, seed: int | None = None) -> None:
        self.rng = np.random.default_rng(seed)
        self.expert.reset(None if seed is None else seed + 7919)
        self.intervening = False
        self.alarm: str | None = None
        self._delay_left: int | None = None
        self._calm = 0
        self._calm_needed = 0
        self._intervention_steps = 0
        self._stall = 0
        self._last_tcp = None
        self._last_stage = None
        self.interventions = 0

    # ------------------------------------------------------------------ monitors
    def check(self, obs: dict, info: dict, policy_action: np.ndarray) -> str | None:
        """Name of the imminent failure the operator would react to, or None."""
        cfg = self.config
        wrench = np.asarray(obs["wrench"], float)
        normal = max(wrench[2], wrench[8])
        subtask = info.get("subtask", self.task)
        limit = cfg.egg_force_limit if subtask == "egg" else cfg.force_limit
        if normal > limit:
            return "force"
        state = np.asarray(obs["agent_pos"], float)
        if np.max(np.abs(np.asarray(policy_action, float)[:6] - state[:6])) > cfg.max_action_jump:
            return "action_jump"
        env = np.asarray(obs["environment_state"], float)
        if subtask == "coffee_cup" and normal > 1.0:
            cup = env[[IDX["cup.x"], IDX["cup.y"], IDX["cup.z"]]]
            seat = env[[IDX["cup_holder.x"], IDX["cup_holder.y"], IDX["cup_holder.z"]]]
            bottom = cup[2] - self.layout.cup_half_height
            lowering_in = bottom < seat[2] + self.layout.cup_holder_depth + 0.01
            if lowering_in and np.linalg.norm(cup[:2] - seat[:2]) < 0.05 and \
                    np.linalg.norm(cup[:2] - seat[:2]) > cfg.misalignment_tolerance:
                return "misalignment"
        if subtask == "egg" and normal > 0.5:
            egg = env[[IDX["egg.x"], IDX["egg.y"], IDX["egg.z"]]]
            seat = env[[IDX["egg_holder.x"], IDX["egg_holder.y"], IDX["egg_holder.z"]]]
            offset = np.linalg.norm(egg[:2] - seat[:2])
            if offset < 0.05 and egg[2] < seat[2] + 0.02 and offset > cfg.misalignment_tolerance:
                return "misalignment"
        tcp = self.expert.kin.forward(state[:6])[0]
        stage = (info.get("stage"), subtask)
        moved = self._last_tcp is None or np.linalg.norm(tcp - self._last_tcp) > 0.01
        if moved or stage != self._last_stage:
            self._last_tcp, self._last_stage, self._stall = tcp, stage, 0
        else:
            self._stall += 1
            if self._stall >= cfg.stall_steps:
                return "stall"
        return None

    # ------------------------------------------------------------------ control
    def act(self, obs: dict, info: dict, policy_action: np.ndarray) -> tuple[np.ndarray, bool]:
        """The action to execute and whether the (scripted) human produced it."""
        cfg = self.config
        alarm = self.check(obs, info, policy_action)
        if not self.intervening:
            if alarm is not None and self._delay_left is None and self.rng.random() >= cfg.miss_probability:
                self.alarm = alarm
                self._delay_left = int(self.rng.integers(cfg.reaction_delay[0], cfg.reaction_delay[1] + 1))
            if self._delay_left is not None:
                if self._delay_left <= 0:
                    self._take_over(info)
                else:
                    self._delay_left -= 1
            if not self.intervening:
                return np.asarray(policy_action, np.float32), False
        action = self.expert.act(obs)
        if self._subtask_at_takeover is None:
            self._subtask_at_takeover = self.expert.subtask
        self._intervention_steps += 1
        # Hand back only after the expert has finished (and retreated from) the subtask it took over.
        subtask_done = self.expert.subtask != self._subtask_at_takeover
        self._calm = self._calm + 1 if (alarm is None and subtask_done) else 0
        if self._calm >= self._calm_needed or self._intervention_steps >= cfg.max_intervention_steps:
            self._hand_back()
        return action, True

    def _take_over(self, info: dict) -> None:
        self._subtask_at_takeover = None  # known after the expert's first step of its new plan
        self.intervening = True
        self.interventions += 1
        self._delay_left = None
        self._calm = 0
        self._intervention_steps = 0
        self._calm_needed = int(self.rng.integers(self.config.calm_steps_to_hand_back[0],
                                                  self.config.calm_steps_to_hand_back[1] + 1))
        self.expert.replan()

    def _hand_back(self) -> None:
        self.intervening = False
        self.alarm = None
        self._stall = 0
        self._last_tcp = None
