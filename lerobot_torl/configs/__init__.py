"""The paper's settings as files (YAML), shipped with the package.

The repository's top-level ``configs/`` is this folder. Read them with ``config_path(name)``.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path


def config_path(*parts: str) -> Path:
    """Path of a shipped config file, e.g. ``config_path("refiners", "latch_lock.yaml")``."""
    path = Path(str(files(__name__).joinpath(*parts)))
    if not path.is_file():
        raise FileNotFoundError(
            f"no shipped config {'/'.join(parts)} (looked in {Path(str(files(__name__)))})"
        )
    return path
