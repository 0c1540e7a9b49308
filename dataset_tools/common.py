"""Shared plumbing for the ``torl-dataset`` commands: finding a dataset from a path or a Hub repo id."""

from __future__ import annotations

import os
from pathlib import Path

from lerobot_torl.data.io import DatasetError


def lerobot_home() -> Path:
    return Path(
        os.environ.get("HF_LEROBOT_HOME", Path(os.environ.get("HF_HOME", "~/.cache/huggingface")) / "lerobot")
    ).expanduser()


def resolve_dataset(path_or_repo: str, download: bool = True) -> Path:
    """A local dataset directory for ``path_or_repo``.

    A path that exists is used as is. Otherwise ``path_or_repo`` is read as a Hub repo id: first
    ``$HF_LEROBOT_HOME/<repo_id>``, then (unless offline) its ``meta/`` and ``data/`` are downloaded there —
    never the videos, which no dataset tool needs.
    """
    path = Path(path_or_repo).expanduser()
    if path.exists():
        return path
    if path_or_repo.count("/") != 1 or path_or_repo.startswith(("/", ".", "~")):
        raise DatasetError(
            f"{path_or_repo}: no such directory (and not a Hub repo id of the form owner/name)"
        )
    return resolve_repo_id(path_or_repo, download=download)


def resolve_repo_id(path_or_repo: str, download: bool = True) -> Path:
    """The local copy of the Hub dataset ``path_or_repo`` (``owner/name``): ``$HF_LEROBOT_HOME/<repo_id>``,
    else (unless offline) its ``meta/`` and ``data/`` downloaded there."""
    if path_or_repo.count("/") != 1 or path_or_repo.startswith(("/", ".", "~")):
        raise DatasetError(f"{path_or_repo}: not a Hub repo id of the form owner/name")
    local = lerobot_home() / path_or_repo
    if local.exists():
        return local
    if not download or os.environ.get("HF_HUB_OFFLINE") == "1":
        raise DatasetError(
            f"{path_or_repo}: not found locally ({local}) and the Hub is offline (HF_HUB_OFFLINE=1)"
        )
    from huggingface_hub import snapshot_download

    try:
        snapshot_download(
            path_or_repo, repo_type="dataset", local_dir=local, allow_patterns=["meta/**", "data/**"]
        )
    except Exception as exc:  # noqa: BLE001 - hub errors come in many types; the message says what failed
        raise DatasetError(f"{path_or_repo}: could not download from the Hub ({exc})") from exc
    return local
