"""``torl-eval latency``: the paper's Table 10 on whatever device is present.

Each row is the mean of 30 warm calls after 5 warm-up calls at batch 1, timed end to end (the end-to-end
row is one timed call of reference query -> estimator routing -> actor, not a sum of the rows above it):
base pi0.5-style query (a ``fusion=none`` checkpoint), reference query (the ``torl_reference`` with its
token encoder, as Stage II calls it), stage-estimator routing, actor, end-to-end query with refinement.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

WARMUP_CALLS = 5
TIMED_CALLS = 30


@dataclass
class LatencyRow:
    name: str
    mean_ms: float
    median_ms: float


def time_calls(fn, device: str, warmup: int = WARMUP_CALLS, calls: int = TIMED_CALLS) -> tuple[float, float]:
    import torch

    def sync():
        if device.startswith("cuda"):
            torch.cuda.synchronize()

    for _ in range(warmup):
        fn()
    sync()
    times = []
    for _ in range(calls):
        start = time.perf_counter()
        fn()
        sync()
        times.append((time.perf_counter() - start) * 1e3)
    return float(np.mean(times)), float(statistics.median(times))


def measure(
    base_path: str | Path,
    torl_policy_path: str | Path,
    stage: str = "latch_lock",
    task: str = "latch",
    image_size: tuple[int, int] = (48, 64),
    device: str = "cpu",
    warmup: int = WARMUP_CALLS,
    calls: int = TIMED_CALLS,
) -> tuple[list[LatencyRow], dict]:
    import gymnasium as gym
    import torch
    from lerobot.envs.utils import preprocess_observation

    from lerobot_torl.envs import gym_id
    from lerobot_torl.eval.actors import LeRobotPolicyActor
    from lerobot_torl.policies.torl.modeling_torl import TorlPolicy
    from lerobot_torl.rl.refiner.context import stack_queries
    from lerobot_torl.rl.refiner.learner import policy_chunk

    env = gym.make(gym_id(task), image_size=image_size, disable_env_checker=True).unwrapped
    observation, _ = env.reset(seed=0)
    raw = preprocess_observation(observation)
    env.close()

    base = LeRobotPolicyActor(base_path, env.task_description, device=device, name="base")
    base_batch = base.preprocessor({**raw, "task": [env.task_description]})

    def base_query():
        with torch.inference_mode():
            base.policy.predict_action_chunk(base_batch)

    from lerobot.configs import PreTrainedConfig

    # Every part on the timed device: the reference, its token encoder, the estimator and the refiners.
    torl_config = PreTrainedConfig.from_pretrained(str(torl_policy_path))
    torl_config.device = device
    deployed = TorlPolicy.from_pretrained(str(torl_policy_path), config=torl_config)
    if stage not in deployed.refiners:
        raise ValueError(
            f"{torl_policy_path} has no refiner for {stage!r} (refiners: {sorted(deployed.refiners)})"
        )
    if deployed.estimator is None:
        raise ValueError(
            f"{torl_policy_path} has no stage estimator; assemble it with torl-deploy --estimator_path"
        )
    reference = deployed.reference
    history = np.repeat(raw["observation.wrench"].numpy().reshape(1, -1), deployed.dims.history, axis=0)
    router = deployed._router()
    actor, normalizer, _ = deployed.refiners[stage]
    query = reference.query_lerobot(dict(raw), history)

    def reference_query():
        with torch.inference_mode():
            reference.query_lerobot(dict(raw), history)

    def route():
        z = query.z_vla if deployed.estimator.cfg.use_vla_token else None
        router.route(query.proprio, query.wrench, query.wrench_history, z)

    def refine():
        with torch.inference_mode():
            policy_chunk(actor, normalizer, stack_queries([query]))

    def end_to_end():
        with torch.inference_mode():
            q = reference.query_lerobot(dict(raw), history)
            z = q.z_vla if deployed.estimator.cfg.use_vla_token else None
            router.route(q.proprio, q.wrench, q.wrench_history, z)
            policy_chunk(actor, normalizer, stack_queries([q]))

    rows = [
        LatencyRow(name, *time_calls(fn, device, warmup, calls))
        for name, fn in (
            ("base pi0.5-style query (fusion=none)", base_query),
            ("reference query (fusion=torl + z_vla)", reference_query),
            ("stage-estimator routing", route),
            ("actor", refine),
            ("end-to-end query with actor refinement", end_to_end),
        )
    ]
    sizes = {
        "base parameters": sum(p.numel() for p in base.policy.parameters()),
        "reference parameters": sum(p.numel() for p in reference.policy.parameters()),
        "actor parameters": sum(p.numel() for p in actor.parameters()),
        "estimator parameters": sum(p.numel() for p in deployed.estimator.parameters()),
        "image size": list(image_size),
    }
    return rows, sizes


def device_name(device: str) -> str:
    import platform

    import torch

    if device.startswith("cuda") and torch.cuda.is_available():
        return torch.cuda.get_device_name(torch.device(device))
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"CPU: {model}, {torch.get_num_threads()} torch thread(s)"


def latency_table(
    rows: list[LatencyRow], sizes: dict, device: str, warmup: int = WARMUP_CALLS, calls: int = TIMED_CALLS
) -> str:
    base, e2e = rows[0].mean_ms, rows[-1].mean_ms
    lines = [
        f"Device: {device_name(device)}; batch 1; mean of {calls} warm calls after {warmup} warm-ups.",
        "",
        "| component | mean (ms) | median (ms) |",
        "|---|---|---|",
    ]
    lines += [f"| {r.name} | {r.mean_ms:.2f} | {r.median_ms:.2f} |" for r in rows]
    lines += [
        "",
        f"End-to-end overhead over the base query: {100 * (e2e / base - 1):+.1f}% "
        "(paper, RTX 4090, pi0.5 size: 94.7 ms -> 103.0 ms, +8.8%).",
        "",
        "Sizes: " + ", ".join(f"{k} {v:,}" if isinstance(v, int) else f"{k} {v}" for k, v in sizes.items()),
    ]
    return "\n".join(lines)
