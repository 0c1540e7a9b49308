"""Every module whose import registers something with LeRobot's registries, in one list.

``lerobot_policy_torl`` imports these when LeRobot loads plugins; ``torl-doctor`` imports each one and
reports what got registered and why anything did not (LeRobot itself swallows plugin import errors).
Each module here must be light: config dataclasses and registry decorators, no torch model code.
"""

from __future__ import annotations

import importlib
import logging
import traceback
from dataclasses import dataclass

logger = logging.getLogger(__name__)

# (module, what it registers) — keep this list the single source of truth.
REGISTRATION_MODULES: tuple[tuple[str, str], ...] = (
    ("lerobot_torl.data.processor_steps", "processor steps: torl_wrench_history, torl_future_wrench"),
)


@dataclass
class RegistrationResult:
    module: str
    what: str
    ok: bool
    error: str | None = None


def register_all(raise_errors: bool = False) -> list[RegistrationResult]:
    results = []
    for module, what in REGISTRATION_MODULES:
        try:
            importlib.import_module(module)
            results.append(RegistrationResult(module, what, True))
        except Exception as exc:  # noqa: BLE001 - reported, and re-raised on request
            if raise_errors:
                raise
            logger.warning("lerobot_torl: could not register %s (%s): %s", module, what, exc)
            results.append(RegistrationResult(module, what, False, "".join(traceback.format_exception_only(exc)).strip()))
    return results
