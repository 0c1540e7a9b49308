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
    MODELS_ROOT,
    PRESETS,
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


def test_from_scratch_trains_every_reference_with_the_shipped_recipe_and_runs_the_rest_from_them(tmp_path):
    preset = PRESETS["default"]
    stages = build_pipeline(preset, tmp_path, from_scratch=True).stages
    commands = [" ".join(c) for stage in stages for c in stage.commands]
    trains = [c for c in commands if "lerobot-train" in c]
    assert len(trains) == 2 * len(SUBTASKS)
    for c in trains:
        assert f"--steps={preset.recipe_steps}" in c and "--policy.type=torl_reference" in c
    record = next(s for s in stages if s.name == "record scripted demonstrations")
    assert all(f"--dataset.num_episodes={preset.recipe_episodes}" in " ".join(c) for c in record.commands)
    shipped_here = [c for c in commands if "ship_model.py" in c]
    assert any("latch_torl" in c and "contact_n_action_steps=5" in c for c in shipped_here)
    assert not any("latch_none" in c and "contact_n_action_steps" in c for c in shipped_here)  # touch-blind
    # everything downstream uses the references trained here, none of the shipped ones
    downstream = [
        c for c in commands if "torl-online" in c or "torl-eval protocol" in c or "torl-deploy" in c
    ]
    assert downstream and not any(str(MODELS_ROOT) in c for c in downstream)
    assert any(str(tmp_path / "references" / "latch_torl") in c for c in downstream)


def test_from_scratch_refuses_a_preset_too_short_to_train_a_reference(capsys):
    from lerobot_torl.demo import main

    with pytest.raises(SystemExit) as exit_info:
        main(["--quick=true", "--from_scratch=true", "--output_dir=unused"])
    assert exit_info.value.code == 2
    assert "--from_scratch=true trains references for the preset's 6 steps" in capsys.readouterr().err


def test_demo_flags_are_draccus_and_the_report_stage_reuses_them(tmp_path, capsys):
    from lerobot_torl.demo import main

    stages = build_pipeline(PRESETS["default"], tmp_path, from_scratch=True).stages
    report = next(s for s in stages if s.name == "report").commands[0]
    assert report[-4:] == ["report", f"--output_dir={tmp_path}", "--preset=default", "--from_scratch=true"]
    dataset = " ".join(
        next(s for s in stages if s.name == "merge, validate and plot the dataset").commands[-1]
    )
    assert "plot --dataset.root=" in dataset and "--episode_index=60 --output_path=" in dataset
    for argv, message in (
        (["--out", "x"], "unrecognized arguments: --out x"),
        (["--preset=fast"], "--preset='fast' is not one of ['default', 'quick']"),
        (["bogus"], "unknown command 'bogus'"),
    ):
        with pytest.raises(SystemExit) as exit_info:
            main(argv)
        assert exit_info.value.code == 2 and message in capsys.readouterr().err
