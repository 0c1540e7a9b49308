"""``torl_scripted``: the latch-box scripted expert as a LeRobot policy (for ``lerobot-eval`` on the sim twin).

Importing this package registers the config only; the policy class lives in ``modeling_scripted``.
"""

from .configuration_scripted import TorlScriptedConfig

__all__ = ["TorlScriptedConfig"]
