"""How far a refiner's actor strays from the reference it refines, per action dimension, on its own replay.

    python actor_vs_reference.py outputs/stage2_egg/online/torl_s0 [...]   > actor_vs_reference.md

For every checkpoint of each run: the median over the replay's valid chunk steps of |A_phi - A_ref| (the actor's
chunk against the reference chunk stored in the same context), joints in rad and the gripper in mm, with the
gripper's 90th percentile. Read it against what the task tolerates: the egg is held by a squeeze of 0.9-5 mm
(median 1.8 mm) past the measured opening (docs/online.md).
"""

import sys
from pathlib import Path

import numpy as np
import torch

from lerobot_torl.rl.refiner.context import context_shapes
from lerobot_torl.rl.refiner.learner import load_actor, policy_chunk
from lerobot_torl.rl.refiner.replay import ChunkReplay


def main() -> None:
    print(
        "| run | checkpoint | chunks | median abs(A_phi - A_ref), joints 1-6 (rad) | gripper median / p90 (mm) |"
    )
    print("|---|---|---|---|---|")
    for run in map(Path, sys.argv[1:]):
        replay = ChunkReplay.load(run / "replay")
        valid = replay.column("step_valid").astype(bool)
        a_ref = replay.column("a_ref")
        for checkpoint in sorted((run / "checkpoints").iterdir()):
            actor, normalizer, cfg = load_actor(checkpoint)
            context = {name: torch.as_tensor(replay.column(name)) for name in context_shapes(cfg.dims)}
            with torch.no_grad():
                chunk = policy_chunk(actor, normalizer, context).numpy()
            error = np.abs(chunk - a_ref)
            joints = ", ".join(f"{np.median(error[..., d][valid]):.4f}" for d in range(6))
            gripper = error[..., 6][valid] * 1000
            print(
                f"| {run.name} | {checkpoint.name} | {len(error)} | {joints} | "
                f"{np.median(gripper):.2f} / {np.percentile(gripper, 90):.2f} |"
            )


if __name__ == "__main__":
    main()
