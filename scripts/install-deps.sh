#!/usr/bin/env bash
# Installs what the test suite needs and a fresh Debian 12 machine lacks: MuJoCo 2.2 (libmujoco-dev,
# for Ant-Wall: pucl-trainer's `mujoco` feature), QEMU for Arm system emulation (the firmware test),
# the two Cortex-M rustup targets, and rustfmt + clippy. Uses sudo when not run as root.
# Idempotent: each step is skipped when its result is already there.
set -euo pipefail

SUDO=""
if [ "$(id -u)" -ne 0 ] && command -v sudo >/dev/null 2>&1; then SUDO="sudo"; fi

packages=()
command -v qemu-system-arm >/dev/null 2>&1 || packages+=(qemu-system-arm)
test -e /usr/include/mujoco/mujoco.h || packages+=(libmujoco-dev)
command -v cc >/dev/null 2>&1 || packages+=(gcc libc6-dev)
command -v python3 >/dev/null 2>&1 || packages+=(python3)
if [ ${#packages[@]} -gt 0 ]; then
    echo "install-deps: installing ${packages[*]}"
    $SUDO apt-get update -q
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q --no-install-recommends "${packages[@]}"
else
    echo "install-deps: qemu-system-arm, libmujoco-dev and a C compiler present"
fi

installed_targets="$(rustup target list --installed)"
for target in thumbv7em-none-eabihf thumbv6m-none-eabi; do
    if ! grep -qx "$target" <<<"$installed_targets"; then
        echo "install-deps: adding rustup target $target"
        rustup target add "$target"
    fi
done
installed_components="$(rustup component list --installed)"
for component in rustfmt clippy; do
    if ! grep -q "^$component" <<<"$installed_components"; then
        echo "install-deps: adding rustup component $component"
        rustup component add "$component"
    fi
done
