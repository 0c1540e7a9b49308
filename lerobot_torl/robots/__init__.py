"""The real rig: ``piper_pika`` (Piper arm + Pika gripper + fingertip pads), vendor-neutral tactile
sensing (``tactile/``), human-takeover teleoperation (``teleop/``) and ``torl-record`` (``record.py``). The rig as
the online loop's chunk env is ``lerobot_torl.rl.online.robot_env`` (Stage II's side of it). See docs/hardware.md."""
