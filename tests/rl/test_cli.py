"""Console scripts end to end on real files: torl-stage (LeRobot dataset and feature file), torl-online
(built-in toy task) followed by torl-diagnose on what it wrote."""

import csv
import json

import numpy as np
import pytest
from safetensors.numpy import save_file

from lerobot_torl.data import schema
from lerobot_torl.data.io import DatasetWriter
from lerobot_torl.eval import diagnose_cli
from lerobot_torl.rl.online import cli as online_cli
from lerobot_torl.rl.stage import cli as stage_cli


def stage_dataset(root, episodes=6, frames=60, seed=0):
    """Frames 0-19 base, 20-39 cup_insert, 40-59 latch_lock; state and wrench move with the stage."""
    rng = np.random.default_rng(seed)
    with DatasetWriter(root, "local/stages", schema.SchemaOptions(cameras=(), use_videos=False)) as writer:
        for _ in range(episodes):
            for t in range(frames):
                stage = t // 20
                writer.add_frame(
                    schema.Frame(
                        state=rng.normal(0, 0.1, 7) + stage,
                        wrench=rng.normal(0, 0.1, 12) + 2.0 * (stage == 2),
                        action=np.zeros(7),
                        stage=stage,
                    ),
                    task="latch",
                )
            writer.save_episode()


def test_torl_stage_train_and_eval_on_a_lerobot_dataset(tmp_path, capsys):
    stage_dataset(tmp_path / "ds")
    metrics = stage_cli.main(
        [
            "train",
            f"--dataset.root={tmp_path / 'ds'}",
            f"--output_dir={tmp_path / 'est'}",
            "--use_vla_token=false",
            "--epochs=40",
            "--held_out=0.34",
        ]
    )
    out = capsys.readouterr().out
    assert "confusion" in out and "latch_lock" in out
    # 6 chunks per episode (60 frames / K=10), 2 held-out episodes
    assert metrics["num_chunks"] == 12 and len(metrics["held_out_episodes"]) == 2
    assert metrics["accuracy"] > 0.8
    assert (tmp_path / "est" / "metrics.json").is_file()
    again = stage_cli.main(
        ["eval", f"--estimator_path={tmp_path / 'est'}", f"--dataset.root={tmp_path / 'ds'}"]
    )
    assert again["num_chunks"] == 36


def test_torl_stage_requires_z_vla_unless_disabled(tmp_path):
    stage_dataset(tmp_path / "ds", episodes=2)
    with pytest.raises(ValueError, match="use_vla_token"):
        stage_cli.main(
            ["train", f"--dataset.root={tmp_path / 'ds'}", f"--output_dir={tmp_path / 'est'}", "--epochs=1"]
        )


def test_torl_stage_train_on_feature_file_with_z_vla(tmp_path):
    rng = np.random.default_rng(0)
    n = 24 * 12
    stage = np.tile(np.repeat([0, 1, 2], 4), 24)
    z = rng.normal(size=(n, 16)).astype(np.float32) + 2.0 * stage[:, None]
    save_file(
        {
            "proprio": 0.1 * rng.normal(size=(n, 7)).astype(np.float32),
            "wrench": 0.1 * rng.normal(size=(n, 12)).astype(np.float32),
            "wrench_history": 0.1 * rng.normal(size=(n, 10, 12)).astype(np.float32),
            "z_vla": z,
            "stage": stage.astype(np.int64),
            "episode": np.repeat(np.arange(24), 12),
        },
        str(tmp_path / "f.safetensors"),
    )
    metrics = stage_cli.main(
        [
            "train",
            f"--features_path={tmp_path / 'f.safetensors'}",
            f"--output_dir={tmp_path / 'est'}",
            "--epochs=60",
        ]
    )
    assert json.loads((tmp_path / "est" / "config.json").read_text())["dims"]["z_vla"] == 16
    assert metrics["accuracy"] > 0.8


@pytest.mark.slow
def test_torl_online_toy_then_diagnose(tmp_path):
    out = tmp_path / "run"
    summary = online_cli.main(
        [
            "--env.type=toy_latch",
            "--env.z_vla_dim=8",
            f"--output_dir={out}",
            "--schedule.warmup_chunks=20",
            "--schedule.warmup_updates=20",
            "--schedule.total_chunks=10",
            "--schedule.checkpoint_every=20",
            "--learner.batch_size=32",
            "--eval_episodes=2",
            "--wait_for_learner=true",
        ]
    )
    assert summary["learner_steps"] == 20 + 5 * summary["online_chunks"]
    assert summary["refiner_eval"]["trials"] == 2
    assert (out / "learning_curve.png").stat().st_size > 0
    assert json.loads((out / "summary.json").read_text())["variant"] == "torl"
    ckpts = sorted((out / "checkpoints").iterdir())
    report = diagnose_cli.main(
        [
            f"--replay_path={out / 'replay'}",
            f"--checkpoint_path={ckpts[-1]}",
            f"--actor_checkpoints=[{ckpts[0]}, {ckpts[-1]}]",
            f"--episode_log={out}",
        ]
    )
    assert report["num_chunks"] == summary["online_chunks"] + summary["warmup_chunks"]
    assert {row["critic_action"] for row in report["table7"]} == {
        f"{c}/{a}" for c in ("q_task", "q_ic") for a in ("data", "ref", "phi")
    }
    assert report["table9"]["all"]["episodes"] > 0
    online_rows = [
        r for r in csv.DictReader((out / "episodes.csv").read_text().splitlines()) if r["phase"] == "online"
    ]
    assert report["table9_episodes"]["all"]["episodes"] == len(online_rows)
    assert report["table9_episodes"]["all"]["success_rate"] == sum(
        r["success"] == "True" for r in online_rows
    ) / len(online_rows)
    scored = online_cli.main(
        [
            "--env.type=toy_latch",
            "--env.z_vla_dim=8",
            f"--output_dir={out}",
            "--eval_only=true",
            "--eval_episodes=2",
        ]
    )
    assert (
        scored["learner_steps"] == summary["learner_steps"]
        and scored["online_chunks"] == summary["online_chunks"]
    )
    assert (out / "eval.json").is_file()


def test_torl_online_rejects_bad_variant(tmp_path, capsys):
    with pytest.raises(SystemExit) as excinfo:
        online_cli.main(["--env.type=toy_latch", "--variant=sac", f"--output_dir={tmp_path / 'run'}"])
    assert excinfo.value.code == 2
    err = capsys.readouterr().err
    assert "--variant='sac' is not one of" in err and "no_ic_critic" in err and "Traceback" not in err
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    "flags, message",
    [
        ([], "give --env.estimator_path=<torl-stage output>, or --env.routing=ground_truth"),
        (["--env.routing=estimator"], "--env.routing=estimator needs --env.estimator_path"),
        (["--env.routing=oracle"], "--env.routing='oracle' is not one of ['estimator', 'ground_truth']"),
    ],
)
def test_torl_online_on_the_twin_asks_how_to_route_before_writing(tmp_path, capsys, flags, message):
    # No silent ground-truth routing: the deployed policy routes by the estimator, so the twin must be told which.
    with pytest.raises(SystemExit) as excinfo:
        online_cli.main(["--env.type=torl_latchbox", *flags, f"--output_dir={tmp_path / 'run'}"])
    assert excinfo.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err, err
    assert not (tmp_path / "run").exists()


def test_torl_online_twin_task_must_hold_the_stage(tmp_path, capsys):
    # --env.task defaults to coffee_cup, as in lerobot-eval; --stage=latch_lock (the default) needs latch or full_task.
    with pytest.raises(SystemExit) as excinfo:
        online_cli.main(
            ["--env.type=torl_latchbox", "--env.routing=ground_truth", f"--output_dir={tmp_path / 'run'}"]
        )
    assert excinfo.value.code == 2
    err = capsys.readouterr().err
    assert "--env.task=coffee_cup has no latch_lock stage" in err and "--env.task=latch or full_task" in err
    assert not (tmp_path / "run").exists()
