"""Test-only LeRobot plugin: makes a *separate* recorder process (the real ``lerobot-record`` or
``torl-record`` console script) talk to fakes at the transport boundary.

Loaded with ``--robot.discover_packages_path=tests.robots.torl_fake_rig`` and the repository root on
PYTHONPATH (so ``tests`` imports as the repository's test package, and the fakes under the same
``tests.robots.*`` names as in the test process). The python-can virtual bus only exists inside one
process, so this starts the fake follower Piper and the fake leader Piper in the recorder's process on the
channels named by ``TORL_FAKE_ARM`` and ``TORL_FAKE_LEADER``; the fake Pika (a pty) lives in the test
process. Also registers ``fake_camera``.
"""

import atexit
import os

from tests.robots import fake_camera  # noqa: F401 - registers camera type fake_camera
from tests.robots.fake_piper import FakePiper

ARM = FakePiper(os.environ["TORL_FAKE_ARM"], initial_rad=(0.1, 0.5, -0.5, 0.0, 0.2, 0.0))
LEADER = FakePiper(
    os.environ["TORL_FAKE_LEADER"], initial_rad=(0.11, 0.51, -0.49, 0.0, 0.21, 0.0), leader=True
)


@atexit.register
def _close() -> None:
    ARM.close()
    LEADER.close()
