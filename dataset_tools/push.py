"""``torl-dataset push``: publish a dataset on the Hugging Face Hub with a card describing the tactile schema."""

from __future__ import annotations

import fnmatch
from pathlib import Path

from lerobot_torl.data import schema
from lerobot_torl.data.io import read_info

CARD_TAGS = ["LeRobot", "tactile", "wrench", "torl-vla", "contact-rich"]
# Fills LeRobot's card template fields that it otherwise leaves as "[More Information Needed]".
PAPER = (
    "[TORL-VLA: Tactile Guided Online Reinforcement Learning for Contact-Rich Manipulation]"
    "(https://arxiv.org/abs/2606.09337) (Zheng et al., 2026)"
)
CITATION_BIBTEX = """@article{zheng2026torlvla,
  title   = {TORL-VLA: Tactile Guided Online Reinforcement Learning for Contact-Rich Manipulation},
  author  = {Zheng and others},
  journal = {arXiv preprint arXiv:2606.09337},
  year    = {2026}
}"""
CARD_FIELDS = {"paper": PAPER, "citation_bibtex": CITATION_BIBTEX}


def schema_description(info: dict) -> str:
    features = info["features"]
    labels = features.get(schema.STAGE, {}).get(schema.LABELS_KEY, [])
    cameras = [k.removeprefix(schema.IMAGE_PREFIX) for k in features if k.startswith(schema.IMAGE_PREFIX)]
    taxels = all(schema.tactile_key(p) in features for p in schema.PADS)
    return "\n".join(
        [
            "A tactile manipulation dataset in the `lerobot_torl` schema (TORL-VLA, arXiv 2606.09337).",
            "",
            "| column | shape | meaning |",
            "|---|---|---|",
            *[f"| `{schema.image_key(c)}` | H x W x 3 | {c} camera |" for c in cameras],
            f"| `{schema.STATE}` | 7 | {', '.join(schema.STATE_NAMES)} (rad, gripper opening in m) |",
            f"| `{schema.WRENCH}` | 12 | {', '.join(schema.WRENCH_NAMES)}: fingertip wrench per pad (N, N·m, pad frame, force applied by the object on the pad) |",
            *(
                [
                    f"| `{schema.tactile_key(p)}` | 8 x 6 x 3 | raw taxel forces of the {p} pad (N, pad frame) |"
                    for p in schema.PADS
                ]
                if taxels
                else []
            ),
            f"| `{schema.ACTION}` | 7 | absolute joint/gripper targets, same names and units as the state |",
            f"| `{schema.IS_INTERVENTION}` | 1 | control source per step: 0 = policy, 1 = human |",
            f"| `{schema.STAGE}` | 1 | stage label index into {labels} |",
            f"| `{schema.REWARD}`, `{schema.DONE}` | 1 | sparse stage-success reward, episode end |",
            "",
            f"Recorded at {info['fps']} Hz. Validate with `torl-dataset validate`; plot with `torl-dataset plot`.",
        ]
    )


def files_to_upload(root: Path, push_videos: bool = True) -> list[Path]:
    ignore = ["images/*"] + ([] if push_videos else ["videos/*"])
    files = [p.relative_to(root) for p in sorted(root.rglob("*")) if p.is_file()]
    return [
        f
        for f in files
        if not any(fnmatch.fnmatch(str(f), pat) for pat in ignore) and not f.name.startswith(".")
    ]


def push(
    root: str | Path,
    repo_id: str,
    dry_run: bool = False,
    private: bool | None = None,
    push_videos: bool = True,
    license: str = "apache-2.0",
) -> list[Path]:
    root = Path(root)
    info = read_info(root)
    files = files_to_upload(root, push_videos)
    description = schema_description(info)
    if dry_run:
        return files
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    dataset = LeRobotDataset(repo_id, root=root, download_videos=False)
    dataset.push_to_hub(
        tags=CARD_TAGS,
        license=license,
        private=private,
        push_videos=push_videos,
        dataset_description=description,
        **CARD_FIELDS,
    )
    return files


def card_text(root: str | Path, repo_id: str, license: str = "apache-2.0") -> str:
    from lerobot.datasets.utils import DatasetInfo, create_lerobot_dataset_card

    info = read_info(root)
    card = create_lerobot_dataset_card(
        tags=CARD_TAGS[1:],
        dataset_info=DatasetInfo.from_dict(info),
        license=license,
        repo_id=repo_id,
        dataset_description=schema_description(info),
        **CARD_FIELDS,
    )
    return str(card)
