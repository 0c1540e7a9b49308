#!/usr/bin/env bash
# The README's main job: the TORL-VLA pipeline end to end on the MuJoCo sim twin (offline, CPU).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/bootstrap.sh"
cd "$root"
export MUJOCO_GL=egl PYOPENGL_PLATFORM=egl HF_HUB_OFFLINE=1 WANDB_MODE=disabled TOKENIZERS_PARALLELISM=false
exec "$root/.venv/bin/python" -m lerobot_torl.demo "$@"
