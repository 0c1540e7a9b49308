"""``torl-dataset``: validate, inspect, convert, label, plot and publish datasets in the lerobot_torl schema.

  torl-dataset validate --dataset.root=DIR [--fps=N] [--max_per_check=10] [--json=true]
  torl-dataset info --dataset.root=DIR [--json=true]
  torl-dataset from-state --dataset.root=DIR --output_dir=OUT [--stage_labels='[base,...]'] [--overwrite=true]
  torl-dataset label-stages --dataset.root=DIR --ranges=ranges.csv [--output_dir=OUT] [--default=base]
  torl-dataset stats --dataset.root=DIR
  torl-dataset plot --dataset.root=DIR [--episode_index=0] [--frame=F] [--output_path=PNG]
  torl-dataset viz --dataset.root=DIR [--episode_index=0] [--output_path=ep.rrd]
  torl-dataset push --dataset.root=DIR --dataset.repo_id=you/name [--dry_run=true] [--push_videos=false]

The dataset is ``--dataset.root`` (a local directory) or, where it reads one, ``--dataset.repo_id`` (a Hub
repo id: ``$HF_LEROBOT_HOME/<repo_id>``, else its meta/ and data/ are downloaded). The first argument is the
command; the flags after it are that command's draccus config (also from ``--config_path``), named as in
LeRobot's CLIs; ``torl-dataset <command> --help`` lists them.

Exit codes: 0 success (validate: clean), 1 problems found or the command failed on bad input,
2 the path is not a dataset or a bad flag. Commands that write build their output in a temporary directory and
rename it into place, so an error or Ctrl-C never leaves a half-written dataset where a good one was.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

from lerobot_torl.config_errors import ConfigError, check_range, parse_subcommand_or_exit
from lerobot_torl.data import schema
from lerobot_torl.data.io import DatasetError

EXIT_OK, EXIT_PROBLEMS, EXIT_NOT_A_DATASET = 0, 1, 2


@dataclass
class DatasetArg:
    """The dataset read (lerobot's --dataset.* names): a local directory or a Hub repo id."""

    root: str | None = None  # local dataset directory
    # Hub dataset repo id (owner/name), read when --dataset.root is not given: $HF_LEROBOT_HOME/<repo_id>,
    # else its meta/ and data/ are downloaded there (never the videos; not with HF_HUB_OFFLINE=1)
    repo_id: str | None = None

    def require(self) -> None:
        if self.root is None and self.repo_id is None:
            raise ConfigError(
                "--dataset.root is required: the dataset directory (or --dataset.repo_id=owner/name)"
            )

    @property
    def name(self) -> str:
        return self.root if self.root is not None else str(self.repo_id)

    def resolve(self) -> Path:
        """The local dataset directory; a DatasetError where it is missing."""
        from dataset_tools.common import resolve_repo_id

        if self.root is None:
            return resolve_repo_id(self.repo_id)
        path = Path(self.root).expanduser()
        if not path.exists():
            raise DatasetError(f"--dataset.root={self.root}: no such directory ({path.resolve()})")
        return path


@dataclass
class PushDatasetArg:
    """The dataset pushed and where (lerobot-record's --dataset.* names)."""

    root: str | None = None  # required: local dataset directory
    repo_id: str | None = None  # required: Hub dataset repo to push to, e.g. your-name/latchbox_demos
    private: bool | None = None  # true: a private repo; None: the Hub's default for the owner

    @property
    def name(self) -> str:
        return str(self.root)

    def resolve(self) -> Path:
        return DatasetArg(root=self.root).resolve()


@dataclass
class ValidateConfig:
    """torl-dataset validate: check a dataset against the schema (exit 0 clean, 1 problems, 2 not a
    dataset)."""

    dataset: DatasetArg = field(default_factory=DatasetArg)
    fps: float | None = None  # require this fps (default: any; timestamps must match the declared fps)
    max_per_check: int = 10  # lines printed per check and column before summarising (>= 0)
    json: bool = False  # true: a machine-readable report

    def __post_init__(self) -> None:
        self.dataset.require()
        check_range("--max_per_check", self.max_per_check, low=0)


@dataclass
class InfoConfig:
    """torl-dataset info: episodes, frames, fps, cameras, wrench ranges, intervention ratio, stage
    histogram."""

    dataset: DatasetArg = field(default_factory=DatasetArg)
    json: bool = False  # true: the summary as JSON

    def __post_init__(self) -> None:
        self.dataset.require()


@dataclass
class FromStateConfig:
    """torl-dataset from-state: convert a stock lerobot-record dataset (wrench inside observation.state) to
    the schema."""

    dataset: DatasetArg = field(default_factory=DatasetArg)
    # required: directory of the converted dataset (the input is never modified)
    output_dir: str | None = None
    # stage label names, e.g. '[base,cup_insert]'
    stage_labels: list[str] = field(default_factory=lambda: list(schema.DEFAULT_STAGE_LABELS))
    overwrite: bool = False  # replace --output_dir if it exists

    def __post_init__(self) -> None:
        self.dataset.require()
        if self.output_dir is None:
            raise ConfigError("--output_dir is required: the directory of the converted dataset")
        if not self.stage_labels:
            raise ConfigError("--stage_labels must name at least one stage")


@dataclass
class LabelStagesConfig:
    """torl-dataset label-stages: write per-frame stage labels from a CSV/JSON of frame ranges per episode."""

    dataset: DatasetArg = field(default_factory=DatasetArg)
    # required: CSV (episode,start,end,stage; end exclusive) or JSON list of the same
    ranges: str | None = None
    output_dir: str | None = None  # write a new dataset here (default: edit in place, atomically)
    stage_labels: list[str] | None = None  # replace the dataset's stage label names, e.g. '[base,cup_insert]'
    default: str = "base"  # label of frames outside every range
    overwrite: bool = False  # replace --output_dir if it exists

    def __post_init__(self) -> None:
        self.dataset.require()
        if self.ranges is None:
            raise ConfigError(
                "--ranges is required: a CSV (episode,start,end,stage) or JSON file of frame ranges"
            )
        if self.stage_labels is not None and not self.stage_labels:
            raise ConfigError("--stage_labels must name at least one stage")


@dataclass
class StatsConfig:
    """torl-dataset stats: recompute statistics of the numeric columns (after conversion or labelling)."""

    dataset: DatasetArg = field(default_factory=DatasetArg)

    def __post_init__(self) -> None:
        self.dataset.require()


@dataclass
class PlotConfig:
    """torl-dataset plot: PNG of an episode's 12 wrench channels, actions, stage bands, control source and
    taxels."""

    dataset: DatasetArg = field(default_factory=DatasetArg)
    episode_index: int = 0  # the episode plotted
    frame: int | None = None  # frame of the taxel heat-maps (default: the peak-force frame)
    output_path: str | None = None  # PNG path (default: episode_<N>_wrench.png)

    def __post_init__(self) -> None:
        self.dataset.require()


@dataclass
class VizConfig:
    """torl-dataset viz: an episode in the rerun viewer: LeRobot's cameras/state/action plus wrench, taxels,
    stage, control source."""

    dataset: DatasetArg = field(default_factory=DatasetArg)
    episode_index: int = 0  # the episode shown
    output_path: str | None = None  # write a .rrd recording here instead of opening the viewer

    def __post_init__(self) -> None:
        self.dataset.require()


@dataclass
class PushConfig:
    """torl-dataset push: push to the Hugging Face Hub with a dataset card describing the tactile schema."""

    dataset: PushDatasetArg = field(default_factory=PushDatasetArg)
    dry_run: bool = False  # true: list what would be uploaded and print the card; upload nothing
    push_videos: bool = True  # false: do not upload videos/

    def __post_init__(self) -> None:
        if self.dataset.root is None:
            raise ConfigError("--dataset.root is required: the local dataset directory to push")
        if self.dataset.repo_id is None:
            raise ConfigError(
                "--dataset.repo_id is required: the Hub dataset repo, e.g. your-name/latchbox_demos"
            )


def run_validate(cfg: ValidateConfig) -> int:
    from dataset_tools.validate import validate

    try:
        report = validate(cfg.dataset.resolve(), expect_fps=cfg.fps, max_per_check=cfg.max_per_check)
    except DatasetError as exc:
        if cfg.json:
            print(json.dumps({"root": cfg.dataset.name, "ok": False, "not_a_dataset": str(exc)}))
        else:
            print(f"not a dataset: {exc}", file=sys.stderr)
        return EXIT_NOT_A_DATASET
    if cfg.json:
        print(report.to_json())
    else:
        for problem in report.problems:
            print(problem.line())
        verdict = "OK" if report.ok else f"{len(report.problems)} problem(s)"
        print(
            f"{report.root}: {report.episodes} episodes, {report.frames} frames at {report.fps} fps — {verdict}"
        )
    return EXIT_OK if report.ok else EXIT_PROBLEMS


def run_info(cfg: InfoConfig) -> int:
    from dataset_tools.info import dataset_summary, format_summary

    summary = dataset_summary(cfg.dataset.resolve())
    print(json.dumps(summary, indent=2) if cfg.json else format_summary(summary))
    return EXIT_OK


def run_from_state(cfg: FromStateConfig) -> int:
    from dataset_tools.convert import from_state

    out = from_state(
        cfg.dataset.resolve(),
        cfg.output_dir,
        stage_labels=tuple(cfg.stage_labels),
        overwrite=cfg.overwrite,
    )
    print(f"wrote {out}")
    return EXIT_OK


def run_label_stages(cfg: LabelStagesConfig) -> int:
    from dataset_tools.labels import label_stages

    out = label_stages(
        cfg.dataset.resolve(),
        cfg.ranges,
        out=cfg.output_dir,
        labels=tuple(cfg.stage_labels) if cfg.stage_labels else None,
        default=cfg.default,
        overwrite=cfg.overwrite,
    )
    print(f"wrote stage labels to {out}")
    return EXIT_OK


def run_stats(cfg: StatsConfig) -> int:
    from dataset_tools.stats import recompute_stats

    root = cfg.dataset.resolve()
    stats = recompute_stats(root)
    print(f"recomputed statistics of {len(stats)} numeric column(s) in {root / 'meta' / 'stats.json'}")
    return EXIT_OK


def run_plot(cfg: PlotConfig) -> int:
    from dataset_tools.plot import plot_episode

    out = plot_episode(
        cfg.dataset.resolve(),
        cfg.episode_index,
        cfg.output_path or f"episode_{cfg.episode_index:03d}_wrench.png",
        frame=cfg.frame,
    )
    print(f"wrote {out}")
    return EXIT_OK


def run_viz(cfg: VizConfig) -> int:
    from dataset_tools.viz import visualize_episode

    out = visualize_episode(cfg.dataset.resolve(), cfg.episode_index, save=cfg.output_path)
    if out is not None:
        print(f"wrote {out} (open it with: rerun {out})")
    return EXIT_OK


def run_push(cfg: PushConfig) -> int:
    from dataset_tools.push import card_text, push

    root, repo_id = cfg.dataset.resolve(), cfg.dataset.repo_id
    files = push(root, repo_id, dry_run=cfg.dry_run, private=cfg.dataset.private, push_videos=cfg.push_videos)
    if cfg.dry_run:
        print(f"would upload {len(files)} file(s) from {root} to dataset repo {repo_id}:")
        for f in files:
            print(f"  {f}")
        print("\n--- dataset card (README.md) ---")
        print(card_text(root, repo_id))
    else:
        print(f"pushed {len(files)} file(s) to https://huggingface.co/datasets/{repo_id}")
    return EXIT_OK


COMMANDS = {
    "validate": (ValidateConfig, run_validate),
    "info": (InfoConfig, run_info),
    "from-state": (FromStateConfig, run_from_state),
    "label-stages": (LabelStagesConfig, run_label_stages),
    "stats": (StatsConfig, run_stats),
    "plot": (PlotConfig, run_plot),
    "viz": (VizConfig, run_viz),
    "push": (PushConfig, run_push),
}


def main(argv: list[str] | None = None) -> int:
    command, cfg = parse_subcommand_or_exit(
        COMMANDS,
        args=argv,
        prog="torl-dataset",
        description=__doc__,
    )
    try:
        return COMMANDS[command][1](cfg)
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
