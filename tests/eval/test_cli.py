"""``torl-eval``: one draccus config per command, LeRobot's flag names, a bad flag is one error line."""

import json
from pathlib import Path

import pytest

from lerobot_torl.eval import cli

LADDER = Path(__file__).resolve().parents[2] / "docs" / "results" / "ladder"


def test_table_renders_protocol_runs_in_the_papers_layout(tmp_path, capsys):
    run = LADDER / "R0cph_cup_K50_n0.json"
    payload = json.loads(run.read_text())
    successes = payload["tasks"]["coffee_cup"]["successes"]
    out = tmp_path / "tables" / "table.md"
    assert cli.main(["table", f"--runs=[{run}]", f"--output_path={out}"]) == 0
    text = out.read_text()
    assert f"| R0cph_cup_K50_n0 | {successes}/30 | — | — | — |" in text
    assert (
        "| TORL-VLA | 30/30 | 29/30 | 30/30 | 28/30 | 165.45 | 21 |" in text
    )  # the paper's rows beside ours
    assert text in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["protocol"], "needs --policy.path"),
        (["protocol", "--policy.path=."], None),  # checked below: --env.task
        (["protocol", "--policy.path=.", "--env.observation_height=48"], "go together"),
        (["protocol", "--policy.path=.", "--env.type=pusht"], "--env.type=pusht"),
        (["protocol", "--policy.path=.", "--trials=0"], "--trials must be in"),
        (["table", "--runs=[no_such_run.json]"], "no such file"),
        (["open-loop", "--policy.path=."], "needs --policy.path and --dataset.root"),
        (["latency", "--base.path=.", "--policy.path=.", "--env.task=kitchen"], "--env.task='kitchen'"),
    ],
)
def test_a_bad_flag_is_one_error_line_naming_it(argv, message, capsys):
    if message is None:
        argv, message = [*argv, "--env.task=kitchen"], "--env.task='kitchen' is not one of"
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err


def test_an_unknown_command_or_flag_exits_2(capsys):
    for argv in (["score"], ["protocol", "--policy.path=.", "--tasks=[latch]"]):
        with pytest.raises(SystemExit) as exit_info:
            cli.main(argv)
        assert exit_info.value.code == 2
    assert "usage: torl-eval {protocol,table,plots,latency,open-loop,trace}" in capsys.readouterr().err
