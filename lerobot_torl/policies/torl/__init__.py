"""``torl``: the deployable combined policy (frozen reference -> stage estimator -> route gate -> refiner or
base, K-step receding horizon). Importing this package registers the config only."""

from .configuration_torl import TorlConfig

__all__ = ["TorlConfig"]
