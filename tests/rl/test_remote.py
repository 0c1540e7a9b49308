"""The two-process mode over loopback: a learner process and a collector process on the toy task,
connected by LeRobot's gRPC transport."""

import json
import socket
import subprocess
import sys

import pytest

from lerobot_torl.rl.refiner.replay import ChunkReplay


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_learner_and_actor_processes_over_loopback(tmp_path):
    port = free_port()
    common = [
        "--env.type=toy_latch",
        "--env.z_vla_dim=8",
        "--learner.batch_size=32",
        "--schedule.warmup_chunks=20",
        "--schedule.warmup_updates=20",
        "--schedule.total_chunks=12",
        "--schedule.snapshot_every=10",
        "--schedule.checkpoint_every=1000",
        "--torch_threads=1",
        f"--learner_port={port}",
    ]
    cmd = [sys.executable, "-m", "lerobot_torl.rl.online.cli"]
    learner = subprocess.Popen(
        cmd + common + ["--mode=learner", f"--output_dir={tmp_path / 'learner'}"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        actor = subprocess.run(
            cmd + common + ["--mode=actor", f"--output_dir={tmp_path / 'actor'}"],
            capture_output=True,
            text=True,
            timeout=240,
        )
        assert actor.returncode == 0, actor.stderr[-3000:]
        out, err = learner.communicate(timeout=240)
    finally:
        learner.kill()
    assert learner.returncode == 0, err[-3000:]
    learner_summary = json.loads(out.strip().splitlines()[-1])
    actor_summary = json.loads(actor.stdout.strip().splitlines()[-1])
    # everything the collector stored reached the learner, and the learner kept UTD 5 on it
    assert learner_summary["online_chunks"] == actor_summary["online_chunks"] >= 12
    assert learner_summary["warmup_chunks"] == actor_summary["warmup_chunks"] >= 20
    assert learner_summary["learner_steps"] == 20 + 5 * learner_summary["online_chunks"]
    theirs = ChunkReplay.load(tmp_path / "learner" / "replay")
    ours = ChunkReplay.load(tmp_path / "actor" / "replay")
    for name in ("z_vla", "a_data", "step_is_human", "next_a_ref", "actor_version"):
        assert (theirs.column(name) == ours.column(name)).all()
    # the collector acted with snapshots the learner streamed (versions it published)
    versions = set(ours.column("actor_version").tolist()) - {-1}
    assert versions and all(v == 20 or v % 10 == 0 for v in versions)
    assert (tmp_path / "learner" / "checkpoints").is_dir()
    # episode statistics travel too: the learner's log is the collector's
    learner_log = (tmp_path / "learner" / "episodes.csv").read_text().splitlines()
    actor_log = (tmp_path / "actor" / "episodes.csv").read_text().splitlines()
    assert len(learner_log) == len(actor_log) > 1
