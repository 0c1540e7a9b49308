"""Success and failure detectors on constructed states (no expert involved)."""

import numpy as np
import pytest

from lerobot_torl.envs.tasks import CUP_FAILURES, EGG_FAILURES, LATCH_FAILURES, SETTLE_STEPS


def _hold(env, steps):
    """Step with the arm holding its pose and the gripper open; returns the last info."""
    action = np.r_[env.physics.arm_q, 0.07].astype(np.float32)
    info = None
    for _ in range(steps):
        _, _, terminated, _, info = env.step(action)
        if terminated:
            break
    return info


def _place_cup_in_holder(env, floor_raise: float):
    physics = env.physics
    floor = physics.model.geom("cup_holder_floor").id
    physics.model.geom_pos[floor][2] += (
        floor_raise  # debris in the holder: the cup cannot go all the way down
    )
    seat = physics.site_pos("cup_holder_seat")
    lay = physics.layout
    physics.set_free_body(
        physics.cup_qpos, [seat[0], seat[1], seat[2] + floor_raise + lay.cup_half_height + 0.0005]
    )
    physics.settle()
    env.task_logic.subtasks[0].was_grasped = True  # as if the robot had carried it there and let go


def test_seated_cup_is_success(make_env):
    env = make_env("coffee_cup", randomize=False)
    env.reset(seed=0)
    _place_cup_in_holder(env, floor_raise=0.0)
    info = _hold(env, 3 * SETTLE_STEPS)
    assert info["is_success"] and info["failure"] is None


def test_partially_inserted_cup_is_not_success(make_env):
    env = make_env("coffee_cup", randomize=False)
    env.reset(seed=0)
    _place_cup_in_holder(env, floor_raise=0.015)
    info = _hold(env, 3 * SETTLE_STEPS)
    assert not info["is_success"]
    assert info["failure"] == "partial_insertion" and info["failure"] in CUP_FAILURES


def test_cup_released_beside_holder_is_holder_miss(make_env):
    env = make_env("coffee_cup", randomize=False)
    env.reset(seed=0)
    env.task_logic.subtasks[0].was_grasped = True  # released on the table, away from the holder
    info = _hold(env, 3 * SETTLE_STEPS)
    assert info["failure"] == "holder_miss"


def _latch_env(make_env, angle):
    env = make_env("latch", randomize=False)
    env.reset(seed=0)
    env.physics.data.qpos[env.physics.latch_qpos] = angle
    env.physics.settle()
    env.task_logic.subtasks[0].was_grasped = True  # the gripper flipped it here and let go
    return env


def test_latch_short_of_detent_is_incomplete_lock(make_env):
    env = make_env("latch", randomize=False)
    detent = env.physics.params.detent
    env = _latch_env(make_env, detent.detent_angle + 0.3 * detent.detent_width)
    info = _hold(env, 3 * SETTLE_STEPS)
    angle = env.physics.latch_angle
    assert angle < detent.visually_closed_angle, "the lever must look closed"
    assert not detent.is_locked(angle)
    assert not info["is_success"] and info["failure"] == "incomplete_lock"
    assert info["failure"] in LATCH_FAILURES


def test_latch_past_detent_locks_and_stays_locked(make_env):
    env = make_env("latch", randomize=False)
    detent = env.physics.params.detent
    env = _latch_env(make_env, detent.detent_angle - 0.02)
    info = _hold(env, 3 * SETTLE_STEPS)
    assert info["is_success"] and info["failure"] is None
    assert env.physics.latch_angle < 0.02  # the snap spring pulled it shut


@pytest.mark.parametrize("force, locks", [(1.5, False), (9.0, True)])
def test_pressing_harder_is_what_locks_the_latch(make_env, force, locks):
    env = make_env("latch", randomize=False)
    env.reset(seed=0)
    physics = env.physics
    detent = physics.params.detent
    physics.data.qpos[physics.latch_qpos] = (
        detent.detent_angle + detent.detent_width
    )  # flipped down onto the detent
    physics.settle()
    bar_body = physics.model.body("latch").id
    action = np.r_[physics.arm_q, 0.07].astype(np.float32)
    for _ in range(20):  # push straight down on the bar with `force` newtons, then let go
        bar = physics.site_pos("latch_bar_center")
        physics.data.xfrc_applied[bar_body] = 0
        physics.data.xfrc_applied[bar_body, 2] = -force
        com = physics.data.xipos[bar_body]
        physics.data.xfrc_applied[bar_body, 3:] = np.cross(bar - com, [0, 0, -force])
        env.step(action)
    physics.data.xfrc_applied[bar_body] = 0
    for _ in range(20):
        env.step(action)
    assert physics.params.detent.is_locked(physics.latch_angle) is locks


def _egg_in_hand(make_env, put_tool_at, grip_target):
    env = make_env("egg", randomize=False, sensor_realism=False)
    env.reset(seed=0)
    egg = env.physics.body_pos("egg")
    q = put_tool_at(env, egg, float(np.arctan2(egg[1], egg[0])), opening=0.05)
    info = None
    for _ in range(15):
        _, _, terminated, _, info = env.step(np.r_[q, grip_target].astype(np.float32))
        if terminated:
            break
    return env, info


def test_egg_squeezed_above_break_force_fails(make_env, put_tool_at):
    env, info = _egg_in_hand(make_env, put_tool_at, grip_target=0.0)  # close hard: up to the 40 N limit
    assert info["failure"] == "excessive_grasp_force" and info["failure"] in EGG_FAILURES
    assert info["max_fingertip_force"] > env.physics.params.egg_break_force


def test_egg_held_gently_is_intact(make_env, put_tool_at):
    env, info = _egg_in_hand(make_env, put_tool_at, grip_target=0.037)  # ~3 N squeeze
    assert info["failure"] is None
    assert 1.0 < info["max_fingertip_force"] < env.physics.params.egg_break_force
    assert info["stage_name"] == "egg_grasp" and info["contact_window"]


def test_egg_set_down_beside_its_holder_stops_and_is_a_drop(make_env):
    # Released 2 cm beside the seat, the egg knocks the holder ring, tips over and rolls. Without rolling
    # resistance it rolled off the table and the episode ran out with no failure named.
    import mujoco

    env = make_env("egg", randomize=False, sensor_realism=False)
    env.reset(seed=0)
    physics = env.physics
    seat = physics.site_pos("egg_holder_seat")
    adr = physics.egg_qpos
    physics.data.qpos[adr : adr + 3] = [seat[0] + 0.02, seat[1], seat[2] + 0.01]
    physics.data.qpos[adr + 3 : adr + 7] = [1, 0, 0, 0]
    physics.data.qvel[:] = 0
    mujoco.mj_forward(physics.model, physics.data)
    start = physics.body_pos("egg").copy()
    env.task_logic.subtasks[
        0
    ].was_lifted = True  # as if the robot had carried it there and opened the gripper
    info = _hold(env, 100)
    assert info["failure"] == "drop" and info["failure"] in EGG_FAILURES
    assert np.linalg.norm(physics.body_pos("egg")[:2] - start[:2]) < 0.06  # stopped within a few cm
    assert physics.body_at_rest("egg")


@pytest.mark.parametrize("distance, stage", [(0.05, "latch_lock"), (0.09, "base")])
def test_latch_stage_begins_with_the_final_approach(make_env, put_tool_at, distance, stage):
    env = make_env("latch", randomize=False)
    env.reset(seed=0)
    bar = env.physics.site_pos("latch_bar_center")
    # Back along the approach (above and toward the robot), not touching anything.
    direction = np.array([-0.6, 0.0, 0.8])
    q = put_tool_at(env, bar + distance * direction, yaw=0.0, opening=0.03)
    _, _, _, _, info = env.step(np.r_[q, 0.03].astype(np.float32))
    assert np.linalg.norm(env.physics.tcp_pos - bar) == pytest.approx(distance, abs=0.01)
    assert info["stage_name"] == stage and info["failure"] is None
