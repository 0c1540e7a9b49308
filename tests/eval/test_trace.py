"""``torl-eval trace``: one trial step by step beside the scripted expert on the same scene."""

from __future__ import annotations

import numpy as np
import pytest


class _Biased:
    """The clean expert with a constant offset on the base joint's command: the expert servoes on the measured
    tool pose and corrects part of it, so its tool runs beside the unbiased path, up to ~13 mm off (egg, 0.05)."""

    def __init__(self, task: str, offset: float):
        from lerobot_torl.eval.scripted import ScriptedExpertActor

        self.expert, self.offset = ScriptedExpertActor(task), offset

    def reset(self):
        self.expert.reset()

    def act(self, observation, info):
        action = self.expert.act(observation, info).copy()
        action[0] += self.offset
        return action


def test_path_distance_is_time_free():
    from lerobot_torl.eval.trace import path_distance

    reference = np.stack([np.linspace(0, 0.1, 11), np.zeros(11), np.zeros(11)], axis=1)
    slower = reference[np.repeat(np.arange(11), 2)]  # the same path at half the speed
    np.testing.assert_allclose(path_distance(slower, reference), 0.0)
    beside = reference + np.array([0.0, 0.02, 0.0])
    np.testing.assert_allclose(path_distance(beside, reference), 0.02)


@pytest.mark.slow
def test_trace_shows_where_a_biased_trial_leaves_the_experts_path_and_what_its_fingers_press(tmp_path):
    from lerobot_torl.envs import EPISODE_STEPS
    from lerobot_torl.envs.latchbox_env import LatchBoxEnv
    from lerobot_torl.eval.scripted import ScriptedExpertActor
    from lerobot_torl.eval.trace import (
        TRACE_COLUMNS,
        TraceReport,
        read_csv,
        summary_table,
        trace_figure,
        trace_trial,
        write_csv,
    )

    env = LatchBoxEnv("egg", obs_type="agent_pos", include_environment_state=True)
    seed, steps = 1_020_000, EPISODE_STEPS["egg"]
    expert = trace_trial(env, ScriptedExpertActor("egg"), seed, steps, "expert")
    again = trace_trial(env, ScriptedExpertActor("egg"), seed, steps, "again")
    biased = trace_trial(env, _Biased("egg", 0.05), seed, steps, "biased")
    env.close()

    assert expert.success and expert.outcome == "success"
    assert len(expert.rows) < steps and all(len(row) == len(TRACE_COLUMNS) for row in expert.rows)
    # The expert grips the egg between its pads (its target squeeze is 3 N) and presses on nothing else hard.
    contacts = expert.peak_contacts()
    assert contacts["egg"][0] > 1.0
    assert all(force < 1.0 for body, (force, _) in contacts.items() if body != "egg")
    same = TraceReport(again, expert, divergence_m=0.01)
    np.testing.assert_allclose(same.path_error, 0.0, atol=1e-9)
    assert same.first_divergence_step is None and "never more than 10 mm off" in same.table()

    report = TraceReport(biased, expert, divergence_m=0.01)
    first = report.first_divergence_step
    assert first is not None and 1 <= first <= len(biased.rows)
    assert report.path_error[first - 1] > 0.01 and np.all(report.path_error[: first - 1] <= 0.01)
    assert f"first more than 10 mm off at step {first}" in report.table()

    # The expert closes on the egg with its tool near the egg's centre (its grasp point, a few mm off).
    step, offset = expert.first_touch()
    assert 1 <= step <= len(expert.rows) and np.all(np.abs(offset) < 0.01)
    rows = summary_table({seed: report, seed + 1: same}).splitlines()
    assert (
        len(rows) == 4
        and rows[2].startswith(f"| {seed} | success | success | ")
        and f"| {seed + 1} |" in rows[3]
    )

    csv_path = write_csv([biased, expert], tmp_path / "trace.csv")
    lines = csv_path.read_text().splitlines()
    assert lines[0].split(",") == ["run", *TRACE_COLUMNS]
    assert len(lines) == 1 + len(biased.rows) + len(expert.rows)
    # Read back (what docs/results/ladder/touch_vs_start.py does): the same rows to the written 6 digits.
    back = read_csv(csv_path)
    assert list(back) == ["biased", "expert"]
    np.testing.assert_allclose(back["expert"].rows, expert.rows, rtol=1e-5, atol=1e-9)
    pinch_step, _ = back["expert"].first_touch(both_pads=True)
    assert step <= pinch_step <= len(expert.rows)
    (tmp_path / "other.csv").write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="other.csv: not a torl-eval trace"):
        read_csv(tmp_path / "other.csv")
    png = trace_figure(report, tmp_path / "trace.png", "egg")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_trace_cli_names_the_missing_task(tmp_path, capsys):
    from lerobot_torl.eval.cli import main

    assert main(["trace", f"--policy.path={tmp_path}"]) == 2
    assert "--env.task" in capsys.readouterr().err
    assert main(["trace", f"--policy.path={tmp_path}", "--env.task=egg", "--divergence_m=-1"]) == 2
    assert "--divergence_m" in capsys.readouterr().err
