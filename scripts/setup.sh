#!/usr/bin/env bash
# One-step set-up on a fresh Debian/Ubuntu machine: system library, virtual environment, the project.
#   bash scripts/setup.sh            # creates .venv in the repository root
#   VENV=/path/to/venv bash scripts/setup.sh
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${VENV:-.venv}"
PYTHON="${PYTHON:-python3}"

# pyrealsense2 needs libusb at import time, even for recordings.
if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
    echo "installing libusb-1.0-0 (needed by pyrealsense2)"
    SUDO=""
    if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq libusb-1.0-0
fi

if [ ! -x "$VENV/bin/python" ]; then
    "$PYTHON" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install --quiet --upgrade pip
"$VENV/bin/python" -m pip install --quiet -e ".[test]"
"$VENV/bin/fieldsize" --version
echo "set-up done: run '$VENV/bin/fieldsize survey' for the sample survey, '$VENV/bin/python -m pytest' for the tests"
