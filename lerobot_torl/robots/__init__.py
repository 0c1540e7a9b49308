"""The real rig: ``piper_pika`` (Piper arm + Pika gripper + fingertip pads), vendor-neutral tactile
sensing (``tactile/``), human-takeover teleoperation (``teleop/``), ``torl-record`` (``record.py``) and the
robot as the online loop's chunk env (``chunk_env.py``). See docs/hardware.md."""
