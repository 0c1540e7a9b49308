"""Config of the deployable ``torl`` policy. Light on purpose (LeRobot imports it at plugin discovery).

The checkpoint *references* its parts by path (the frozen reference can be several GB): a
``torl_reference`` checkpoint, its token encoder, an optional stage estimator and one refiner checkpoint
per refined stage. Without an estimator every chunk takes ``fixed_route`` (a refined stage or ``base``).
A relative part path is relative to the policy directory, so a policy shipped with its parts beside it
(``torl-deploy --bundle=true``, e.g. under ``models/``) loads from any clone or Hub download.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

from lerobot.configs import PreTrainedConfig

from lerobot_torl.config_errors import ConfigError, check_multiple
from lerobot_torl.policies.inference_only import InferenceOnlyConfig


@PreTrainedConfig.register_subclass("torl")
@dataclass
class TorlConfig(InferenceOnlyConfig):
    reference_path: str = ""  # torl_reference checkpoint directory (policy + processors)
    token_encoder_path: str | None = (
        None  # frozen z_vla token encoder (required when a refiner or estimator uses z_vla)
    )
    estimator_path: str | None = None  # stage estimator directory (torl-stage train); None -> fixed_route
    refiners: dict[str, str] = field(
        default_factory=dict
    )  # stage -> refiner checkpoint directory (torl-online)
    fixed_route: str = "base"  # route of every chunk when there is no estimator
    task_description: str = ""  # language instruction given to the reference when the batch carries none
    chunk_steps: int = 10  # K executed steps per reference query [paper]
    # Steps of one reference chunk the base route executes before it adopts a new one (a multiple of
    # chunk_steps; the reference is still queried every K steps for the estimator). None = chunk_steps [paper].
    # [decision] 50 for a reference that needs its whole chunk (cup_torl; docs/online.md).
    base_chunk_steps: int | None = None
    device: str | None = "cpu"
    push_to_hub: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        check_multiple(
            "--policy.base_chunk_steps", self.base_chunk_steps, self.chunk_steps, "--policy.chunk_steps"
        )
        if self.fixed_route != "base" and self.fixed_route not in self.refiners:
            raise ConfigError(
                f"--policy.fixed_route={self.fixed_route!r} has no refiner; refiners: {sorted(self.refiners)}"
            )

    def validate_features(self) -> None:
        pass

    def with_parts_resolved(self, policy_dir: str | Path) -> "TorlConfig":
        """A copy whose relative part paths are made absolute against ``policy_dir`` (absolute ones stay)."""

        def resolve(path: str | None) -> str | None:
            if not path or Path(path).is_absolute():
                return path
            return str((Path(policy_dir) / path).resolve())

        return dataclasses.replace(
            self,
            reference_path=resolve(self.reference_path),
            token_encoder_path=resolve(self.token_encoder_path),
            estimator_path=resolve(self.estimator_path),
            refiners={stage: resolve(path) for stage, path in self.refiners.items()},
        )
