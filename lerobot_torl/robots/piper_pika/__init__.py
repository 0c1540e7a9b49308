"""AgileX Piper arm + Pika gripper + fingertip pads as one robot (``--robot.type=piper_pika``).

``driver`` (lerobot-free) does the work; ``config_piper_pika`` / ``piper_pika`` are the LeRobot glue,
named so LeRobot's device lookup finds ``PiperPika`` from ``PiperPikaConfig``. Importing this package
does not import LeRobot.
"""
