"""``torl-online --env.type=real_robot --env.robot.type=piper_pika --env.teleop.type=piper_pika_teleop`` end to end: the real entry point
(in-process ``online_cli.main``, so the in-process fakes are reachable) against the fake hardware of
tests/robots — a fake Piper follower and leader on python-can virtual buses, a fake Pika gripper on a
pseudo-terminal, fake LeRobot cameras, fake tactile pads — with a real (untrained) small
``torl_reference`` checkpoint and a scripted operator on the teleop's takeover toggle and episode keys."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from lerobot_torl.data.schema import WRENCH_NAMES
from tests.robots import fake_camera  # noqa: F401 - registers camera type fake_camera
from tests.robots.robot_fakes import LOADED_BOX_TIMEOUT_S, fake_rig

# Global count of teleop event polls -> key the scripted operator taps just before that poll.
# The env polls once per reset-wait iteration and once per control step, so the plan is exact:
# episode 0 (warmup): reset = polls 1-3 (take over, follow the leader, hand back); chunks = polls 4-13,
#   14-23 (human at polls 16-19 = steps 2-5), 24-30 (success at poll 30 = step 6);
# episode 1 (online): reset = polls 34-36; chunk 1 = polls 37-46 (all human); chunk 2 = polls 47-50
#   (handback at 47, failure at 50 = step 3).
OPERATOR = {
    1: "space",
    3: "space",
    16: "space",
    20: "space",
    30: "s",
    34: "space",
    36: "space",
    37: "space",
    47: "space",
    50: "f",
}


@pytest.fixture
def rig():
    with fake_rig() as devices:
        yield devices


@pytest.mark.slow
def test_torl_online_on_fake_piper_pika_hardware_virtual_can_pty_fake_pads(
    rig, small_reference, tmp_path, monkeypatch
):
    from lerobot_torl.rl.online import cli as online_cli
    from lerobot_torl.rl.online.robot_env import PiperPikaChunkEnv
    from lerobot_torl.rl.refiner.replay import ChunkReplay
    from lerobot_torl.robots.teleop.intervention import InterventionTeleopCore

    arm, leader, pika = rig
    policy_dir, tok_dir, width = small_reference
    polls = {"n": 0}
    real_events = InterventionTeleopCore.get_events

    def scripted_operator(core):
        polls["n"] += 1
        key = OPERATOR.get(polls["n"])
        if key is not None:
            core.injected.tap(key)
        return real_events(core)

    monkeypatch.setattr(InterventionTeleopCore, "get_events", scripted_operator)

    # Every finite wrench the robot observed, per episode (what the env pushes into its history); after each
    # observation the fake pads are pressed a little harder, so every control step has its own wrench.
    observed: list[list[np.ndarray]] = []
    real_reset = PiperPikaChunkEnv.reset

    def recording_reset(env, seed=None):
        robot = env.robot
        if not getattr(robot, "_recording", False):
            real_observation = robot.get_observation

            def observation():
                obs = real_observation()
                wrench = np.array([obs[k] for k in WRENCH_NAMES], dtype=np.float32)
                if np.all(np.isfinite(wrench)):
                    observed[-1].append(wrench)
                k = sum(len(e) for e in observed)
                robot.driver.pads["left"].set_force(fz=0.5 + 0.05 * k)
                robot.driver.pads["right"].set_force(fx=0.02 * k, fz=1.0)
                return obs

            robot.get_observation, robot._recording = observation, True
        observed.append([])
        return real_reset(env, seed)

    monkeypatch.setattr(PiperPikaChunkEnv, "reset", recording_reset)

    out = tmp_path / "run"
    cams = ", ".join(
        f"{c}: {{type: fake_camera, width: 32, height: 24, fps: 30}}" for c in ("global", "fisheye", "wrist")
    )
    summary = online_cli.main(
        [
            "--env.type=real_robot",
            "--env.robot.type=piper_pika",
            f"--env.robot.can_name={arm.channel}",
            "--env.robot.can_interface=virtual",
            f"--env.robot.gripper_port={pika.port}",
            f"--env.robot.cameras={{{cams}}}",
            "--env.robot.tactile={left: {type: fake, fz: 0.5, stale_after_s: 0.1}, right: {type: fake, fz: 1.0, stale_after_s: 0.1}}",
            f"--env.robot.feedback_timeout_s={LOADED_BOX_TIMEOUT_S}",
            "--env.robot.rest_timeout_s=2",
            "--env.teleop.type=piper_pika_teleop",
            f"--env.teleop.leader_can_name={leader.channel}",
            "--env.teleop.leader_can_interface=virtual",
            f"--env.teleop.leader_timeout_s={LOADED_BOX_TIMEOUT_S}",
            "--env.teleop.takeover_input=none",
            f"--env.reference_path={policy_dir}",
            f"--env.token_encoder_path={tok_dir}",
            "--env.task=flip the latch",
            "--stage=latch_lock",
            "--refiner_config=configs/refiners/latch_lock_small_cpu.yaml",
            "--schedule.warmup_chunks=3",
            "--schedule.warmup_updates=3",
            "--schedule.total_chunks=2",
            "--learner.batch_size=8",
            "--torch_threads=1",
            f"--output_dir={out}",
        ]
    )
    assert polls["n"] == 50, "the scripted operator's plan ran out of step with the env's polling"

    # learner: 3 warmup updates + UTD 5 x 2 online chunks; no autonomous scoring on a robot by default
    assert summary["warmup_chunks"] == 3 and summary["online_chunks"] == 2
    assert summary["learner_steps"] == 3 + 5 * 2 and "refiner_eval" not in summary
    ckpt = out / "checkpoints" / f"{summary['learner_steps']:09d}"
    assert (ckpt / "learner_state.json").is_file()
    assert json.loads((out / "summary.json").read_text())["learner_steps"] == 13

    rows = list(csv.DictReader((out / "episodes.csv").read_text().splitlines()))
    assert [(r["phase"], r["success"], r["steps"], r["human_steps"], r["interventions"]) for r in rows] == [
        ("warmup", "True", "27", "4", "1"),
        ("online", "False", "14", "10", "1"),
    ]

    replay = ChunkReplay.load(out / "replay")
    episodes = replay.episodes()
    assert sorted(episodes) == [0, 1]
    human_plan = {0: [[0] * 10, [0, 0, 1, 1, 1, 1, 0, 0, 0, 0], [0] * 7], 1: [[1] * 10, [0] * 4]}
    reward_step = {0: (2, 6)}  # (chunk, step) where the operator pressed success
    for ep, plan in human_plan.items():
        data = replay.rows(episodes[ep])
        assert len(episodes[ep]) == len(plan)
        assert data["actor_version"].tolist() == (
            [-1] * 3 if ep == 0 else [3, 3]
        )  # reference, then the actor snapshot
        t = 0
        for c, human in enumerate(plan):
            n = len(human)
            assert data["step_valid"][c].sum() == n
            assert data["step_is_human"][c][:n].tolist() == human
            executed = data["a_data"][c][:n]
            leader_pose = np.array(leader.joints_rad(), np.float32)
            for j, h in enumerate(human):
                if h:  # the stored action is the human's: the leader pose, sent through the safety layer
                    np.testing.assert_allclose(executed[j, :6], leader_pose, atol=1e-4)
            rewards = data["step_reward"][c][:n]
            assert rewards.sum() == (1.0 if reward_step.get(ep, (None,))[0] == c else 0.0)
            if reward_step.get(ep, (None,))[0] == c:
                assert rewards[reward_step[ep][1]] == 1.0 and data["step_terminated"][c][n - 1] == 1
            # the context's wrench history: 10 samples 4 control steps (0.2 s at 20 Hz) apart, oldest first,
            # exactly the wrench the pads gave at those steps (the episode's first sample before 2 s)
            seen = observed[ep]
            steps = np.maximum(0, t - 36 + 4 * np.arange(10))
            np.testing.assert_allclose(
                data["wrench_history"][c], np.stack([seen[s] for s in steps]), atol=1e-5
            )
            np.testing.assert_allclose(data["wrench"][c], seen[t], atol=1e-5)
            t += n
            if c + 1 < len(plan):  # the next context is the next query's (taken after this chunk)
                steps = np.maximum(0, t - 36 + 4 * np.arange(10))
                np.testing.assert_allclose(
                    data["next_wrench_history"][c], np.stack([seen[s] for s in steps]), atol=1e-5
                )
        assert len(seen) == t + 1  # reset observation + one per control step
    # the pads really produced changing values (left fz grows every step), so the spacing was tested
    hist = replay.rows(episodes[0])["wrench_history"][2][:, WRENCH_NAMES.index("left.fz")]
    assert len(set(np.round(hist, 4).tolist())) >= 5
    # the robot was driven over CAN and parked at the end (motors disabled after reaching rest)
    assert len(arm.joint_commands) >= 41 and arm.frames(0x471)[-1].data[1] == 0x01


def test_torl_online_needs_env_or_robot_and_teleop(tmp_path, capsys):
    from lerobot_torl.rl.online import cli as online_cli

    # A bad flag combination is one "torl-online: error: ..." line on stderr and exit 2 (config_errors.parse_or_exit),
    # before the output directory exists.
    out = tmp_path / "run"
    robot = ["--env.type=real_robot", "--env.robot.type=piper_pika"]
    for argv, message in (
        ([], "--env.type=real_robot"),
        (
            ["--env.type=toy_latch", "--env.robot.type=piper_pika", "--env.teleop.type=piper_pika_teleop"],
            "The fields `robot`, `teleop` are not valid for ToyLatchEnvConfig",
        ),
        (robot, "--env.teleop.type"),
        (["--env.type=real_robot", "--env.teleop.type=piper_pika_teleop"], "--env.robot.type"),
        ([*robot, "--env.teleop.type=piper_pika_teleop", "--wait_for_learner=true"], "sim only"),
        (
            [*robot, "--env.teleop.type=piper_pika_teleop", "--env.stage_window=gate"],
            "--env.stage_window='gate'",
        ),
        (
            [*robot, "--env.teleop.type=piper_pika_teleop", "--env.episode_time_s=0"],
            "--env.episode_time_s must",
        ),
    ):
        with pytest.raises(SystemExit) as excinfo:
            online_cli.main([*argv, f"--output_dir={out}"])
        assert excinfo.value.code == 2, argv
        err = capsys.readouterr().err
        assert err.startswith("torl-online: error: ") and message in err and err.count("\n") == 1, (argv, err)
        assert "Traceback" not in err
        assert not out.exists()


def test_robot_learner_process_opens_no_robot_and_scores_nothing_by_default(tmp_path):
    # --mode=learner on --env.type=real_robot: only the context shapes (from the token encoder), no hardware.
    from lerobot_torl.config_errors import parse_or_exit
    from lerobot_torl.registry import register_all
    from lerobot_torl.rl.online.cli import RealRobotEnvConfig, TorlOnlineConfig
    from lerobot_torl.rl.online.robot import _HardwareFree

    register_all()
    (tmp_path / "ref").mkdir()
    (tmp_path / "tok").mkdir()
    (tmp_path / "tok" / "token_encoder.json").write_text(json.dumps({"d_vl": 24}))
    flags = [
        "--env.type=real_robot",
        "--env.robot.type=piper_pika",
        "--env.teleop.type=piper_pika_teleop",
        f"--env.reference_path={tmp_path / 'ref'}",
        f"--env.token_encoder_path={tmp_path / 'tok'}",
    ]
    cfg = parse_or_exit(TorlOnlineConfig, args=[*flags, "--mode=learner", "--seed=4"])
    assert isinstance(cfg.env, RealRobotEnvConfig) and cfg.env.robot.type == "piper_pika"
    assert cfg.eval_episodes == 0  # on a robot; 30 on a sim env
    env, reference, dims = cfg.build()
    assert isinstance(env, _HardwareFree) and reference is None and dims.z_vla == 24
    assert parse_or_exit(TorlOnlineConfig, args=["--env.type=toy_latch"]).eval_episodes == 30


def test_estimator_routed_reference_marks_the_window_from_the_gate():
    from types import SimpleNamespace

    from lerobot_torl.rl.online.robot import EstimatorRoutedReference
    from lerobot_torl.rl.stage.gate import RouteGate, default_route_map

    from .conftest import random_query

    labels = ("base", "cup_insert", "latch_lock")
    predictions = iter([("latch_lock", 0.95), ("latch_lock", 0.97), ("base", 0.99), ("base", 0.5)])
    gate = RouteGate(default_route_map(labels, ("latch_lock",)))  # threshold 0.9, two consecutive chunks

    class Router:
        model = SimpleNamespace(cfg=SimpleNamespace(stage_labels=labels, use_vla_token=True))
        seen = []

        def reset(self):
            gate.reset()

        def route(self, proprio, wrench, history, z_vla):
            self.seen.append(z_vla)
            label, confidence = next(predictions)
            return gate.update(label, confidence), label, confidence

    rng = np.random.default_rng(0)
    queries = [random_query(rng) for _ in range(4)]
    reference = SimpleNamespace(reset=lambda: None, query=lambda obs: queries[obs["i"]])
    routed = EstimatorRoutedReference(reference, Router(), "latch_lock")
    routed.reset()
    windows = []
    for i in range(4):
        obs = {"i": i}
        assert routed.query(obs) is queries[i]  # the reference's query, untouched (one reference call)
        windows.append((obs["in_window"], obs["stage_index"]))
    # the gate accepts latch_lock only on its second confident chunk; one confident base chunk keeps it
    assert windows == [(False, 2), (True, 2), (True, 0), (True, 0)]
    np.testing.assert_array_equal(Router.seen[0], queries[0].z_vla)
