"""``torl-eval``: the paper's evaluation protocol, its tables, and the latency benchmark.

  torl-eval protocol --policy.path=CKPT --env.type=torl_latchbox [--method NAME] [--tasks T ...] [--trials N] [--out DIR]
  torl-eval table RUN.json [RUN.json ...] [--out TABLE.md]
  torl-eval plots --policy.path=CKPT --dataset.root=DIR [--estimator DIR [--token-encoder DIR]] [--out DIR]
  torl-eval latency --base.path=NONE_CKPT --policy.path=TORL_POLICY [--device cuda]
  torl-eval open-loop --policy.path=CKPT --dataset.root=DIR [--frames 64] [--draws 4]

``protocol`` scores one method on the held-out scoring split of configs/eval_protocol.yaml (30 trials per
task by default, no interventions, no updates) and writes ``<out>/<method>.json``; ``table`` renders
several runs in the paper's layout next to the paper's real-robot numbers.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from lerobot_torl.eval.protocol import (
    PAPER_ONLINE_ABLATIONS,
    PAPER_REFERENCE_ABLATIONS,
    TASKS,
    ablation_table,
    failure_table,
    load_split,
    main_table,
    results_to_json,
    run_protocol,
    write_json,
)


def protocol_actor_factory(policy_path: str, device: str, method: str):
    """task id -> actor; the policy is prompted with the env's task description, as lerobot-eval does
    (prompting it with the task id gave a latch reference 5/30 where lerobot-eval scored 26/30)."""
    from lerobot_torl.envs.tasks import TASK_DESCRIPTIONS
    from lerobot_torl.eval.actors import LeRobotPolicyActor

    return lambda task: LeRobotPolicyActor(policy_path, TASK_DESCRIPTIONS[task], device=device, name=method)


def _protocol(args) -> int:
    if args.env_type != "torl_latchbox":
        print(
            f"error: --env.type={args.env_type}: the protocol runs on the sim twin (torl_latchbox)",
            file=sys.stderr,
        )
        return 2
    split = load_split(args.split, trials=args.trials)
    tasks = tuple(args.tasks or ([args.env_task] if args.env_task else TASKS))
    method = args.method or Path(args.policy_path).resolve().parent.parent.name
    env_kwargs = {"image_size": tuple(args.image_size)} if args.image_size else {}
    env_kwargs["randomize"] = args.env_randomize
    results = run_protocol(
        protocol_actor_factory(args.policy_path, args.device, method), tasks, split, env_kwargs=env_kwargs
    )
    payload = results_to_json(method, results, split)
    payload["randomize"] = args.env_randomize
    out = write_json(payload, Path(args.out) / f"{re.sub(r'[^A-Za-z0-9_.-]+', '_', method).strip('_')}.json")
    print(main_table([payload]))
    print()
    print(failure_table([payload]))
    print(f"\nwrote {out}")
    return 0


def _table(args) -> int:
    runs = [json.loads(Path(p).read_text()) for p in args.runs]
    text = (
        "\n\n".join(
            [
                main_table(runs),
                failure_table(runs),
                ablation_table(
                    runs, PAPER_REFERENCE_ABLATIONS, "Reference ablations (name a run after a row to fill it)"
                ),
                ablation_table(runs, PAPER_ONLINE_ABLATIONS, "Online ablations"),
            ]
        )
        + "\n"
    )
    if args.out:
        Path(args.out).write_text(text)
    print(text)
    return 0


def _latency(args) -> int:
    from lerobot_torl.eval.latency import latency_table, measure

    rows, sizes = measure(
        args.base_path,
        args.policy_path,
        stage=args.stage,
        task=args.task,
        image_size=tuple(args.image_size),
        device=args.device,
        warmup=args.warmup,
        calls=args.calls,
    )
    text = latency_table(rows, sizes, args.device, args.warmup, args.calls)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text + "\n")
    print(text)
    return 0


def _plots(args) -> int:
    from lerobot_torl.eval.plots import future_wrench_figures, stage_trace_figure

    paths = future_wrench_figures(
        args.policy_path, args.dataset_root, args.out, queries=args.queries, device=args.device
    )
    if args.estimator:
        paths.append(
            stage_trace_figure(
                args.estimator,
                args.dataset_root,
                args.episode,
                args.out,
                reference_path=args.policy_path,
                token_encoder_path=args.token_encoder,
            )
        )
    for path in paths:
        print(f"wrote {path}")
    return 0


def _open_loop(args) -> int:
    from lerobot_torl.eval.open_loop import open_loop_report

    report = open_loop_report(
        args.policy_path,
        args.dataset_root,
        frames=args.frames,
        draws=args.draws,
        seed=args.seed,
        device=args.device,
    )
    print(report.table())
    return 0


def _bool(text: str) -> bool:
    if text.lower() not in ("true", "false"):
        raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")
    return text.lower() == "true"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="torl-eval", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    p = sub.add_parser("protocol", help="score a policy on the held-out split (N trials per task)")
    p.add_argument(
        "--policy.path",
        dest="policy_path",
        required=True,
        help="LeRobot checkpoint (…/checkpoints/N/pretrained_model)",
    )
    p.add_argument("--env.type", dest="env_type", default="torl_latchbox")
    p.add_argument("--env.task", dest="env_task", choices=TASKS, default=None, help="score one task only")
    p.add_argument(
        "--tasks", nargs="+", choices=TASKS, default=None, help="tasks to score (default: all four)"
    )
    p.add_argument(
        "--env.randomize",
        dest="env_randomize",
        type=_bool,
        default=True,
        metavar="{true,false}",
        help="false: the nominal scene on every seed (the learnability ladder's R0, docs/reference.md); "
        "default true, the protocol's randomised scenes",
    )
    p.add_argument(
        "--trials", type=int, default=None, help="trials per task (default: configs/eval_protocol.yaml, 30)"
    )
    p.add_argument(
        "--split", default=None, help="scoring split YAML (default: the shipped configs/eval_protocol.yaml)"
    )
    p.add_argument("--method", default=None, help="row name in the tables (default: the run folder name)")
    p.add_argument(
        "--image-size",
        nargs=2,
        type=int,
        default=None,
        metavar=("H", "W"),
        help="camera size the policy was trained on",
    )
    p.add_argument("--device", default="cpu")
    p.add_argument("--out", default="outputs/eval", help="folder for <method>.json")
    p.set_defaults(func=_protocol)
    p = sub.add_parser("latency", help="the paper's Table 10: per-component and end-to-end query latency")
    p.add_argument(
        "--base.path",
        dest="base_path",
        required=True,
        help="fusion=none torl_reference checkpoint (the pi0.5-style base)",
    )
    p.add_argument(
        "--policy.path",
        dest="policy_path",
        required=True,
        help="deployable torl policy (torl-deploy) with estimator + refiner",
    )
    p.add_argument("--stage", default="latch_lock", help="refined stage whose actor is timed")
    p.add_argument("--task", default="latch", help="sim task the observation comes from")
    p.add_argument("--image-size", nargs=2, type=int, default=(48, 64), metavar=("H", "W"))
    p.add_argument("--device", default="cpu")
    p.add_argument("--warmup", type=int, default=5, help="warm-up calls per row (paper: 5)")
    p.add_argument("--calls", type=int, default=30, help="timed calls per row (paper: 30)")
    p.add_argument("--out", default=None, help="also write the table (Markdown) here")
    p.set_defaults(func=_latency)
    p = sub.add_parser("plots", help="Figs. 11/13 (future wrench) and 9 (stage trace) from trained parts")
    p.add_argument(
        "--policy.path",
        dest="policy_path",
        required=True,
        help="torl_reference checkpoint that predicts future wrench",
    )
    p.add_argument("--dataset.root", dest="dataset_root", required=True, help="dataset in the project schema")
    p.add_argument("--estimator", default=None, help="stage estimator directory (adds stage_trace.png)")
    p.add_argument(
        "--token-encoder",
        dest="token_encoder",
        default=None,
        help="the reference's token encoder (an estimator with the z_vla stream reads it)",
    )
    p.add_argument("--episode", type=int, default=0, help="episode of the stage trace")
    p.add_argument("--queries", type=int, default=4, help="contact query times in the Fig. 13 panel")
    p.add_argument("--device", default="cpu")
    p.add_argument("--out", default="outputs/plots")
    p.set_defaults(func=_plots)
    p = sub.add_parser(
        "open-loop",
        help="a torl_reference checkpoint's action error on its training frames "
        "vs the demonstrator's command - state gap",
    )
    p.add_argument("--policy.path", dest="policy_path", required=True, help="torl_reference checkpoint")
    p.add_argument("--dataset.root", dest="dataset_root", required=True, help="dataset it was trained on")
    p.add_argument("--frames", type=int, default=64, help="random frames (default %(default)s)")
    p.add_argument(
        "--draws", type=int, default=4, help="flow-matching noise draws per frame (default %(default)s)"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu")
    p.set_defaults(func=_open_loop)
    p = sub.add_parser("table", help="render protocol runs in the paper's layout")
    p.add_argument("runs", nargs="+")
    p.add_argument("--out", default=None)
    p.set_defaults(func=_table)
    return parser


def main(argv: list[str] | None = None) -> int:
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")  # the sim renders headless unless told otherwise
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
