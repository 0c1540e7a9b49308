"""The README's main job on its --quick preset: the whole pipeline (record, train x2, token encoder, stage
estimator, online refinement, deployable policy, protocol, report) through the real CLIs."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_quick_demo_runs_every_stage_and_writes_a_report_with_tables(tmp_path):
    out = tmp_path / "demo_output"
    env = {**os.environ, "HF_LEROBOT_HOME": str(tmp_path / "home"), "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1"}
    result = subprocess.run([sys.executable, "-m", "lerobot_torl.demo", "--quick", "--out", str(out)],
                            capture_output=True, text=True, env=env, cwd=tmp_path, timeout=900)
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-4000:]
    assert re.search(r"\[1/\d+\] record scripted demonstrations .*ETA", result.stdout), "progress display with ETA"

    state = json.loads((out / "pipeline.json").read_text())
    assert [s["status"] for s in state[:-1]] == ["ok"] * (len(state) - 1)
    report = (out / "report.md").read_text()
    # our rows of the main table have a success count for every scored subtask
    for method in ("pi0.5 (fusion=none)", "TORL-VLA w/o RL (fusion=torl)"):
        assert re.search(rf"\| {re.escape(method)} \| \d+/1 \| \d+/1 \| \d+/1 \|", report), method
    assert re.search(r"\| TORL-VLA \(latch refined\) \| — \| \d+/1 \| — \|", report)
    assert "| TORL-VLA | 30/30 | 29/30 | 30/30 | 28/30 | 165.45 | 21 |" in report  # the paper's rows, labelled
    assert "small CPU run" in report and "### Failures by name" in report
    assert re.search(r"\| torl \| \d+ \| \d+ \|", report), "online refinement statistics"
    assert "Confusion (rows = ground truth" in report
    assert "lerobot-train --policy.type=torl_reference" in report  # the exact commands
    for plot in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", report):
        assert (out / plot).is_file(), plot
    runs = sorted(p.name for p in (out / "eval").glob("*.json"))
    assert len(runs) == 3, runs
