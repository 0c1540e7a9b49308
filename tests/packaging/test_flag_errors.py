"""A wrong flag ends in one line that names it and what is allowed, from LeRobot's CLIs and ours alike, and
nothing is written: no draccus "Couldn't instantiate class", no traceback, no output directory."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

BIN = Path(sys.executable).parent


def _start(args: list[str], cwd: Path) -> subprocess.Popen:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1", "MUJOCO_GL": "egl"}
    return subprocess.Popen(
        [str(BIN / args[0]), *args[1:]],
        cwd=cwd,
        env=env,
        text=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )


@pytest.mark.slow
def test_real_clis_name_the_wrong_flag_and_write_nothing(tmp_path):
    cases = {
        "policy": (
            [
                "lerobot-train",
                "--policy.type=torl_reference",
                "--policy.fusion=torll",
                "--dataset.repo_id=local/none",
                f"--dataset.root={tmp_path / 'no_dataset'}",
                "--policy.push_to_hub=false",
                f"--output_dir={tmp_path / 'train'}",
            ],
            "--policy.fusion='torll' is not one of ['torl', 'ta_vla', 'forcevla', 'none']",
        ),
        "env": (
            [
                "lerobot-eval",
                "--env.type=torl_latchbox",
                "--env.task=cupboard",
                "--policy.type=torl_scripted",
                f"--output_dir={tmp_path / 'eval'}",
            ],
            "--env.task='cupboard' is not a latch-box task; expected one of ['coffee_cup', 'latch', 'egg', 'full_task']",
        ),
        "schedule": (
            [
                "torl-online",
                "--env.type=toy_latch",
                "--schedule.total_chunks=-5",
                f"--output_dir={tmp_path / 'online'}",
            ],
            "torl-online: error: --schedule.total_chunks must be in [1, inf], got -5",
        ),
    }
    # In parallel: each CLI spends most of its time importing torch and lerobot before it reads a flag.
    procs = {name: _start(args, tmp_path) for name, (args, _) in cases.items()}
    for name, proc in procs.items():
        out, err = proc.communicate(timeout=300)
        want = cases[name][1]
        assert proc.returncode in (1, 2), (name, proc.returncode, err[-2000:])
        assert want in err, (name, err[-2000:])
        assert "Traceback" not in err + out and "Couldn't instantiate" not in err, (name, err[-2000:])
    assert sorted(p.name for p in tmp_path.iterdir()) == [], "a rejected flag must not create any output"


@pytest.mark.parametrize(
    "flag, message",
    [
        (
            "--env.type=torl_latchbox --env.reference_path=outputs/missing/pretrained_model",
            "--env.reference_path='outputs/missing/pretrained_model': no such directory",
        ),
        (
            "--env.type=torl_latchbox --env.token_encoder_path=lerobot/encoder",
            "--env.token_encoder_path='lerobot/encoder': no such directory",
        ),
        ("--learner.gamma=1.5", "--learner.gamma must be in (0.0, 1.0], got 1.5"),
        ("--learner.batch_size=0", "--learner.batch_size must be in [1, inf], got 0"),
        ("--schedule.warmup_chunks=-1", "--schedule.warmup_chunks must be in [0, inf], got -1"),
        ("--eval_episodes=-3", "--eval_episodes must be in [0, inf], got -3"),
        ("--learner_port=70000", "--learner_port must be in [1, 65535], got 70000"),
        (
            "--stage=latch",
            "--stage='latch' is not one of ['cup_insert', 'latch_lock', 'egg_grasp', 'egg_place']",
        ),
        ("--env.z_vla_dim=0", "--env.z_vla_dim must be in [1, inf], got 0"),
    ],
)
def test_torl_online_range_checks_every_run_number_before_creating_the_output(
    tmp_path, capsys, flag, message
):
    from lerobot_torl.rl.online import cli as online_cli

    flags = flag.split() if flag.startswith("--env.type") else ["--env.type=toy_latch", flag]
    with pytest.raises(SystemExit) as excinfo:
        online_cli.main([*flags, f"--output_dir={tmp_path / 'run'}"])
    assert excinfo.value.code == 2
    assert f"torl-online: error: {message}" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_local_looking_paths_are_checked_before_they_are_read_as_hub_repo_ids(tmp_path, monkeypatch):
    from lerobot_torl.config_errors import ConfigError, check_dir_or_repo

    monkeypatch.chdir(tmp_path)
    (tmp_path / "outputs" / "ref").mkdir(parents=True)
    check_dir_or_repo("--x", "outputs/ref")  # exists
    check_dir_or_repo("--x", "lerobot/pi05_base")  # a repo id: no local "lerobot" directory here
    for local in ("outputs/missing", "./ref", "/nonexistent/ref", "~/nonexistent_ref_dir", "a/b/c"):
        with pytest.raises(ConfigError, match=r"--x=.*no such directory"):
            check_dir_or_repo("--x", local)


def test_parse_subcommand_or_exit_builds_each_commands_own_config(capsys):
    from dataclasses import dataclass

    from lerobot_torl.config_errors import check_range, parse_subcommand_or_exit

    @dataclass
    class A:
        n: int = 1

        def __post_init__(self):
            check_range("--n", self.n, low=1)

    @dataclass
    class B:
        name: str = "b"

    configs = {"a": A, "b": B}
    assert parse_subcommand_or_exit(configs, ["a", "--n=3"], prog="tool") == ("a", A(n=3))
    assert parse_subcommand_or_exit(configs, ["b"], prog="tool") == ("b", B())
    for args, code, stream, text in (
        (["--help"], 0, "out", "usage: tool {a,b} [--flag=value ...]"),
        ([], 2, "err", "tool: error: usage: tool {a,b}"),
        (["c"], 2, "err", "tool: error: usage: tool {a,b}"),
        (["a", "--n=0"], 2, "err", "tool a: error: --n must be in [1, inf], got 0"),
        (["b", "--n=2"], 2, "err", "unrecognized arguments: --n=2"),
    ):
        with pytest.raises(SystemExit) as excinfo:
            parse_subcommand_or_exit(configs, args, prog="tool", description="about the tool")
        captured = capsys.readouterr()
        assert excinfo.value.code == code, args
        assert text in getattr(captured, stream), (args, captured)
    with pytest.raises(SystemExit):
        parse_subcommand_or_exit(configs, ["-h"], prog="tool", description="about the tool")
    assert "about the tool" in capsys.readouterr().out
