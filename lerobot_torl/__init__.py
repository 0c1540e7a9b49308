"""lerobot_torl: TORL-VLA (tactile-guided online RL for contact-rich manipulation) as a LeRobot plugin.

Rooms: ``data/`` (dataset schema, wrench processing), ``policies/`` (Stage I reference, deployable
combined policy), ``rl/`` (Stage II), ``envs/`` (MuJoCo sim twin), ``robots/`` (Piper + Pika + tactile).
Importing this package is cheap: nothing here imports torch or lerobot at module level.
"""

__version__ = "0.1.0"
