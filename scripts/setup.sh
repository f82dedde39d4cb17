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
    # Another apt (unattended upgrades on a fresh machine) may hold the lock: wait for it (up to 120 s a
    # try, APT_LOCK_TIMEOUT), try three times, then say what to run by hand.
    LOCK_TIMEOUT="${APT_LOCK_TIMEOUT:-120}"
    apt_retry() {
        local try
        for try in 1 2 3; do
            if $SUDO env DEBIAN_FRONTEND=noninteractive apt-get -o DPkg::Lock::Timeout="$LOCK_TIMEOUT" "$@"; then
                return 0
            fi
            if [ "$try" -lt 3 ]; then
                echo "apt-get $1 failed (try $try of 3; another apt may hold the lock): retrying in 10 s" >&2
                sleep 10
            fi
        done
        return 1
    }
    if ! apt_retry update -qq || ! apt_retry install -y -qq libusb-1.0-0; then
        echo "error: could not install libusb-1.0-0 with apt-get (is another apt or unattended-upgrade running?)." >&2
        echo "Run by hand, then run this script again:  sudo apt-get update && sudo apt-get install -y libusb-1.0-0" >&2
        exit 1
    fi
fi

if [ ! -x "$VENV/bin/python" ]; then
    "$PYTHON" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install --quiet --upgrade pip
"$VENV/bin/python" -m pip install --quiet -e ".[test]"
"$VENV/bin/fieldsize" --version
echo "set-up done: run '$VENV/bin/fieldsize survey' for the sample survey, '$VENV/bin/python -m pytest' for the tests"
