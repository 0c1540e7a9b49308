"""Training curves of the learnability ladder (docs/reference.md) from the runs' lerobot-train logs.

python scripts/plot_ladder_curves.py docs/results/ladder      # -> docs/results/ladder/loss_curves.png
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

RUNS = {  # label -> the run's log: lerobot-train's "step:... action_loss:..." lines
    "R0 latch torl (16 nominal demos)": "train_log_r0_latch.txt",
    "R0 latch none (16 nominal demos)": "train_log_r0_none.txt",
    "R1 latch torl (60 imperfect demos)": "train_log_r1_latch.txt",
    "R1 latch torl (60 imperfect demos, 8000 steps)": "train_log_r1_latch_8k.txt",
    "R1 latch none (60 imperfect demos)": "train_log_r1_latch_none.txt",
    "R1 latch torl (100 clean demos)": "train_log_r1c_latch.txt",
    "R1 cup torl (60 clean demos)": "train_log_r1c_cup.txt",
    "R1 egg torl (60 clean demos)": "train_log_r1c_egg.txt",
    "R1 cup torl (60 imperfect demos, 8000 steps)": "train_log_r1_cup_8k.txt",
    "R1 egg torl (60 imperfect demos, 8000 steps)": "train_log_r1_egg_8k.txt",
    "R1 latch none (60 imperfect demos, 8000 steps)": "train_log_r1_latch_none_8k.txt",
    "R0 cup torl (16 nominal demos)": "train_log_r0_cup.txt",
    "R0 egg torl (16 nominal demos)": "train_log_r0_egg.txt",
    "R0 cup torl, wide backbone (16 nominal demos)": "train_log_r0w_cup.txt",
    "R0 egg torl, wide backbone (16 nominal demos)": "train_log_r0w_egg.txt",
    "R0 cup torl, wide backbone (16 nominal clean demos)": "train_log_r0c_cup_w.txt",
    "R0 egg torl, wide backbone (16 nominal clean demos)": "train_log_r0c_egg_w.txt",
}
# --policy.delta_scale=per_horizon runs model the chunk in other units: their loss is on its own panel.
RUNS_PER_HORIZON = {
    "R0 cup torl, 16 nominal clean demos, 10k steps": "train_log_r0cph10k_cup.txt",
    "R0 cup torl, 16 nominal corrective demos": "train_log_r0dart_cup.txt",
    "R0 egg torl, 16 nominal corrective demos": "train_log_r0dart_egg.txt",
    "R1 cup torl, 100 corrective demos, 10k steps": "train_log_r1dart_cup.txt",
    "R1 egg torl, 100 corrective demos, 10k steps": "train_log_r1dart_egg.txt",
    "R1 cup torl, 100 corrective demos, 64 px": "train_log_r1dart64_cup.txt",
    "R1 egg torl, 100 corrective demos, 64 px": "train_log_r1dart64_egg.txt",
    "R1 egg torl, 100 corrective demos, 64 px, 10k steps": "train_log_r1dart64x10_egg.txt",
    "R1 egg torl, 100 corrective demos, 64 px, training seed 1": "train_log_r1dart64s1_egg.txt",
    "R1 cup torl, 200 corrective demos, 64 px, 10k steps": "train_log_r1dart200x64_cup.txt",
    "R1 egg torl, 100 corrective demos, 64 px, training seed 2": "train_log_r1dart64s2_egg.txt",
    "R1 egg torl, 64 px, wrench_injection=expert_input, seed 0": "train_log_r1ei64s0_egg.txt",
    "R1 egg torl, 64 px, wrench_injection=expert_input, seed 1": "train_log_r1ei64s1_egg.txt",
    "R1 egg torl, 64 px, wrench_injection=expert_input, seed 2": "train_log_r1ei64s2_egg.txt",
    "R1 egg torl, 64 px, squeeze_loss_weight=10, seed 0": "train_log_r1sq10s0_egg.txt",
    "R1 egg torl, 64 px, squeeze_loss_weight=10, seed 1": "train_log_r1sq10s1_egg.txt",
    "R1 egg torl, 64 px, wide vision tower, 4000 steps": "train_log_r3vis_egg.txt",
    "R1 egg torl, 64 px, state_token_init=ordinal, 4000 steps": "train_log_r3ord_egg.txt",
    "R1 egg torl, 64 px, small_head_dim=32 (stopped)": "train_log_r4hd32_egg.txt",
    "R1 egg torl, 64 px, state_to_expert, 4000 steps": "train_log_r4s2e_egg.txt",
    "R1 cup torl, 64 px, state_to_expert": "train_log_r4s2e_cup.txt",
}
# not plotted: action_objective=regression (train_log_r4reg_egg.txt) logs an L1 loss, not the flow's MSE
STEP_LINE = re.compile(r"step:\S+ .*action_loss:(?P<loss>[\d.]+)")
LOG_FREQ = 100  # every run logged with --log_freq=100; LeRobot rounds the printed step (1.1K -> "1K")


def read_curve(path: Path) -> tuple[list[float], list[float]]:
    losses = [float(match["loss"]) for match in map(STEP_LINE.search, path.read_text().splitlines()) if match]
    return [LOG_FREQ * (i + 1) for i in range(len(losses))], losses


def main(folder: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    root = Path(folder)
    fig, axes = plt.subplots(1, 2, figsize=(14, 5))
    panels = (
        (RUNS, "delta_scale=action"),
        (RUNS_PER_HORIZON, "delta_scale=per_horizon (other units)"),
    )
    for ax, (runs, units) in zip(axes, panels, strict=True):
        ax.set_prop_cycle(color=plt.cm.tab20.colors)  # more runs than the default cycle's ten colours
        for label, name in runs.items():
            if (root / name).is_file():
                ax.plot(*read_curve(root / name), label=label)
        ax.set_yscale("log")
        ax.set_xlabel("lerobot-train step (batch 8)")
        ax.set_ylabel(f"action flow-matching loss, {units}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    fig.suptitle("Learnability ladder: small torl_reference on the 2-core CPU")
    fig.tight_layout()
    out = root / "loss_curves.png"
    fig.savefig(out, dpi=110)
    return out


if __name__ == "__main__":
    print(main(sys.argv[1] if len(sys.argv) > 1 else "docs/results/ladder"))
