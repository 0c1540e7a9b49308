#!/usr/bin/env bash
# The project's test command: hermetic and offline (every cache in a temp dir, no Hub access).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/bootstrap.sh"
scratch="$(mktemp -d -t torl-tests-XXXXXX)"
trap 'rm -rf "$scratch"' EXIT
# TMPDIR too: LeRobot's config loaders write NamedTemporaryFile(delete=False) copies that nothing removes.
mkdir -p "$scratch/tmp"
export TMPDIR="$scratch/tmp" HF_HOME="$scratch/hf" HF_LEROBOT_HOME="$scratch/lerobot" XDG_CACHE_HOME="$scratch/cache" \
       HF_LEROBOT_CALIBRATION="$scratch/calibration" MPLCONFIGDIR="$scratch/mpl" \
       HF_HUB_OFFLINE=1 HF_DATASETS_OFFLINE=1 TRANSFORMERS_OFFLINE=1 MUJOCO_GL=egl \
       PYOPENGL_PLATFORM=egl WANDB_MODE=disabled TOKENIZERS_PARALLELISM=false
# OpenMP's default spin-wait slows a multi-threaded torch process ~15x when the other core is busy (docs/online.md).
export OMP_WAIT_POLICY="${OMP_WAIT_POLICY:-PASSIVE}"
cd "$root"
# Lint and format check first (pyproject's [tool.ruff]: LeRobot's line length and rule selection), so a style slip
# fails in seconds instead of after the suite; `.venv/bin/ruff format .` and `ruff check --fix .` repair most.
"$root/.venv/bin/ruff" check --quiet "$root"
"$root/.venv/bin/ruff" format --check --quiet "$root"
# not exec: the EXIT trap must outlive pytest to remove the scratch dir
"$root/.venv/bin/python" -m pytest --durations=15 "$@"
