"""Fixtures for the torl_reference tests (helpers in tests/helpers/policy_helpers.py)."""

from __future__ import annotations

import pytest
import torch

from tests.helpers.policy_helpers import build_small


@pytest.fixture(scope="session")
def small_policy_bundle(synthetic_dataset):
    torch.manual_seed(0)
    return build_small(synthetic_dataset)
