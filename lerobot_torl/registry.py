"""Every module whose import registers something with LeRobot's registries, in one list.

``lerobot_policy_torl`` imports these when LeRobot loads plugins; ``torl-doctor`` imports each one and
reports what got registered and why anything did not (LeRobot itself swallows plugin import errors).
Each module here must be light: config dataclasses and registry decorators, no torch model code.

Two of them build on ``lerobot.policies`` (``TorlReferenceConfig`` subclasses ``PI05Config``). Importing
anything under ``lerobot.policies`` runs its ``__init__``, which imports every built-in LeRobot policy
(about 900 modules, ~1 s). CLIs that never touch a policy (``lerobot-teleoperate``, ``lerobot-replay``,
``lerobot-calibrate``) would pay that for our plugin alone, so those modules register the moment
``lerobot.policies`` is imported by anyone — at once when it already is (``lerobot-train``, ``-eval``,
``-record`` import it before they load plugins), otherwise from a one-shot post-import hook.
"""

from __future__ import annotations

import importlib
import importlib.abc
import logging
import sys
import traceback
from dataclasses import dataclass

logger = logging.getLogger(__name__)

# (module, what it registers) — keep this list the single source of truth.
REGISTRATION_MODULES: tuple[tuple[str, str], ...] = (
    (
        "lerobot_torl.data.processor_steps",
        "processor step torl_wrench_windows (wrench history + future residual targets)",
    ),
    (
        "lerobot_torl.policies.torl_reference.configuration_torl_reference",
        "policy config torl_reference (Stage I reference model)",
    ),
    (
        "lerobot_torl.policies.torl_reference.processor_torl_reference",
        "processor step torl_tokenizer_processor (pi0.5 tokenizer or the shipped offline one)",
    ),
    (
        "lerobot_torl.robots.piper_pika.config_piper_pika",
        "robot piper_pika (Piper arm + Pika gripper + fingertip pads)",
    ),
    (
        "lerobot_torl.robots.teleop.config_piper_pika_teleop",
        "teleoperator piper_pika_teleop (leader + takeover toggle)",
    ),
    (
        "lerobot_torl.robots.fake_rig.config_fake_rig",
        "robot piper_pika_fake_rig + teleoperator piper_pika_teleop_fake_rig (no-hardware dry run)",
    ),
    (
        "lerobot_torl.envs.configuration_latchbox",
        "env torl_latchbox (MuJoCo latch-box sim twin: coffee_cup, latch, egg, full_task)",
    ),
    (
        "lerobot_torl.policies.scripted.configuration_scripted",
        "policy config torl_scripted (sim twin scripted expert, for lerobot-eval)",
    ),
    (
        "lerobot_torl.policies.torl.configuration_torl",
        "policy config torl (deployable reference -> estimator -> gate -> refiner)",
    ),
)

# The modules above that import ``lerobot.policies`` (see the module docstring).
NEEDS_LEROBOT_POLICIES: frozenset[str] = frozenset(
    {
        "lerobot_torl.policies.torl_reference.configuration_torl_reference",
        "lerobot_torl.policies.torl_reference.processor_torl_reference",
    }
)
LEROBOT_POLICIES = "lerobot.policies"


@dataclass
class RegistrationResult:
    module: str
    what: str
    ok: bool
    error: str | None = None
    deferred: bool = False  # waits for ``lerobot.policies`` to be imported (see the module docstring)


def _register(module: str, what: str, raise_errors: bool) -> RegistrationResult:
    try:
        importlib.import_module(module)
        return RegistrationResult(module, what, True)
    except Exception as exc:  # noqa: BLE001 - reported, and re-raised on request
        if raise_errors:
            raise
        logger.warning("lerobot_torl: could not register %s (%s): %s", module, what, exc)
        return RegistrationResult(module, what, False, "".join(traceback.format_exception_only(exc)).strip())


def register_all(raise_errors: bool = False, defer_policy_modules: bool = False) -> list[RegistrationResult]:
    """Import every registration module. With ``defer_policy_modules`` (the plugin entry point), the ones in
    ``NEEDS_LEROBOT_POLICIES`` wait for ``lerobot.policies`` unless it is already imported."""
    defer = defer_policy_modules and LEROBOT_POLICIES not in sys.modules
    results = []
    deferred = []
    for module, what in REGISTRATION_MODULES:
        if defer and module in NEEDS_LEROBOT_POLICIES:
            deferred.append((module, what))
            results.append(RegistrationResult(module, what, True, deferred=True))
        else:
            results.append(_register(module, what, raise_errors))
    if deferred:
        _run_after_import(LEROBOT_POLICIES, lambda: [_register(m, w, False) for m, w in deferred])
    return results


class _AfterImportHook(importlib.abc.MetaPathFinder):
    """Runs ``callback`` once, right after the module ``target`` has finished executing.

    It finds the real spec with the other finders and wraps only that spec's loader instance, so the
    module keeps its ordinary loader (resources, reloads and tracebacks are unaffected)."""

    def __init__(self, target: str, callback) -> None:
        self.target = target
        self.callback = callback

    def find_spec(self, fullname, path, target=None):
        if fullname != self.target:
            return None
        sys.meta_path.remove(self)  # one shot, and keeps the search below from finding this hook again
        spec = None
        for finder in sys.meta_path:
            find_spec = getattr(finder, "find_spec", None)
            spec = find_spec(fullname, path, target) if find_spec else None
            if spec is not None:
                break
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        exec_module = spec.loader.exec_module
        callback = self.callback

        def exec_module_then_register(module):
            exec_module(module)
            callback()

        spec.loader.exec_module = exec_module_then_register
        return spec


def _run_after_import(target: str, callback) -> None:
    if any(isinstance(f, _AfterImportHook) and f.target == target for f in sys.meta_path):
        return
    sys.meta_path.insert(0, _AfterImportHook(target, callback))
