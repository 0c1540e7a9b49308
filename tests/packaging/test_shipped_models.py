"""The trained policies shipped under models/ (references, and the refined torl policy with its parts): LeRobot's pretrained_model layout, nothing machine-specific,
and a plain `lerobot-eval --policy.path=models/...` (the model card's command) runs and scores them."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MODELS = ROOT / "models" / "latchbox"
BIN = Path(sys.executable).parent
SHIPPED = sorted(p.parent for p in MODELS.glob("*/config.json"))
LAYOUT = (
    "config.json",
    "model.safetensors",
    "policy_preprocessor.json",
    "policy_postprocessor.json",
    "README.md",
)


def test_references_are_shipped():
    names = {p.name for p in SHIPPED}
    assert {"latch_torl", "latch_none"} <= names, f"models/latchbox holds {sorted(names)}"


@pytest.mark.parametrize("model", SHIPPED, ids=lambda p: p.name)
def test_shipped_model_has_the_layout_and_no_machine_paths(model):
    for name in LAYOUT:
        assert (model / name).is_file(), f"{model}/{name} missing"
    total = sum(p.stat().st_size for p in model.rglob("*") if p.is_file())
    assert total < 25e6, f"{model} is {total / 1e6:.1f} MB"
    for path in model.rglob("*.json"):
        text = path.read_text()
        for marker in ("/tmp/", "/work/", "/home/", "/root/"):
            assert marker not in text, f"{path} holds the machine path {marker!r}"
    card = (model / "README.md").read_text()
    assert "lerobot-eval" in card and "held-out" in card


def _flag_value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


@pytest.mark.parametrize("fusion", ["torl", "none"])
def test_the_demo_retrains_each_shipped_reference_with_the_flags_it_was_trained_with(fusion):
    """--from_scratch=true reruns RECIPES: every --policy.* flag of a subtask's recipe must be what the shipped
    reference's config.json holds, and the kept checkpoint's execution settings what ship_model.py wrote."""
    from lerobot_torl.demo import RECIPES, SUBTASKS, shipped_reference

    checked = 0
    for task in SUBTASKS:
        model = shipped_reference(task, fusion)
        if model is None:
            continue
        config = json.loads((model / "config.json").read_text())
        for flag in RECIPES[task].policy_flags:
            key, value = flag.removeprefix("--policy.").split("=", 1)
            assert config[key] == _flag_value(value), f"{model.name}: {key}={config[key]!r}, recipe {flag}"
        for setting in RECIPES[task].execution(fusion):
            key, value = setting.split("=", 1)
            assert config[key] == _flag_value(value), (
                f"{model.name}: {key}={config[key]!r}, shipped with {setting}"
            )
        assert config["fusion"] == fusion, model.name
        checked += 1
    assert checked, f"no shipped fusion={fusion} reference"


def test_the_refined_policy_ships_with_its_parts_and_names_the_reference_beside_it():
    config = json.loads((MODELS / "latch_torl_refined" / "config.json").read_text())
    assert config["type"] == "torl" and config["reference_path"] == "../latch_torl"
    for part in (config["token_encoder_path"], config["estimator_path"], *config["refiners"].values()):
        assert not Path(part).is_absolute() and (MODELS / "latch_torl_refined" / part).is_dir(), part
    assert set(config["refiners"]) == {"latch_lock"}


@pytest.mark.slow
@pytest.mark.parametrize("name", ["latch_torl", "latch_torl_refined"])
def test_lerobot_eval_scores_a_shipped_policy(tmp_path, name):
    model = MODELS / name
    out = tmp_path / "eval"
    env = dict(
        os.environ,
        HF_HUB_OFFLINE="1",
        HF_LEROBOT_HOME=str(tmp_path / "lerobot"),
        WANDB_MODE="disabled",
        MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"),
    )
    config = json.loads((model / "config.json").read_text())
    cmd = [
        str(BIN / "lerobot-eval"),
        f"--policy.path={model.relative_to(ROOT)}",
        "--policy.device=cpu",
        "--env.type=torl_latchbox",
        "--env.task=latch",
        "--env.observation_height=48",
        "--env.observation_width=64",
        "--eval.n_episodes=2",
        "--eval.batch_size=1",
        "--seed=1010000",
        f"--output_dir={out}",
    ]
    result = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    info = json.loads((out / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 2
    assert 0.0 <= info["overall"]["pc_success"] <= 100.0
    if (
        config["type"] == "torl_reference"
    ):  # scored as shipped: the card's execution settings are in config.json
        assert config["n_action_steps"] == 50 and config["inference_noise_scale"] == 0.0
