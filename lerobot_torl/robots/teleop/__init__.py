"""Human takeover teleoperation (``--teleop.type=piper_pika_teleop``): leader device + takeover toggle.

``intervention``/``inputs``/``leaders`` are lerobot-free; ``config_piper_pika_teleop`` and
``piper_pika_teleop`` are the LeRobot glue.
"""
