"""The README's main job on its quick preset (--quick=true): the whole pipeline from the shipped references
(record, token encoder, stage estimator, online refinement, deployable policy, protocol, report) through the real
CLIs; and what --from_scratch=true adds (the shipped recipe's training runs) without running them."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from lerobot_torl.demo import (
    MODEL_TASK_NAMES,
    MODELS_ROOT,
    PRESETS,
    RECIPES,
    SHIPPED_REFINED,
    SUBTASKS,
    build_pipeline,
    shipped_reference,
)

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_quick_demo_runs_every_stage_and_writes_a_report_with_tables(tmp_path):
    out = tmp_path / "demo_output"
    env = {**os.environ, "HF_LEROBOT_HOME": str(tmp_path / "home"), "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1"}
    result = subprocess.run(
        [sys.executable, "-m", "lerobot_torl.demo", "--quick=true", f"--output_dir={out}"],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=900,
    )
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-4000:]
    assert re.search(r"\[1/\d+\] record scripted demonstrations .*ETA", result.stdout), (
        "progress display with ETA"
    )

    state = json.loads((out / "pipeline.json").read_text())
    assert [s["status"] for s in state[:-1]] == ["ok"] * (len(state) - 1)
    report = (out / "report.md").read_text()
    # our rows of the main table: a success count for every subtask with a shipped reference, — elsewhere
    for method, fusion in (("pi0.5 (fusion=none)", "none"), ("TORL-VLA w/o RL (fusion=torl)", "torl")):
        cells = [r"\d+/1" if shipped_reference(task, fusion) else "—" for task in SUBTASKS]
        assert re.search(rf"\| {re.escape(method)} \| " + r" \| ".join(cells) + r" \|", report), method
    assert "Starts from the references shipped under `models/latchbox/`" in report
    assert re.search(r"\| TORL-VLA \(latch refined\) \| — \| \d+/1 \| — \|", report)
    assert (
        "| TORL-VLA | 30/30 | 29/30 | 30/30 | 28/30 | 165.45 | 21 |" in report
    )  # the paper's rows, labelled
    assert "small CPU run" in report and "### Failures by name" in report
    assert re.search(r"\| torl \| \d+ \| \d+ \|", report), "online refinement statistics"
    assert "Confusion (rows = ground truth" in report
    assert f"torl-eval protocol --policy.path={MODELS_ROOT / 'latch_torl'}" in report  # the exact commands
    assert "lerobot-train --policy.type" not in report  # nothing is trained by default
    for plot in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", report):
        assert (out / plot).is_file(), plot
    runs = sorted(p.relative_to(out / "eval").as_posix() for p in (out / "eval").rglob("*.json"))
    shipped = sum(
        shipped_reference(task, fusion) is not None for task in SUBTASKS for fusion in ("torl", "none")
    )
    shipped += SHIPPED_REFINED.is_dir()  # the shipped refined policy is scored beside this run's own
    assert len(runs) == shipped + 1 and "latch/TORL-VLA_latch_refined.json" in runs, runs
    if SHIPPED_REFINED.is_dir():
        assert "latch/TORL-VLA_shipped_latch_refiner.json" in runs, runs
        assert re.search(r"\| TORL-VLA \(shipped latch refiner\) \| — \| \d+/1 \| — \|", report)


def test_from_scratch_trains_every_reference_with_its_subtasks_shipped_recipe_and_runs_the_rest_from_them(
    tmp_path,
):
    stages = build_pipeline(PRESETS["default"], tmp_path, from_scratch=True).stages
    commands = [" ".join(c) for stage in stages for c in stage.commands]
    trains = [c for c in commands if "lerobot-train" in c]
    assert len(trains) == 2 * len(SUBTASKS)
    record = next(s for s in stages if s.name == "record scripted demonstrations")
    for task in SUBTASKS:
        recipe = RECIPES[task]
        recorded = next(" ".join(c) for c in record.commands if f"--env.task={task} " in " ".join(c))
        assert f"--dataset.num_episodes={recipe.episodes}" in recorded
        assert all(flag in recorded for flag in recipe.record_flags)
        for fusion in ("torl", "none"):
            name = f"{MODEL_TASK_NAMES[task]}_{fusion}"
            train = next(c for c in trains if f"--output_dir={tmp_path / 'train' / name} " in c)
            assert f"--policy.fusion={fusion}" in train and f"--steps={recipe.steps}" in train
            assert all(flag in train for flag in recipe.policy_flags)
            ship = next(c for c in commands if "ship_model.py" in c and f"references/{name}" in c)
            assert f"checkpoints/{recipe.kept_step:06d}/pretrained_model" in ship
            assert ("contact_n_action_steps=5" in ship) == (fusion == "torl" and recipe.contact_replanning)
    # egg_torl's card: corrective demonstrations, the state on the expert, the 2000-step checkpoint of 4000
    egg = RECIPES["egg"]
    assert (
        "--execution_noise=0.01" in egg.record_flags and "--policy.state_to_expert=true" in egg.policy_flags
    )
    assert (egg.steps, egg.kept_step, RECIPES["latch"].kept_step) == (4000, 2000, 8000)
    # everything downstream uses the references trained here, none of the shipped ones
    downstream = [
        c for c in commands if "torl-online" in c or "torl-eval protocol" in c or "torl-deploy" in c
    ]
    assert downstream and not any(str(MODELS_ROOT) in c for c in downstream)
    assert any(str(tmp_path / "references" / "latch_torl") in c for c in downstream)


def test_from_scratch_refuses_the_quick_preset(capsys):
    from lerobot_torl.demo import main

    with pytest.raises(SystemExit) as exit_info:
        main(["--quick=true", "--from_scratch=true", "--output_dir=unused"])
    assert exit_info.value.code == 2
    assert "runs with the default preset, not --preset=quick" in capsys.readouterr().err


def test_demo_flags_are_draccus_and_the_report_stage_reuses_them(tmp_path, capsys):
    from lerobot_torl.demo import main

    stages = build_pipeline(PRESETS["default"], tmp_path, from_scratch=True).stages
    report = next(s for s in stages if s.name == "report").commands[0]
    assert report[-4:] == ["report", f"--output_dir={tmp_path}", "--preset=default", "--from_scratch=true"]
    dataset = " ".join(
        next(s for s in stages if s.name == "merge, validate and plot the dataset").commands[-1]
    )
    first_latch = RECIPES["coffee_cup"].episodes  # the merged dataset's first latch demonstration
    assert "plot --dataset.root=" in dataset and f"--episode_index={first_latch} --output_path=" in dataset
    for argv, message in (
        (["--out", "x"], "unrecognized arguments: --out x"),
        (["--preset=fast"], "--preset='fast' is not one of ['default', 'quick']"),
        (["bogus"], "unknown command 'bogus'"),
    ):
        with pytest.raises(SystemExit) as exit_info:
            main(argv)
        assert exit_info.value.code == 2 and message in capsys.readouterr().err
