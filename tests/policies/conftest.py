"""Fixtures for the torl_reference tests (helpers in policy_helpers.py)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))

from policy_helpers import build_small  # noqa: E402


@pytest.fixture(scope="session")
def small_policy_bundle(synthetic_dataset):
    torch.manual_seed(0)
    return build_small(synthetic_dataset)
