"""A fake Piper + Pika rig that ships with the package, for rehearsing the recording workflow before the rig
arrives: ``--robot.type=piper_pika_fake_rig --teleop.type=piper_pika_teleop_fake_rig`` (docs/hardware.md,
"No hardware yet: a dry run").

Everything real runs: the Piper driver over python-can (a virtual bus, in this process), the Pika driver over
a pseudo-terminal, LeRobot's camera and teleoperator interfaces, the recorder. Only the devices are fakes: a
follower and a leader Piper (the leader sways slowly by itself, as if someone moved it), a Pika gripper, two
constant-load tactile pads and gradient cameras. Nothing it records is robot data: its datasets say
``robot_type: piper_pika_fake_rig``.

The device classes load lazily: LeRobot's plugin loader imports the config module (light), and
``make_device_from_device_class`` looks ``PiperPikaFakeRig`` / ``PiperPikaTeleopFakeRig`` / ``FakeCamera`` up
here only when a run asks for them (they need python-can and pyserial, the ``[hardware]`` extra).
"""

_LAZY = {
    "PiperPikaFakeRig": "rig",
    "PiperPikaTeleopFakeRig": "rig",
    "FakeCamera": "camera",
    "FakeCameraConfig": "camera",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
