"""Scripted supervisor: the stand-in for the Stage II human operator on the sim twin.

It watches a running policy and takes over (control source = human) when failure looks imminent — a
fingertip force near the limit of the current object, an object held misaligned over its goal, a stalled
stage, a wild action, or on the latch the moments an operator sees a grasp going wrong before the task's
failure detector can (closing beside the bar, a finger instead of the pads on it, a gripper shut on nothing,
holding the bar without flipping it) — after a realistic reaction delay; the scripted expert then recovers
from the current state and control is handed back once its subtask is done and the alarm has stayed clear
for a while (or after ``max_intervention_steps``).

    supervisor = ScriptedSupervisor("egg", seed=0)
    obs, info = env.reset(seed=0); supervisor.reset(seed=0)
    action, is_intervention = supervisor.act(obs, info, policy_action)

``obs`` must carry the privileged ``environment_state`` (``include_environment_state=True``); strip it
before giving the observation to the policy.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lerobot_torl.data.schema import PAD_NORMAL_INDICES
from lerobot_torl.envs.expert import IDX, Imperfection, ScriptedExpert
from lerobot_torl.envs.model import SceneLayout
from lerobot_torl.envs.physics import LatchDetent

LOCKED_BELOW = LatchDetent().detent_angle  # rad of lever angle: below it the latch is locked


@dataclass(frozen=True)
class SupervisorConfig:
    force_limit: float = 20.0  # N of pad normal force that makes the operator grab the arm (cup, latch)
    egg_force_limit: float = 7.0  # N; the egg breaks at 10-14 N
    misalignment_tolerance: float = 0.006  # m of held-object offset from its goal while lowering onto it
    stall_steps: int = 80  # control steps (4 s) without tool motion or stage change
    max_action_jump: float = 0.6  # rad between the state and a commanded joint target
    reaction_delay: tuple[int, int] = (2, 6)  # control steps between noticing and taking over
    miss_probability: float = 0.05  # chance an alarm goes unnoticed (re-checked every step)
    calm_steps_to_hand_back: tuple[int, int] = (
        5,
        15,
    )  # clear steps after the subtask is done before handing back
    max_intervention_steps: int = 300
    # Latch precursors. Its failures (missed_latch, slip_during_flip, missed_locking_edge) are declared the step
    # the gripper shuts beside the bar or lets go of it, faster than any reaction delay; an operator reacts
    # to what comes before (docs/online.md, "Why the supervisor changed").
    bar_grasp_tolerance: float = 0.008  # m of tool offset across the bar beyond which closing misses it
    closing_opening: float = 0.018  # m; a commanded opening below this near the bar is a grasp under way
    off_bar_contact_steps: int = 3  # steps of pad contact with the tool off the bar (a fingertip on it)
    flip_patience_steps: int = (
        30  # steps holding the bar (1.5 s) without turning it flip_progress toward shut
    )
    flip_progress: float = 0.1  # rad
    imperfection: Imperfection = field(default_factory=Imperfection)


class ScriptedSupervisor:
    def __init__(
        self,
        task: str,
        config: SupervisorConfig = SupervisorConfig(),
        seed: int | None = None,
        layout: SceneLayout = SceneLayout(),
    ) -> None:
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
        self._off_bar_contact = 0
        self._hold_steps = 0
        self._hold_start_angle = None

    # ------------------------------------------------------------------ monitors
    def check(self, obs: dict, info: dict, policy_action: np.ndarray) -> str | None:
        """Name of the imminent failure the operator would react to, or None."""
        cfg = self.config
        wrench = np.asarray(obs["wrench"], float)
        normal = max(wrench[i] for i in PAD_NORMAL_INDICES)
        subtask = info.get("subtask", self.task)
        limit = cfg.egg_force_limit if subtask == "egg" else cfg.force_limit
        if normal > limit:
            return "force"
        state = np.asarray(obs["agent_pos"], float)
        if np.max(np.abs(np.asarray(policy_action, float)[:6] - state[:6])) > cfg.max_action_jump:
            return "action_jump"
        env = np.asarray(obs["environment_state"], float)
        tcp = self.expert.kin.forward(state[:6])[0]
        if subtask == "latch":
            alarm = self._latch_alarm(obs, env, tcp, np.asarray(policy_action, float))
            if alarm is not None:
                return alarm
        if subtask == "coffee_cup" and normal > 1.0:
            cup = env[[IDX["cup.x"], IDX["cup.y"], IDX["cup.z"]]]
            seat = env[[IDX["cup_holder.x"], IDX["cup_holder.y"], IDX["cup_holder.z"]]]
            bottom = cup[2] - self.layout.cup_half_height
            lowering_in = bottom < seat[2] + self.layout.cup_holder_depth + 0.01
            if (
                lowering_in
                and np.linalg.norm(cup[:2] - seat[:2]) < 0.05
                and np.linalg.norm(cup[:2] - seat[:2]) > cfg.misalignment_tolerance
            ):
                return "misalignment"
        if subtask == "egg" and normal > 0.5:
            egg = env[[IDX["egg.x"], IDX["egg.y"], IDX["egg.z"]]]
            seat = env[[IDX["egg_holder.x"], IDX["egg_holder.y"], IDX["egg_holder.z"]]]
            offset = np.linalg.norm(egg[:2] - seat[:2])
            if offset < 0.05 and egg[2] < seat[2] + 0.02 and offset > cfg.misalignment_tolerance:
                return "misalignment"
        stage = (info.get("stage"), subtask)
        moved = self._last_tcp is None or np.linalg.norm(tcp - self._last_tcp) > 0.01
        if moved or stage != self._last_stage:
            self._last_tcp, self._last_stage, self._stall = tcp, stage, 0
        else:
            self._stall += 1
            if self._stall >= cfg.stall_steps:
                return "stall"
        return None

    def _latch_alarm(
        self, obs: dict, env: np.ndarray, tcp: np.ndarray, policy_action: np.ndarray
    ) -> str | None:
        """What an operator watching the gripper and the bar sees going wrong before the latch fails."""
        cfg, layout = self.config, self.layout
        angle = float(env[IDX["latch.angle"]])
        if angle < LOCKED_BELOW:
            return None  # locked: nothing left to go wrong on this subtask
        bar = env[[IDX["latch_bar.x"], IDX["latch_bar.y"], IDX["latch_bar.z"]]]
        offset = tcp - bar
        # The bar runs along x (the hinge axis): along it any point between its ends is a grasp; across it
        # (y-z) the pads must straddle it.
        on_bar = (
            np.hypot(offset[1], offset[2]) < cfg.bar_grasp_tolerance
            and abs(offset[0]) < layout.latch_bar_half_length
        )
        near = float(np.linalg.norm(offset)) < 0.05
        pads = np.asarray(obs["wrench"], float)[[2, 8]]
        gripping = bool(pads.min() > 1.0)
        touching = bool(np.abs(pads).max() > 1.0)
        opening = float(obs["agent_pos"][6])

        self._off_bar_contact = self._off_bar_contact + 1 if (touching and near and not on_bar) else 0
        if gripping and on_bar:
            if self._hold_start_angle is None:
                self._hold_start_angle = angle
            self._hold_steps += 1
        else:
            self._hold_steps, self._hold_start_angle = 0, None

        if self._off_bar_contact >= cfg.off_bar_contact_steps:
            return "bad_grasp"
        if near and not on_bar and not gripping and policy_action[6] < cfg.closing_opening:
            return "closing_beside_bar"
        if opening < layout.latch_closed_past_bar and not touching:
            return "empty_grasp"  # shut on nothing (or let go) with the lever still open
        if self._hold_steps >= cfg.flip_patience_steps and angle > self._hold_start_angle - cfg.flip_progress:
            return "no_flip"
        return None

    # ------------------------------------------------------------------ control
    def act(self, obs: dict, info: dict, policy_action: np.ndarray) -> tuple[np.ndarray, bool]:
        """The action to execute and whether the (scripted) human produced it."""
        cfg = self.config
        if self.intervening:
            action = self.expert.act(obs)
            # The operator judges the motion being executed (the expert's), not the policy's ignored proposal.
            alarm = self.check(obs, info, action)
        else:
            alarm = self.check(obs, info, policy_action)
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
        self._calm_needed = int(
            self.rng.integers(
                self.config.calm_steps_to_hand_back[0], self.config.calm_steps_to_hand_back[1] + 1
            )
        )
        self.expert.replan()

    def _hand_back(self) -> None:
        self.intervening = False
        self.alarm = None
        self._stall = 0
        self._last_tcp = None
        self._off_bar_contact = 0
        self._hold_steps, self._hold_start_angle = 0, None  # the policy's own hold starts now
