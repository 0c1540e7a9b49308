"""Stage II speed on this machine: learner updates/s (batch 256, Latch-size networks) per variant, precision
and torch thread count, and per-query latency of the stage estimator and the actor (batch 1, mean of 30 warm
calls after 5 warmup calls, as the paper's Table 10), each reported as the median over several repeats.

    .venv/bin/python benchmarks/bench_rl.py [--repeats 5] [--updates 20] [--threads 1,2] [--variants torl,rlt]
                                           [--precisions fp32,bf16] [--device cpu]

Precision bf16 is ``LearnerConfig.bf16_matmul`` (bfloat16 autocast in the forward passes); fp32 is the default.
Latencies use the first thread count. On a CPU shared with other jobs, run it with OMP_WAIT_POLICY=PASSIVE:
OpenMP's default spin-wait makes 2 threads collapse (to < 1 update/s) whenever another job holds a core.
Targets (issue 5): >= 50 updates/s (UTD 5 at 2 chunks/s with headroom); estimator + actor <= 3 ms/query.

Each learner rate is also given as a fraction of what this machine's matrix units allow: the FLOPs of one update
(forward and backward, counted by ``torch.utils.flop_counter``) are timed in the same run as a plain loop of
float32 matmuls of the same total FLOPs, once in the nets' own layer shape (batch 256 x hidden 256) and once in a
large square shape (1024^3, near the peak), at the same thread count. ``ceiling_updates_per_s`` is then the rate a
learner made of nothing but those matmuls would reach.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

from lerobot_torl.rl.config import ContextDims, EstimatorConfig, LearnerConfig, load_refiner_config
from lerobot_torl.rl.refiner.learner import Learner, policy_chunk
from lerobot_torl.rl.stage.estimator import StageEstimator

# The synthetic replay is a test fixture (tests/helpers), not part of the package; the benchmark runs from the
# repository, whose root is not on sys.path when a script under benchmarks/ is run.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.helpers.synthetic_replay import synthetic_replay  # noqa: E402


def _ints(text: str) -> list[int]:
    return [int(x) for x in text.split(",") if x]


# (m, k, n) of the plain matmul loops a learner's rate is compared with: the nets' layer shape, and a large square
CEILING_SHAPES = {"layer_256": (256, 256, 256), "square_1024": (1024, 1024, 1024)}


def update_flops(learner: Learner, batch: dict) -> int:
    """Floating-point operations of one learner update (every matmul of forward and backward), averaged over
    one actor period: the actor is updated every ``actor_update_every`` critic steps."""
    from torch.utils.flop_counter import FlopCounterMode

    period = learner.cfg.actor_update_every
    with FlopCounterMode(display=False) as counter:
        for _ in range(period):
            learner.step(batch)
    return int(counter.get_total_flops()) // period


def matmul_ceiling(flops: int, m: int, k: int, n: int, repeats: int, device: str, sync) -> float:
    """Median seconds of a plain fp32 matmul loop of ``flops`` total FLOPs in (m, k) @ (k, n) blocks."""
    a, b = torch.randn(m, k, device=device), torch.randn(k, n, device=device)
    calls = max(1, round(flops / (2 * m * k * n)))
    for _ in range(3):
        a @ b
    runs = []
    for _ in range(repeats):
        sync()
        t0 = time.perf_counter()
        for _ in range(calls):
            a @ b
        sync()
        runs.append(time.perf_counter() - t0)
    return statistics.median(runs)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--updates", type=int, default=20, help="learner steps per timed repeat")
    p.add_argument(
        "--threads", type=_ints, default=[1, 2], help="comma-separated torch thread counts (0 = default)"
    )
    p.add_argument("--device", default="cpu")
    p.add_argument("--variants", default="torl,rlt")
    p.add_argument("--precisions", default="fp32", help="comma-separated: fp32, bf16")
    p.add_argument("--z_vla", type=int, default=2048)
    args = p.parse_args()
    dims = ContextDims(z_vla=args.z_vla)
    replay = synthetic_replay(dims, episodes=100, seed=0)
    fit = {k: replay.column(k) for k in ("z_vla", "proprio", "wrench", "a_ref", "a_data")}
    rng = np.random.default_rng(0)
    batches = [replay.sample(256, rng) for _ in range(args.updates)]
    default_threads = torch.get_num_threads()

    def set_threads(n: int) -> int:
        torch.set_num_threads(n or default_threads)
        return torch.get_num_threads()

    def sync():
        if args.device.startswith("cuda"):
            torch.cuda.synchronize()

    updates: dict[str, dict] = {}
    params: dict[str, dict] = {}
    learners: dict[str, Learner] = {}
    for variant in args.variants.split(","):
        for precision in args.precisions.split(","):
            refiner = load_refiner_config("latch_lock", variant=variant, dims=dims)
            learner = Learner(
                refiner, LearnerConfig(batch_size=256, bf16_matmul=precision == "bf16"), device=args.device
            )
            learner.normalizer.fit(fit)
            learners.setdefault(variant, learner)
            params[variant] = {
                "actor": sum(p.numel() for p in learner.actor.parameters()),
                "critics": sum(p.numel() for p in learner.critics.parameters()),
            }
            flops = update_flops(learner, batches[0])  # the same at every thread count
            for threads in args.threads:
                n = set_threads(threads)
                for b in batches[:3]:
                    learner.step(b)
                rates = []
                for _ in range(args.repeats):
                    sync()
                    t0 = time.perf_counter()
                    for b in batches:
                        learner.step(b)
                    sync()
                    rates.append(len(batches) / (time.perf_counter() - t0))
                median = statistics.median(rates)
                entry = {"median": round(median, 1), "runs": [round(r, 1) for r in rates], "flops": flops}
                for shape, (m, k, nn) in CEILING_SHAPES.items():
                    ceiling = 1.0 / matmul_ceiling(flops, m, k, nn, args.repeats, args.device, sync)
                    entry[f"ceiling_updates_per_s/{shape}"] = round(ceiling, 1)
                    entry[f"fraction_of_ceiling/{shape}"] = round(median / ceiling, 3)
                updates[f"{variant}/{precision}/threads={n}"] = entry
    set_threads(args.threads[0])
    learner = next(iter(learners.values()))  # latency of the first variant's actor
    estimator = StageEstimator(EstimatorConfig(dims=dims)).to(args.device).eval()
    w = estimator.cfg.window
    est_inputs = (
        torch.randn(1, w, dims.proprio, device=args.device),
        torch.randn(1, w, dims.wrench * (1 + dims.history), device=args.device),
        torch.randn(1, w, dims.z_vla, device=args.device),
        torch.zeros(1, w, dtype=torch.bool, device=args.device),
    )
    query = replay.rows(np.array([0]))
    ctx = {
        k: torch.as_tensor(query[k], dtype=torch.float32, device=args.device)
        for k in ("z_vla", "proprio", "wrench", "wrench_history", "a_ref", "w_ref")
    }

    def latency(fn) -> float:
        runs = []
        for _ in range(args.repeats):
            with torch.no_grad():
                for _ in range(5):
                    fn()
                sync()
                t0 = time.perf_counter()
                for _ in range(30):
                    fn()
                sync()
            runs.append((time.perf_counter() - t0) / 30 * 1e3)
        return statistics.median(runs)

    est_ms = latency(lambda: estimator.predict(*est_inputs))
    actor_ms = latency(lambda: policy_chunk(learner.actor, learner.normalizer, ctx))
    both_ms = latency(
        lambda: (estimator.predict(*est_inputs), policy_chunk(learner.actor, learner.normalizer, ctx))
    )
    result = {
        "device": args.device,
        "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY", "default"),
        "z_vla": args.z_vla,
        "params": params,
        "learner_updates_per_s": updates,
        "latency_torch_threads": torch.get_num_threads(),
        "estimator_ms_per_query": round(est_ms, 3),
        "actor_ms_per_query": round(actor_ms, 3),
        "estimator_plus_actor_ms_per_query": round(both_ms, 3),
    }
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
