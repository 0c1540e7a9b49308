"""The supervisor's latch precursor alarms, on crafted observations: the tool's offset from the bar, the pads'
forces, the gripper's opening and the lever's angle are set by hand so each alarm's boundary is checked."""

from __future__ import annotations

import numpy as np
import pytest

from lerobot_torl.envs.expert import IDX
from lerobot_torl.envs.latchbox_env import ENV_STATE_NAMES, READY_OPENING, ready_pose
from lerobot_torl.envs.supervisor import ScriptedSupervisor, SupervisorConfig

LATCH_INFO = {"subtask": "latch", "stage": 2}


@pytest.fixture(scope="module")
def arm_q():
    return ready_pose()


def latch_obs(
    supervisor, arm_q, *, tool_minus_bar=(0.0, 0.0, 0.0), pads=(0.0, 0.0), opening=READY_OPENING, angle=1.8
):
    """An observation with the tool at the ready pose and the bar placed so that tool - bar = ``tool_minus_bar``."""
    tcp = supervisor.expert.kin.forward(arm_q)[0]
    env = np.zeros(len(ENV_STATE_NAMES))
    env[[IDX["latch_bar.x"], IDX["latch_bar.y"], IDX["latch_bar.z"]]] = tcp - np.asarray(tool_minus_bar)
    env[IDX["latch.angle"]] = angle
    wrench = np.zeros(12)
    wrench[[2, 8]] = pads
    return {"agent_pos": np.r_[arm_q, opening], "wrench": wrench, "environment_state": env}


def command(obs, opening):
    """A policy action that holds the arm where it is (no action-jump alarm) and commands ``opening``."""
    return np.r_[obs["agent_pos"][:6], opening]


def test_closing_beside_the_bar_alarms_but_closing_on_it_does_not(arm_q):
    sup = ScriptedSupervisor("latch", seed=0)
    beside = latch_obs(sup, arm_q, tool_minus_bar=(0.0, 0.02, 0.0), opening=0.025)
    assert sup.check(beside, LATCH_INFO, command(beside, 0.012)) == "closing_beside_bar"
    assert sup.check(beside, LATCH_INFO, command(beside, 0.025)) is None  # still open: approaching
    on_bar = latch_obs(
        sup, arm_q, tool_minus_bar=(0.012, 0.003, 0.003), opening=0.025
    )  # along the bar is fine
    assert sup.check(on_bar, LATCH_INFO, command(on_bar, 0.012)) is None
    past_the_end = latch_obs(sup, arm_q, tool_minus_bar=(0.025, 0.0, 0.0), opening=0.025)
    assert sup.check(past_the_end, LATCH_INFO, command(past_the_end, 0.012)) == "closing_beside_bar"
    far = latch_obs(sup, arm_q, tool_minus_bar=(0.0, 0.08, 0.0), opening=0.025)
    assert sup.check(far, LATCH_INFO, command(far, 0.012)) is None  # not near the bar yet


def test_a_gripper_shut_on_nothing_alarms_only_while_the_lever_is_open(arm_q):
    sup = ScriptedSupervisor("latch", seed=0)
    shut = latch_obs(sup, arm_q, tool_minus_bar=(0.0, 0.1, -0.05), opening=0.004)
    assert sup.check(shut, LATCH_INFO, command(shut, 0.0)) == "empty_grasp"
    locked = latch_obs(sup, arm_q, tool_minus_bar=(0.0, 0.1, -0.05), opening=0.004, angle=0.05)
    assert sup.check(locked, LATCH_INFO, command(locked, 0.0)) is None  # done: closing is the retreat
    holding = latch_obs(sup, arm_q, pads=(6.0, 5.0), opening=0.004)
    assert sup.check(holding, LATCH_INFO, command(holding, 0.0)) is None


def test_a_fingertip_on_the_bar_alarms_after_three_steps(arm_q):
    sup = ScriptedSupervisor("latch", seed=0)
    finger = latch_obs(sup, arm_q, tool_minus_bar=(0.0, 0.015, 0.0), pads=(3.0, 0.0), opening=0.03)
    alarms = [sup.check(finger, LATCH_INFO, command(finger, 0.03)) for _ in range(3)]
    assert alarms == [None, None, "bad_grasp"]
    clear = latch_obs(sup, arm_q, tool_minus_bar=(0.0, 0.015, 0.0), opening=0.03)
    assert sup.check(clear, LATCH_INFO, command(clear, 0.03)) is None  # contact gone: the count restarts
    assert sup.check(finger, LATCH_INFO, command(finger, 0.03)) is None


def test_holding_the_bar_without_flipping_it_alarms_after_the_patience(arm_q):
    patience = SupervisorConfig().flip_patience_steps
    sup = ScriptedSupervisor("latch", seed=0)
    held = latch_obs(sup, arm_q, pads=(6.0, 6.0), opening=0.009)
    alarms = [sup.check(held, LATCH_INFO, command(held, 0.005)) for _ in range(patience)]
    assert alarms[:-1] == [None] * (patience - 1) and alarms[-1] == "no_flip"

    sup.reset(seed=0)
    alarms = []
    for k in range(2 * patience):  # turning the lever 0.005 rad a step: 0.15 rad by the patience
        turning = latch_obs(sup, arm_q, pads=(6.0, 6.0), opening=0.009, angle=1.8 - 0.005 * k)
        alarms.append(sup.check(turning, LATCH_INFO, command(turning, 0.005)))
    assert alarms == [None] * (2 * patience)


def test_latch_precursors_do_not_watch_other_subtasks(arm_q):
    on = ScriptedSupervisor("full_task", seed=0)
    beside = latch_obs(on, arm_q, tool_minus_bar=(0.0, 0.02, 0.0), opening=0.025)
    assert on.check(beside, {"subtask": "coffee_cup", "stage": 1}, command(beside, 0.012)) is None
    assert on.check(beside, LATCH_INFO, command(beside, 0.012)) == "closing_beside_bar"
