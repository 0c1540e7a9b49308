"""LeRobot plugin entry: LeRobot imports this package because the distribution is named
``lerobot_policy_torl``. Importing it registers every lerobot_torl policy, env, robot, teleoperator
and processor step with LeRobot's registries (cheaply: configs only, no model code; the policy configs
that build on ``lerobot.policies`` register when that package is imported, see ``lerobot_torl.registry``).
Run ``torl-doctor`` to see what was registered and why anything was not.
"""

import os

# LeRobot's CLIs (lerobot-record with our robot, lerobot-edit-dataset) encode AV1 with SVT-AV1, which prints ~70
# info lines per video file; 1 keeps its errors. Set before any encoder starts; an explicit SVT_LOG wins.
os.environ.setdefault("SVT_LOG", "1")

from lerobot_torl.registry import register_all  # noqa: E402

REGISTRATION_RESULTS = register_all(defer_policy_modules=True)
