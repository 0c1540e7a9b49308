"""``torl-dataset``: validate, inspect, convert, label, plot and publish datasets in the lerobot_torl schema.

Exit codes: 0 success (validate: clean), 1 problems found or the command failed on bad input,
2 the path is not a dataset. Commands that write build their output in a temporary directory and
rename it into place, so an error or Ctrl-C never leaves a half-written dataset where a good one was.
"""

from __future__ import annotations

import argparse
import json
import sys

from lerobot_torl.data import schema
from lerobot_torl.data.io import DatasetError

EXIT_OK, EXIT_PROBLEMS, EXIT_NOT_A_DATASET = 0, 1, 2


def _cmd_validate(args) -> int:
    from dataset_tools.common import resolve_dataset
    from dataset_tools.validate import validate

    try:
        report = validate(
            resolve_dataset(args.dataset), expect_fps=args.fps, max_per_check=args.max_per_check
        )
    except DatasetError as exc:
        if args.json:
            print(json.dumps({"root": args.dataset, "ok": False, "not_a_dataset": str(exc)}))
        else:
            print(f"not a dataset: {exc}", file=sys.stderr)
        return EXIT_NOT_A_DATASET
    if args.json:
        print(report.to_json())
    else:
        for problem in report.problems:
            print(problem.line())
        verdict = "OK" if report.ok else f"{len(report.problems)} problem(s)"
        print(
            f"{report.root}: {report.episodes} episodes, {report.frames} frames at {report.fps} fps — {verdict}"
        )
    return EXIT_OK if report.ok else EXIT_PROBLEMS


def _cmd_info(args) -> int:
    from dataset_tools.common import resolve_dataset
    from dataset_tools.info import dataset_summary, format_summary

    summary = dataset_summary(resolve_dataset(args.dataset))
    print(json.dumps(summary, indent=2) if args.json else format_summary(summary))
    return EXIT_OK


def _cmd_from_state(args) -> int:
    from dataset_tools.common import resolve_dataset
    from dataset_tools.convert import from_state

    out = from_state(
        resolve_dataset(args.dataset),
        args.out,
        stage_labels=tuple(args.stage_labels),
        overwrite=args.overwrite,
    )
    print(f"wrote {out}")
    return EXIT_OK


def _cmd_label_stages(args) -> int:
    from dataset_tools.common import resolve_dataset
    from dataset_tools.labels import label_stages

    out = label_stages(
        resolve_dataset(args.dataset),
        args.ranges,
        out=args.out,
        labels=tuple(args.stage_labels) if args.stage_labels else None,
        default=args.default,
        overwrite=args.overwrite,
    )
    print(f"wrote stage labels to {out}")
    return EXIT_OK


def _cmd_stats(args) -> int:
    from dataset_tools.common import resolve_dataset
    from dataset_tools.stats import recompute_stats

    root = resolve_dataset(args.dataset)
    stats = recompute_stats(root)
    print(f"recomputed statistics of {len(stats)} numeric column(s) in {root / 'meta' / 'stats.json'}")
    return EXIT_OK


def _cmd_plot(args) -> int:
    from dataset_tools.common import resolve_dataset
    from dataset_tools.plot import plot_episode

    out = plot_episode(
        resolve_dataset(args.dataset),
        args.episode,
        args.out or f"episode_{args.episode:03d}_wrench.png",
        frame=args.frame,
    )
    print(f"wrote {out}")
    return EXIT_OK


def _cmd_viz(args) -> int:
    from dataset_tools.common import resolve_dataset
    from dataset_tools.viz import visualize_episode

    out = visualize_episode(resolve_dataset(args.dataset), args.episode, save=args.save)
    if out is not None:
        print(f"wrote {out} (open it with: rerun {out})")
    return EXIT_OK


def _cmd_push(args) -> int:
    from dataset_tools.common import resolve_dataset
    from dataset_tools.push import card_text, push

    root = resolve_dataset(args.dataset)
    files = push(
        root, args.repo_id, dry_run=args.dry_run, private=args.private, push_videos=not args.no_videos
    )
    if args.dry_run:
        print(f"would upload {len(files)} file(s) from {root} to dataset repo {args.repo_id}:")
        for f in files:
            print(f"  {f}")
        print("\n--- dataset card (README.md) ---")
        print(card_text(root, args.repo_id))
    else:
        print(f"pushed {len(files)} file(s) to https://huggingface.co/datasets/{args.repo_id}")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="torl-dataset", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser(
        "validate", help="check a dataset against the schema (exit 0 clean, 1 problems, 2 not a dataset)"
    )
    p.add_argument("dataset", metavar="PATH_OR_REPO")
    p.add_argument(
        "--fps",
        type=float,
        default=None,
        help="require this fps (default: any; timestamps must match the declared fps)",
    )
    p.add_argument(
        "--max-per-check",
        type=int,
        default=10,
        help="lines printed per check and column before summarising (default 10)",
    )
    p.add_argument("--json", action="store_true", help="machine-readable report")
    p.set_defaults(func=_cmd_validate)

    p = sub.add_parser(
        "info", help="episodes, frames, fps, cameras, wrench ranges, intervention ratio, stage histogram"
    )
    p.add_argument("dataset", metavar="PATH_OR_REPO")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_info)

    p = sub.add_parser(
        "from-state",
        help="convert a stock lerobot-record dataset (wrench inside observation.state) to the schema",
    )
    p.add_argument("dataset", metavar="PATH_OR_REPO")
    p.add_argument(
        "--out", required=True, help="directory of the converted dataset (the input is never modified)"
    )
    p.add_argument(
        "--stage-labels",
        nargs="+",
        default=list(schema.DEFAULT_STAGE_LABELS),
        help="stage label names (default: %(default)s)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    p.set_defaults(func=_cmd_from_state)

    p = sub.add_parser(
        "label-stages", help="write per-frame stage labels from a CSV/JSON of frame ranges per episode"
    )
    p.add_argument("dataset", metavar="PATH_OR_REPO")
    p.add_argument(
        "--ranges",
        required=True,
        help="CSV (episode,start,end,stage; end exclusive) or JSON list of the same",
    )
    p.add_argument(
        "--out", default=None, help="write a new dataset here (default: edit in place, atomically)"
    )
    p.add_argument("--stage-labels", nargs="+", default=None, help="replace the dataset's stage label names")
    p.add_argument(
        "--default", default="base", help="label of frames outside every range (default: %(default)s)"
    )
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    p.set_defaults(func=_cmd_label_stages)

    p = sub.add_parser(
        "stats", help="recompute statistics of the numeric columns (after conversion or labelling)"
    )
    p.add_argument("dataset", metavar="PATH_OR_REPO")
    p.set_defaults(func=_cmd_stats)

    p = sub.add_parser(
        "plot", help="PNG of an episode's 12 wrench channels, actions, stage bands, control source and taxels"
    )
    p.add_argument("dataset", metavar="PATH_OR_REPO")
    p.add_argument("--episode", type=int, default=0)
    p.add_argument(
        "--frame", type=int, default=None, help="frame of the taxel heat-maps (default: the peak-force frame)"
    )
    p.add_argument("--out", default=None, help="PNG path (default: episode_<N>_wrench.png)")
    p.set_defaults(func=_cmd_plot)

    p = sub.add_parser(
        "viz",
        help="an episode in the rerun viewer: LeRobot's cameras/state/action plus wrench, taxels, stage, control source",
    )
    p.add_argument("dataset", metavar="PATH_OR_REPO")
    p.add_argument("--episode", type=int, default=0)
    p.add_argument(
        "--save", default=None, metavar="RRD", help="write a .rrd recording instead of opening the viewer"
    )
    p.set_defaults(func=_cmd_viz)

    p = sub.add_parser(
        "push", help="push to the Hugging Face Hub with a dataset card describing the tactile schema"
    )
    p.add_argument("dataset", metavar="PATH")
    p.add_argument("--repo-id", required=True, help="Hub dataset repo, e.g. your-name/latchbox_demos")
    p.add_argument(
        "--dry-run",
        action="store_true",
        help="list what would be uploaded and print the card; upload nothing",
    )
    p.add_argument("--private", action="store_true", default=None)
    p.add_argument("--no-videos", action="store_true", help="do not upload videos/")
    p.set_defaults(func=_cmd_push)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except DatasetError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return (
            EXIT_NOT_A_DATASET
            if "not a LeRobot dataset" in str(exc) or "no such directory" in str(exc)
            else EXIT_PROBLEMS
        )
    except (FileExistsError, KeyError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_PROBLEMS
    except KeyboardInterrupt:
        print("interrupted: nothing was replaced", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
