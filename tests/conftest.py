"""Shared fixtures. Helpers live in tests/helpers/ (``from tests.helpers.torl_testing import ...``)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from tests.helpers.torl_testing import write_synthetic_dataset

# The suite is offline and hermetic even when pytest is started by hand (scripts/test.sh sets these too).
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="session")
def synthetic_dataset(tmp_path_factory) -> Path:
    """A read-only 2-episode x 30-frame dataset with images (PNG in parquet). Copy it before editing."""
    return write_synthetic_dataset(tmp_path_factory.mktemp("datasets") / "synthetic")


@pytest.fixture
def dataset_copy(synthetic_dataset, tmp_path) -> Path:
    dst = tmp_path / "copy"
    shutil.copytree(synthetic_dataset, dst)
    return dst


@pytest.fixture(autouse=True)
def _forget_registered_training_dataset():
    """A policy built with dataset_meta registers its training dataset process-wide; tests start clean."""
    yield
    from lerobot_torl.data import processor_steps

    processor_steps._training_dataset.clear()
