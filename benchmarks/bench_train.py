"""Where a ``lerobot-train`` step goes: pure model compute vs the real CLI, side by side on one dataset.

    python benchmarks/bench_train.py --repeats 3 --steps 40 -- <lerobot-train flags>

e.g. the demo's reference flags on a recorded sim dataset:

    python benchmarks/bench_train.py -- --policy.type=torl_reference --policy.backbone=small \\
        --policy.tokenizer=torl_offline --policy.device=cpu --policy.push_to_hub=false \\
        --policy.image_resolution='[32,32]' --dataset.repo_id=local/latch --dataset.root=data/latch \\
        --batch_size=8 --num_workers=1 --wandb.enable=false

1. **Pure compute**: dataset, policy, processors and optimizer built by LeRobot's own factories exactly as
   ``lerobot-train`` builds them; a few batches are loaded and preprocessed once, then forward + backward +
   gradient clipping + optimizer step are timed on those cached batches (no data loading at all).
2. **lerobot-train**: the real CLI with the same flags for ``--steps`` steps, its logged ``updt_s`` / ``data_s``
   and the wall time of the steps after the first log window (worker start-up and first batches excluded).

Both phases alternate ``--repeats`` times so a change of machine load hits both alike; medians are printed
with every run. ``--profile`` adds a torch.profiler table of the pure-compute step's most expensive ops.
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

LOG_LINE = re.compile(r"step:(\d+)\s.*?updt_s:([\d.]+)\s+data_s:([\d.]+)")


def build(train_flags: list[str]):
    """(cfg, dataset, policy, preprocessor, optimizer) the way lerobot-train builds them."""
    import draccus
    from lerobot.configs.train import TrainPipelineConfig
    from lerobot.datasets.factory import make_dataset
    from lerobot.optim.factory import make_optimizer_and_scheduler
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from lerobot.utils.import_utils import register_third_party_plugins

    register_third_party_plugins()  # what lerobot-train's main() does first: finds torl_reference
    import lerobot.policies  # noqa: F401 - lerobot-train has imported every policy config before parsing

    cfg = draccus.parse(TrainPipelineConfig, args=train_flags + ["--output_dir=/tmp/bench_train_unused"])
    cfg.validate()
    dataset = make_dataset(cfg)
    policy = make_policy(cfg.policy, ds_meta=dataset.meta)
    preprocessor, _ = make_pre_post_processors(policy_cfg=cfg.policy, dataset_stats=dataset.meta.stats)
    optimizer, _ = make_optimizer_and_scheduler(cfg, policy)
    return cfg, dataset, policy, preprocessor, optimizer


def cached_batches(cfg, dataset, preprocessor, count: int) -> list[dict]:
    import torch

    loader = torch.utils.data.DataLoader(
        dataset,
        batch_size=cfg.batch_size,
        shuffle=True,
        num_workers=0,
        generator=torch.Generator().manual_seed(0),
    )
    batches = []
    for batch in loader:
        for key in dataset.meta.camera_keys:
            if key in batch and batch[key].dtype == torch.uint8:
                batch[key] = batch[key].float() / 255.0
        batches.append(preprocessor(batch))
        if len(batches) == count:
            break
    return batches


def update(policy, optimizer, batch, grad_clip_norm: float) -> None:
    """What lerobot-train's update_policy does on one process (no accelerate wrapper, no AMP)."""
    import torch

    policy.train()
    loss, _ = policy.forward(batch)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(policy.parameters(), grad_clip_norm)
    optimizer.step()
    optimizer.zero_grad()


def pure_compute_samples_per_s(cfg, policy, optimizer, batches, steps: int) -> float:
    for batch in batches[:2]:
        update(policy, optimizer, batch, cfg.optimizer.grad_clip_norm)
    start = time.perf_counter()
    for i in range(steps):
        update(policy, optimizer, batches[i % len(batches)], cfg.optimizer.grad_clip_norm)
    return cfg.batch_size * steps / (time.perf_counter() - start)


def profile_table(cfg, policy, optimizer, batches, rows: int) -> str:
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for batch in batches[:5]:
            update(policy, optimizer, batch, cfg.optimizer.grad_clip_norm)
    return prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=rows)


def lerobot_train_run(train_flags: list[str], steps: int, log_freq: int) -> dict[str, float]:
    """Run the real CLI; per-step medians of its logged updt_s/data_s and wall time after the first window."""
    with tempfile.TemporaryDirectory(prefix="bench_train_") as out:
        cmd = [
            str(Path(sys.executable).with_name("lerobot-train")),
            *train_flags,
            f"--steps={steps}",
            f"--log_freq={log_freq}",
            f"--save_freq={steps + 1}",
            "--save_checkpoint=false",
            f"--output_dir={out}/run",
        ]
        env = dict(os.environ, WANDB_MODE="disabled")
        process = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
        windows, text = [], []
        for line in process.stdout:
            text.append(line)
            match = LOG_LINE.search(line)
            if match:
                windows.append((time.perf_counter(), int(match[1]), float(match[2]), float(match[3])))
        if process.wait() != 0 or len(windows) < 2:
            raise SystemExit(f"lerobot-train failed (rc {process.returncode}):\n{''.join(text[-30:])}")
    (t0, s0, _, _), (t1, s1, _, _) = windows[0], windows[-1]
    later = windows[1:]
    return {
        "wall_step_s": (t1 - t0) / (s1 - s0),
        "updt_s": statistics.median(w[2] for w in later),
        "data_s": statistics.median(w[3] for w in later),
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--steps", type=int, default=60, help="lerobot-train steps per run (default %(default)s)"
    )
    parser.add_argument(
        "--log-freq", type=int, default=10, help="lerobot-train --log_freq (default %(default)s)"
    )
    parser.add_argument(
        "--compute-steps", type=int, default=30, help="timed pure-compute steps (default %(default)s)"
    )
    parser.add_argument(
        "--repeats", type=int, default=3, help="alternating repeats, medians printed (default %(default)s)"
    )
    parser.add_argument(
        "--profile", type=int, default=0, metavar="ROWS", help="print the top ROWS ops of a step"
    )
    parser.add_argument("train_flags", nargs=argparse.REMAINDER, help="lerobot-train flags, after --")
    args = parser.parse_args(argv)
    flags = [f for f in args.train_flags if f != "--"]
    if not any(f.startswith("--dataset.root") or f.startswith("--dataset.repo_id") for f in flags):
        parser.error(
            "give the lerobot-train flags after --, at least --dataset.repo_id/--dataset.root and --policy.*"
        )

    import torch

    cfg, dataset, policy, preprocessor, optimizer = build(flags)
    batches = cached_batches(cfg, dataset, preprocessor, count=8)
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads, {os.cpu_count()} CPUs, batch {cfg.batch_size}, "
        f"{dataset.num_frames} frames, {sum(p.numel() for p in policy.parameters() if p.requires_grad) / 1e6:.2f} M "
        f"trainable params, cameras {list(dataset.meta.camera_keys)} ({'video' if dataset.meta.video_keys else 'image'})"
    )
    if args.profile:
        print(profile_table(cfg, policy, optimizer, batches, args.profile))
    compute, cli = [], []
    for _ in range(args.repeats):
        compute.append(pure_compute_samples_per_s(cfg, policy, optimizer, batches, args.compute_steps))
        cli.append(lerobot_train_run(flags, args.steps, args.log_freq))
    pure = statistics.median(compute)
    wall = statistics.median(run["wall_step_s"] for run in cli)
    train_rate = cfg.batch_size / wall
    print(f"\n{'':28}{'samples/s':>10}{'s/step':>9}{'updt_s':>9}{'data_s':>9}   runs (samples/s)")
    print(
        f"{'pure compute':28}{pure:10.1f}{cfg.batch_size / pure:9.3f}{'':>9}{'':>9}   "
        + ", ".join(f"{r:.1f}" for r in compute)
    )
    print(
        f"{'lerobot-train (wall)':28}{train_rate:10.1f}{wall:9.3f}"
        f"{statistics.median(r['updt_s'] for r in cli):9.3f}{statistics.median(r['data_s'] for r in cli):9.3f}   "
        + ", ".join(f"{cfg.batch_size / r['wall_step_s']:.1f}" for r in cli)
    )
    print(
        f"lerobot-train / pure compute: {train_rate / pure:.2f} (median step times of {args.repeats} alternating repeats)"
    )


if __name__ == "__main__":
    main()
