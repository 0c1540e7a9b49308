"""Benchmark of the torl_reference policy: what the wrench modules cost on top of pi0.5.

Prints, side by side on the same backbone weights:
- policy-query latency (``predict_action_chunk``, batch 1, mean of 30 warm calls after 5 warm-ups; the median
  over ``--repeats`` such means) of ``fusion=none`` (the pi0.5 baseline) and ``fusion=torl``, and the ratio;
- the pi05-size FLOP count of one query (backbone vs wrench modules), counted by ``torch.utils.flop_counter`` on
  the meta device (no weights, no memory);
- training throughput (samples/s) of the small size (forward + backward + AdamW step);
- with ``--pi05-latency`` on a CUDA device: the same latency comparison for the real pi05 size (random
  weights, bf16), the paper's +5.5 ms / 94.7 ms measurement.

    python benchmarks/bench_reference.py                       # small size on CPU + pi05 FLOPs
    python benchmarks/bench_reference.py --device cuda --pi05-latency
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

CAMERAS = ("global", "fisheye", "wrist")
SMALL = {
    "backbone": "small",
    "tokenizer": "torl_offline",
    "chunk_size": 50,
    "n_action_steps": 10,
    "image_resolution": (32, 32),
    "num_inference_steps": 10,
}


def _config(device: str, **overrides):
    from lerobot.configs import FeatureType, PolicyFeature

    from lerobot_torl.policies.torl_reference.configuration_torl_reference import TorlReferenceConfig

    cfg = TorlReferenceConfig(device="cpu", **overrides)
    cfg.device = device
    size = cfg.image_resolution[0]
    cfg.input_features = {
        f"observation.images.{c}": PolicyFeature(FeatureType.VISUAL, (3, size, size)) for c in CAMERAS
    }
    cfg.input_features["observation.state"] = PolicyFeature(FeatureType.STATE, (7,))
    cfg.input_features["observation.wrench"] = PolicyFeature(FeatureType.STATE, (12,))
    cfg.output_features = {"action": PolicyFeature(FeatureType.ACTION, (7,))}
    return cfg


def _stats():
    unit = {"q01": -torch.ones(7), "q99": torch.ones(7)}
    return {
        "action": unit,
        "observation.state": dict(unit),
        "observation.wrench": {"mean": torch.zeros(12), "std": torch.ones(12)},
    }


def _pair(device: str, **overrides):
    """(fusion=none, fusion=torl) policies sharing identical backbone weights."""
    from lerobot_torl.policies.torl_reference.modeling_torl_reference import TorlReferencePolicy

    torch.manual_seed(0)
    stats = _stats()  # CPU tensors (the policy copies them into its buffers)
    with torch.device(
        device
    ):  # build directly on the device: 3.6 B random parameters initialise fast on a GPU
        torl = TorlReferencePolicy(_config(device, fusion="torl", **overrides), dataset_stats=stats)
        none = TorlReferencePolicy(_config(device, fusion="none", **overrides), dataset_stats=stats)
    none.model.load_state_dict(torl.model.state_dict())
    return none.eval(), torl.eval()


def _batch(cfg, batch_size: int, device: str):
    size = cfg.image_resolution[0]
    n = cfg.tokenizer_max_length
    batch = {f"observation.images.{c}": torch.rand(batch_size, 3, size, size, device=device) for c in CAMERAS}
    batch.update(
        {
            "observation.state": torch.rand(batch_size, 7, device=device) * 2 - 1,
            "observation.wrench": torch.randn(batch_size, 12, device=device),
            "observation.wrench_history": torch.randn(batch_size, cfg.wrench_history_len, 12, device=device),
            "observation.language.tokens": torch.randint(0, 500, (batch_size, n), device=device),
            "observation.language.attention_mask": torch.ones(batch_size, n, dtype=torch.bool, device=device),
        }
    )
    return batch


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def query_latency_ms(
    policy, batch, device: str, warmup: int, calls: int, repeats: int
) -> tuple[float, list[float]]:
    """Median over ``repeats`` of the mean latency of ``calls`` warm calls (after ``warmup``), in ms."""
    means = []
    with torch.inference_mode():
        for _ in range(warmup):
            policy.predict_action_chunk(batch)
        for _ in range(repeats):
            _sync(device)
            start = time.perf_counter()
            for _ in range(calls):
                policy.predict_action_chunk(batch)
            _sync(device)
            means.append((time.perf_counter() - start) / calls * 1e3)
    return statistics.median(means), means


def query_flops(**overrides) -> dict[str, float]:
    """FLOPs of one query (backbone: prefix pass + Euler steps; wrench: G_t and its head term), meta device."""
    from torch.utils.flop_counter import FlopCounterMode

    from lerobot_torl.policies.torl_reference.modeling_torl_reference import TorlReferencePolicy

    cfg = _config("meta", **overrides)
    with torch.device("meta"):
        policy = TorlReferencePolicy(cfg)
    for p in policy.parameters():
        p.requires_grad_(False)
    meta = {"device": "meta"}
    size = cfg.image_resolution[0]
    images = [torch.empty(1, 3, size, size, **meta) for _ in CAMERAS]
    image_masks = [torch.ones(1, dtype=torch.bool, **meta) for _ in CAMERAS]
    tokens = torch.zeros(1, cfg.tokenizer_max_length, dtype=torch.long, **meta)
    masks = torch.ones(1, cfg.tokenizer_max_length, dtype=torch.bool, **meta)
    with FlopCounterMode(display=False) as backbone_counter:
        policy.model.sample_actions(
            images,
            image_masks,
            tokens,
            masks,
            noise=torch.empty(1, cfg.chunk_size, cfg.max_action_dim, **meta),
        )
    patch = policy.model.paligemma_with_expert.paligemma.config.vision_config.patch_size
    prefix_len = len(CAMERAS) * (size // patch) ** 2 + cfg.tokenizer_max_length
    prefix = torch.empty(1, prefix_len, policy.model.vlm_width, **meta)
    valid = torch.ones(1, prefix_len, dtype=torch.bool, **meta)
    window = torch.empty(1, cfg.wrench_history_len, 12, **meta)
    with FlopCounterMode(display=False) as wrench_counter:
        guidance, _ = policy.guidance(prefix, valid, window)
        torch.nn.functional.linear(guidance, policy.model.action_out_proj.weight)
    backbone = backbone_counter.get_total_flops()
    wrench = wrench_counter.get_total_flops()
    return {
        "backbone_gflop": backbone / 1e9,
        "wrench_gflop": wrench / 1e9,
        "overhead": wrench / backbone,
        "wrench_params_m": sum(p.numel() for p in policy.guidance.parameters()) / 1e6,
        "backbone_params_m": sum(p.numel() for p in policy.model.parameters()) / 1e6,
    }


def train_samples_per_s(device: str, batch_size: int, steps: int, repeats: int) -> tuple[float, list[float]]:
    from lerobot_torl.policies.torl_reference.modeling_torl_reference import TorlReferencePolicy

    torch.manual_seed(0)
    cfg = _config(device, fusion="torl", **SMALL)
    policy = TorlReferencePolicy(cfg, dataset_stats=_stats()).train()
    batch = _batch(cfg, batch_size, device)
    batch["action"] = torch.rand(batch_size, cfg.chunk_size, 7, device=device) * 2 - 1
    batch["action_is_pad"] = torch.zeros(batch_size, cfg.chunk_size, dtype=torch.bool, device=device)
    batch["wrench_future_residual"] = torch.randn(batch_size, cfg.chunk_size, 12, device=device)
    optimizer = torch.optim.AdamW([p for p in policy.parameters() if p.requires_grad], lr=1e-4)

    def step():
        loss, _ = policy.forward(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    for _ in range(2):
        step()
    rates = []
    for _ in range(repeats):
        _sync(device)
        start = time.perf_counter()
        for _ in range(steps):
            step()
        _sync(device)
        rates.append(batch_size * steps / (time.perf_counter() - start))
    return statistics.median(rates), rates


def compare(label: str, device: str, warmup: int, calls: int, repeats: int, **overrides) -> None:
    """Both variants timed in alternation (none, torl, none, torl, ...) so load changes hit both alike."""
    none, torl = _pair(device, **overrides)
    batch = _batch(torl.config, 1, device)
    query_latency_ms(none, batch, device, warmup, 1, 1)
    query_latency_ms(torl, batch, device, warmup, 1, 1)
    base_runs, our_runs = [], []
    for _ in range(repeats):
        base_runs.append(query_latency_ms(none, batch, device, 0, calls, 1)[0])
        our_runs.append(query_latency_ms(torl, batch, device, 0, calls, 1)[0])
    base, ours = statistics.median(base_runs), statistics.median(our_runs)
    ratio = statistics.median(o / b for o, b in zip(our_runs, base_runs, strict=True))
    print(
        f"\n[{label}] policy query latency, batch 1, mean of {calls} warm calls after {warmup} warm-ups "
        f"(median of {repeats} alternating repeats), device={device}"
    )
    print(f"  {'fusion=none (pi0.5)':<24}{base:10.2f} ms   runs: {', '.join(f'{m:.2f}' for m in base_runs)}")
    print(f"  {'fusion=torl':<24}{ours:10.2f} ms   runs: {', '.join(f'{m:.2f}' for m in our_runs)}")
    print(f"  {'ratio torl/none':<24}{ratio:10.3f}      (median of per-repeat ratios; +{ours - base:.2f} ms)")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--device", default="cpu", help="torch device for the latency runs (default: %(default)s)"
    )
    parser.add_argument("--warmup", type=int, default=5, help="warm-up calls (default: %(default)s)")
    parser.add_argument("--calls", type=int, default=30, help="timed calls per repeat (default: %(default)s)")
    parser.add_argument(
        "--repeats", type=int, default=5, help="repeats; the median is reported (default: %(default)s)"
    )
    parser.add_argument(
        "--train-batch", type=int, default=8, help="training batch size (default: %(default)s)"
    )
    parser.add_argument(
        "--train-steps", type=int, default=10, help="timed training steps per repeat (default: %(default)s)"
    )
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch CPU threads (default: %(default)s; on a shared 2-core machine more threads "
        "oversubscribe the cores and the timings become noise)",
    )
    parser.add_argument(
        "--pi05-latency", action="store_true", help="also time the pi05 size (needs a CUDA GPU)"
    )
    parser.add_argument(
        "--skip-small", action="store_true", help="skip the small-size latency and throughput"
    )
    args = parser.parse_args(argv)
    torch.set_grad_enabled(False)
    torch.set_num_threads(args.threads)
    print(
        f"torch {torch.__version__}, threads={torch.get_num_threads()}"
        + (f", GPU={torch.cuda.get_device_name()}" if torch.cuda.is_available() else "")
    )

    flops = query_flops(backbone="pi05")
    print(
        "\n[pi05 size] FLOPs of one query (3 cameras 224 px, 200 tokens, H=50, 10 Euler steps), counted on meta"
    )
    print(
        f"  backbone (pi0.5)        {flops['backbone_gflop']:10.1f} GFLOP   ({flops['backbone_params_m']:.0f} M params)"
    )
    print(
        f"  wrench modules          {flops['wrench_gflop']:10.1f} GFLOP   ({flops['wrench_params_m']:.1f} M params)"
    )
    print(
        f"  overhead                {100 * flops['overhead']:10.2f} %        (target <= 5 %; paper 5.5/94.7 ms = 5.8 %)"
    )

    if not args.skip_small:
        small_flops = query_flops(**SMALL)
        print(
            f"\n[small size] FLOPs of one query: backbone {small_flops['backbone_gflop'] * 1e3:.1f} MFLOP, wrench "
            f"modules {small_flops['wrench_gflop'] * 1e3:.1f} MFLOP ({100 * small_flops['overhead']:.1f} %; "
            f"{small_flops['wrench_params_m'] * 1e3:.0f} k vs {small_flops['backbone_params_m'] * 1e3:.0f} k params)"
        )
        compare("small size", args.device, args.warmup, args.calls, args.repeats, **SMALL)
        torch.set_grad_enabled(True)
        rate, runs = train_samples_per_s(args.device, args.train_batch, args.train_steps, args.repeats)
        torch.set_grad_enabled(False)
        print(
            f"\n[small size] training throughput (fusion=torl, batch {args.train_batch}, H=50, forward+backward+AdamW), "
            f"device={args.device}"
        )
        print(
            f"  {rate:.1f} samples/s   (median of {args.repeats}; runs: {', '.join(f'{r:.1f}' for r in runs)})"
        )

    if args.pi05_latency:
        if not args.device.startswith("cuda"):
            raise SystemExit("--pi05-latency needs --device cuda (3.6 B parameters)")
        compare(
            "pi05 size, random weights, bf16",
            args.device,
            args.warmup,
            args.calls,
            args.repeats,
            backbone="pi05",
            dtype="bfloat16",
        )


if __name__ == "__main__":
    main()
