#!/usr/bin/env bash
# Installs what the firmware example (firmware-example/run.sh, tests/tests/firmware.rs) needs and a fresh
# Debian 12 machine lacks: QEMU for Arm system emulation and the two Cortex-M rustup targets.
# Idempotent: each step is skipped when its result is already there.
set -euo pipefail

SUDO=""
if [ "$(id -u)" -ne 0 ] && command -v sudo >/dev/null 2>&1; then SUDO="sudo"; fi

if ! command -v qemu-system-arm >/dev/null 2>&1; then
    echo "firmware-deps: installing qemu-system-arm"
    $SUDO apt-get update
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y --no-install-recommends qemu-system-arm
else
    echo "firmware-deps: qemu-system-arm present ($(qemu-system-arm --version | head -n 1))"
fi

installed_targets="$(rustup target list --installed)"
for target in thumbv7em-none-eabihf thumbv6m-none-eabi; do
    if ! grep -qx "$target" <<<"$installed_targets"; then
        echo "firmware-deps: adding rustup target $target"
        rustup target add "$target"
    else
        echo "firmware-deps: rustup target $target present"
    fi
done
