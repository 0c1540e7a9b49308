"""The real CLIs: lerobot-train (train, checkpoint, resume, variant flags), accelerate with two gloo CPU processes
and lerobot-eval on the sim twin as subprocesses; torl-token-encoder through its main()."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest
import torch

from tests.helpers.policy_helpers import REPO_ID, SMALL_CLI, VENV_BIN, run_cli, training_batch

pytestmark = pytest.mark.slow  # lerobot-train / lerobot-eval subprocesses: outside make test-fast

ROOT = Path(__file__).resolve().parents[2]
STEP_LOG = re.compile(r"step:(\d+) .*? loss:([0-9.]+)")


def _train(dataset: Path, out: Path, *extra: str, steps: int = 3, launcher: list[str] | None = None):
    args = [
        *(launcher or [str(VENV_BIN / "lerobot-train")]),
        *SMALL_CLI,
        f"--dataset.repo_id={REPO_ID}",
        f"--dataset.root={dataset}",
        f"--output_dir={out}",
        f"--steps={steps}",
        "--batch_size=4",
        "--num_workers=0",
        "--wandb.enable=false",
        "--seed=7",
        *extra,
    ]
    result = run_cli(args, cwd=ROOT)
    return result.stdout + result.stderr


def _losses(log: str) -> dict[int, float]:
    return {int(s): float(v) for s, v in STEP_LOG.findall(log)}


@pytest.fixture(scope="module")
def trained_checkpoint(synthetic_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("train") / "run"
    log = _train(
        synthetic_dataset,
        out,
        "--policy.optimizer_lr=1e-3",
        "--policy.scheduler_warmup_steps=0",
        "--log_freq=5",
        "--save_freq=10",
        steps=20,
    )
    return out, log


def test_lerobot_train_learns_checkpoints_and_resumes(trained_checkpoint, synthetic_dataset):
    out, log = trained_checkpoint
    losses = _losses(log)
    assert sorted(losses) == [5, 10, 15, 20], log[-3000:]
    assert (losses[15] + losses[20]) / 2 < losses[5], f"loss did not decrease: {losses}"
    for step in ("000010", "000020"):
        model_dir = out / "checkpoints" / step / "pretrained_model"
        assert (model_dir / "model.safetensors").is_file() and (
            model_dir / "policy_preprocessor.json"
        ).is_file()
    assert (out / "checkpoints" / "last").resolve().name == "000020"
    config = json.loads((out / "checkpoints/last/pretrained_model/config.json").read_text())
    assert config["type"] == "torl_reference" and config["backbone"] == "small" and config["fusion"] == "torl"

    # Resume from a copy (the fixture's run stays as it was for the other tests).
    resumed = out.parent / "resumed"
    shutil.copytree(out, resumed, symlinks=True)
    train_config = resumed / "checkpoints/last/pretrained_model/train_config.json"
    data = json.loads(train_config.read_text())
    data["output_dir"] = str(resumed)
    train_config.write_text(json.dumps(data))
    result = run_cli(
        [
            str(VENV_BIN / "lerobot-train"),
            f"--config_path={train_config}",
            "--resume=true",
            "--steps=25",
            "--log_freq=5",
            "--save_freq=25",
        ],
        cwd=ROOT,
    )
    resumed_losses = _losses(result.stdout + result.stderr)
    assert sorted(resumed_losses) == [25], "resume must continue at step 21, not restart"
    assert (resumed / "checkpoints/000025/pretrained_model/model.safetensors").is_file()


# ta_vla and forcevla train through the same factory path in test_modeling.py (every variant, every parameter
# used); here the CLI flags themselves: the baseline, and all four torl ablation switches in one run.
@pytest.mark.parametrize(
    "variant",
    [
        ["--policy.fusion=none"],
        [
            "--policy.use_history_token=false",
            "--policy.predict_future_wrench=false",
            "--policy.use_moe=false",
            "--policy.use_bypass=false",
        ],
    ],
    ids=["none", "torl_all_ablations"],
)
def test_lerobot_train_runs_variant_flags(variant, synthetic_dataset, tmp_path):
    log = _train(synthetic_dataset, tmp_path / "run", *variant, "--log_freq=1", "--save_freq=3")
    assert sorted(_losses(log)) == [1, 2, 3]
    config = json.loads((tmp_path / "run/checkpoints/last/pretrained_model/config.json").read_text())
    for flag in variant:
        key, value = flag.removeprefix("--policy.").split("=")
        assert str(config[key]).lower() == value
    assert "wrench_loss:" not in log  # neither predicts future wrench
    assert ("bypass_alpha" in log) is False


def test_lerobot_train_averages_the_weights_every_step_and_resume_continues_the_average(
    synthetic_dataset, tmp_path
):
    from safetensors.torch import load_file

    out = tmp_path / "ema"
    _train(synthetic_dataset, out, "--policy.ema_decay=0.9", "--log_freq=1", "--save_freq=3")
    state = load_file(str(out / "checkpoints/000003/pretrained_model/model.safetensors"))
    assert state["ema.updates"].item() == 3  # lerobot-train called policy.update() after each optimiser step
    average, trained = state["ema.model__action_out_proj__weight"], state["model.action_out_proj.weight"]
    assert average.shape == trained.shape and not torch.equal(average, trained)
    train_config = out / "checkpoints/last/pretrained_model/train_config.json"
    run_cli(
        [str(VENV_BIN / "lerobot-train"), f"--config_path={train_config}", "--resume=true", "--steps=5"],
        cwd=ROOT,
    )
    resumed = load_file(str(out / "checkpoints/000005/pretrained_model/model.safetensors"))
    assert resumed["ema.updates"].item() == 5


def test_accelerate_two_gloo_processes_without_unused_parameters(synthetic_dataset, tmp_path):
    launcher = [
        str(VENV_BIN / "accelerate"),
        "launch",
        "--multi_gpu",
        "--num_processes=2",
        "--num_machines=1",
        "--mixed_precision=no",
        "--dynamo_backend=no",
        "-m",
        "lerobot.scripts.lerobot_train",
    ]
    log = _train(
        synthetic_dataset,
        tmp_path / "ddp",
        "--log_freq=2",
        "--save_freq=4",
        "--batch_size=2",
        steps=4,
        launcher=launcher,
    )
    assert "Effective batch size: 2 x 2 = 4" in log
    # DDP's reducer itself reports that every parameter received a gradient (LeRobot sets find_unused_parameters).
    assert log.count("did not find any unused parameters") == 2
    assert sorted(_losses(log)) == [2, 4]
    assert (tmp_path / "ddp/checkpoints/000004/pretrained_model/model.safetensors").is_file()


def test_lerobot_eval_runs_the_checkpoint_on_the_sim_twin(trained_checkpoint, tmp_path):
    out, _ = trained_checkpoint
    result = run_cli(
        [
            str(VENV_BIN / "lerobot-eval"),
            f"--policy.path={out}/checkpoints/last/pretrained_model",
            "--env.type=torl_latchbox",
            "--env.task=latch",
            "--env.episode_length=12",
            "--eval.n_episodes=1",
            "--eval.batch_size=1",
            "--eval.use_async_envs=false",
            f"--output_dir={tmp_path / 'eval'}",
        ],
        cwd=ROOT,
    )
    info = json.loads((tmp_path / "eval/eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 1, result.stdout[-2000:]


def test_token_encoder_cli_trains_and_loads_frozen(trained_checkpoint, synthetic_dataset, tmp_path, capsys):
    from lerobot.policies.factory import make_pre_post_processors

    from lerobot_torl.policies.torl_reference.modeling_torl_reference import TorlReferencePolicy
    from lerobot_torl.policies.torl_reference.token_encoder import VLATokenEncoder

    out, _ = trained_checkpoint
    model_dir = out / "checkpoints/last/pretrained_model"
    from lerobot_torl.policies.torl_reference.token_encoder_cli import main

    main(
        [
            "train",
            f"--policy.path={model_dir}",
            f"--dataset.root={synthetic_dataset}",
            f"--output_dir={tmp_path / 'enc'}",
            "--steps=8",
            "--batch_size=4",
            "--lr=1e-3",
        ]
    )
    printed = capsys.readouterr().out
    first, last = map(
        float, re.search(r"reconstruction_loss first=([0-9.]+) last=([0-9.]+)", printed).groups()
    )
    assert last < first
    encoder = VLATokenEncoder.load(tmp_path / "enc")
    assert not any(p.requires_grad for p in encoder.parameters())
    policy = TorlReferencePolicy.from_pretrained(model_dir)
    pre, _ = make_pre_post_processors(policy.config, pretrained_path=str(model_dir))
    raw = training_batch(synthetic_dataset, policy, (3, 40))
    raw.pop("index")
    query = policy.reference_query(pre(raw), token_encoder=encoder)
    assert query.z_vla.shape == (2, policy.model.vlm_width)
    assert not torch.allclose(query.z_vla[0], query.z_vla[1])


def test_token_encoder_cli_help_and_bad_path(tmp_path, capsys):
    from lerobot_torl.policies.torl_reference.token_encoder_cli import main

    with pytest.raises(SystemExit) as exit_info:
        main(["train", "--help"])
    assert exit_info.value.code == 0
    help_text = capsys.readouterr().out
    assert "--policy.path" in help_text and "--dataset.root" in help_text
    with pytest.raises(SystemExit) as exit_info:
        main(
            [
                "train",
                f"--policy.path={tmp_path}",
                f"--dataset.root={tmp_path}",
                f"--output_dir={tmp_path / 'o'}",
            ]
        )
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "--policy.path" in err and "no config.json" in err
