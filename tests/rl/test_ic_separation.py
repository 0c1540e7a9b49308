"""The paper's Table 7 pattern on a synthetic replay where interventions follow a known bad action."""

import numpy as np
import pytest
import torch

from lerobot_torl.eval import diagnostics
from lerobot_torl.rl.config import ContextDims, LearnerConfig, RefinerConfig
from lerobot_torl.rl.refiner.learner import Learner
from tests.helpers.synthetic_replay import synthetic_replay


def test_auc_hand_computed():
    assert diagnostics.auc([3, 4], [1, 2]) == 1.0
    assert diagnostics.auc([1], [1]) == 0.5
    assert diagnostics.auc([2, 0], [1]) == 0.5


@pytest.mark.slow
def test_q_ic_separates_boundary_from_clean_while_q_task_does_not(tmp_path):
    torch.manual_seed(0)
    dims = ContextDims(z_vla=8)
    replay = synthetic_replay(dims, episodes=150, seed=0)
    clean, boundary = diagnostics.chunk_groups(replay)
    assert len(boundary) > 40 and len(clean) > 200
    cfg = RefinerConfig(dims=dims, hidden_dim=64, actor_layers=2, critic_layers=2, group_embed_dim=32)
    learner = Learner(cfg, LearnerConfig(batch_size=128, critic_lr=1e-3, actor_lr=1e-3, tau=0.02))
    learner.normalizer.fit({k: replay.column(k) for k in ("z_vla", "proprio", "wrench", "a_ref", "a_data")})
    rng = np.random.default_rng(0)
    for _ in range(800):
        learner.step(replay.sample(128, rng))
    table = {row["critic_action"]: row for row in diagnostics.boundary_risk_table(learner, replay)}
    assert table["q_ic/data"]["auc"] > 0.9
    assert table["q_task/data"]["auc"] < 0.7
    assert table["q_ic/data"]["boundary_mean"] < -0.5  # about -c_int, as in the paper's Table 6
    # the checkpoint + replay on disk give the same diagnostics through the CLI path
    learner.save_checkpoint(tmp_path / "ckpt")
    replay.flush(tmp_path / "replay")
    from lerobot_torl.eval.diagnose_cli import main

    ckpt = tmp_path / "ckpt"
    report = main(
        [
            f"--replay_path={tmp_path / 'replay'}",
            f"--checkpoint_path={ckpt}",
            f"--actor_checkpoints=[{ckpt}, {ckpt}]",
            f"--output_path={tmp_path / 'report.json'}",
        ]
    )
    assert abs(report["table7"][1]["auc"] - table[report["table7"][1]["critic_action"]]["auc"]) < 1e-6
    assert report["table6"]["distribution"]["boundary_contexts"] == len(boundary)
    assert (tmp_path / "report.json").is_file()
