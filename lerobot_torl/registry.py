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
    ("lerobot_torl.data.processor_steps", "processor step torl_wrench_windows (wrench history + future residual targets)"),
    ("lerobot_torl.policies.torl_reference.configuration_torl_reference", "policy config torl_reference (Stage I reference model)"),
    ("lerobot_torl.policies.torl_reference.processor_torl_reference", "processor step torl_tokenizer_processor (pi0.5 tokenizer or the shipped offline one)"),
    ("lerobot_torl.robots.piper_pika.config_piper_pika", "robot piper_pika (Piper arm + Pika gripper + fingertip pads)"),
    ("lerobot_torl.robots.teleop.config_piper_pika_teleop", "teleoperator piper_pika_teleop (leader + takeover toggle)"),
    ("lerobot_torl.envs.configuration_latchbox", "env torl_latchbox (MuJoCo latch-box sim twin: coffee_cup, latch, egg, full_task)"),
    ("lerobot_torl.policies.scripted.configuration_scripted", "policy config torl_scripted (sim twin scripted expert, for lerobot-eval)"),
    ("lerobot_torl.rl.deploy.configuration_torl", "policy config torl (deployable reference -> estimator -> gate -> refiner)"),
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
