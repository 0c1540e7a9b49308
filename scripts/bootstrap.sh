#!/usr/bin/env bash
# Creates .venv/ at the repository root with a Python >= 3.12 and installs the package (editable, test extras).
# Idempotent: re-installs only when pyproject.toml changed since the last successful install.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${TORL_VENV:-$root/.venv}"
stamp="$venv/.torl-installed"

python_ok() { "$1" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 12) else 1)' >/dev/null 2>&1; }

find_python() {
    local candidate
    for candidate in python3.12 python3.13; do
        if command -v "$candidate" >/dev/null 2>&1 && python_ok "$candidate"; then
            command -v "$candidate"; return 0
        fi
    done
    local pyenv_root="${PYENV_ROOT:-$HOME/.pyenv}"
    # TORL_SYSTEM_PYTHONS: the fixed install paths looked at last (a test empties it to see the failure message).
    local system_pythons="${TORL_SYSTEM_PYTHONS-/usr/bin/python3.12 /usr/bin/python3.13 /usr/local/bin/python3.12 /usr/local/bin/python3.13}"
    # shellcheck disable=SC2086 - the list is split on spaces on purpose
    for candidate in "$pyenv_root"/versions/3.12*/bin/python3 "$pyenv_root"/versions/3.13*/bin/python3 $system_pythons; do
        if [ -x "$candidate" ] && python_ok "$candidate"; then
            echo "$candidate"; return 0
        fi
    done
    return 1
}

# LeRobot decodes dataset videos with torchcodec, which needs FFmpeg's shared libraries (LeRobot's install guide
# has an "install ffmpeg" step). Without them every dataset load prints a ~100-line traceback and falls back to PyAV.
# As root with apt this installs the newest libav* packages the distribution has (Debian 12: FFmpeg 5.1; torchcodec
# supports 4-8); otherwise, or when that did not help, it prints one line saying what to install.
ffmpeg_libs() {
    local python="$1" libs="" lib
    "$python" -c "import torchcodec.decoders" >/dev/null 2>&1 && return 0
    local hint="install FFmpeg's shared libraries (Debian/Ubuntu: 'sudo apt-get install ffmpeg'; conda: 'conda install -c conda-forge \"ffmpeg<8\"'), then rerun; until then LeRobot decodes videos with PyAV, slower, after a long torchcodec traceback"
    if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null 2>&1; then
        echo "bootstrap: torchcodec cannot load FFmpeg: $hint" >&2
        return 0
    fi
    apt-get update -qq >/dev/null 2>&1 || true
    for lib in libavcodec libavformat libavutil libavfilter libavdevice libswscale libswresample; do
        libs="$libs $(apt-cache pkgnames "$lib" 2>/dev/null | grep -E "^$lib[0-9]+$" | sort -V | tail -1)"
    done
    if [ -z "${libs// /}" ]; then
        echo "bootstrap: torchcodec cannot load FFmpeg and apt knows no libavcodec package: $hint" >&2
        return 0
    fi
    echo "bootstrap: installing FFmpeg shared libraries for torchcodec:$libs"
    if ! DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $libs >/dev/null 2>&1; then
        echo "bootstrap: 'apt-get install$libs' failed: $hint" >&2
    elif ! "$python" -c "import torchcodec.decoders" >/dev/null 2>&1; then
        echo "bootstrap: torchcodec still cannot load FFmpeg after installing$libs (it supports FFmpeg 4-8): $hint" >&2
    fi
    return 0
}

if [ "${1:-}" = "--check-ffmpeg" ]; then
    ffmpeg_libs "$venv/bin/python"
    exit 0
fi

if [ "${1:-}" = "--find-python" ]; then
    find_python || { echo "bootstrap: no Python >= 3.12 found" >&2; exit 1; }
    exit 0
fi

if [ -x "$venv/bin/python" ] && ! python_ok "$venv/bin/python"; then
    echo "bootstrap: $venv has Python < 3.12; recreating it" >&2
    rm -rf "$venv"
fi
if [ ! -x "$venv/bin/python" ]; then
    if ! py="$(find_python)"; then
        echo "bootstrap: no Python >= 3.12 found (looked for python3.13/python3.12 on PATH, in \$PYENV_ROOT/versions and /usr/bin)." >&2
        echo "bootstrap: lerobot 0.6.1 needs Python >= 3.12; install one (e.g. 'pyenv install 3.12' or 'apt-get install python3.12-venv') and rerun." >&2
        exit 1
    fi
    echo "bootstrap: creating .venv with $py ($("$py" --version 2>&1))"
    "$py" -m venv "$venv"
fi

want="$(sha256sum "$root/pyproject.toml" | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
    echo "bootstrap: installing lerobot_policy_torl (editable, [test]) into .venv — the first time pulls torch (~6 GB)"
    "$venv/bin/python" -m pip install --quiet --upgrade pip
    "$venv/bin/python" -m pip install --quiet -e "$root[test]"
    echo "$want" > "$stamp"
fi

ffmpeg_libs "$venv/bin/python"
