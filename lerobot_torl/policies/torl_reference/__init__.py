"""``torl_reference``: the TORL-VLA Stage I reference policy. Importing this package registers the config only."""

from .configuration_torl_reference import TorlReferenceConfig

__all__ = ["TorlReferenceConfig"]
