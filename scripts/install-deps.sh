#!/usr/bin/env bash
# Installs what the test suite needs and a fresh Debian 12 machine lacks: MuJoCo 2.2 (libmujoco-dev,
# for Ant-Wall: pucl-trainer's `mujoco` feature), QEMU for Arm system emulation (the firmware test),
# the two Cortex-M rustup targets, and rustfmt + clippy; on an x86-64 machine also the AArch64 target
# with its cross linker and QEMU user-mode emulation (pucl-core's tests run for AArch64 too). Uses
# sudo when not run as root.
# Idempotent: each step is skipped when its result is already there.
set -euo pipefail

SUDO=""
if [ "$(id -u)" -ne 0 ] && command -v sudo >/dev/null 2>&1; then SUDO="sudo"; fi

packages=()
command -v qemu-system-arm >/dev/null 2>&1 || packages+=(qemu-system-arm)
test -e /usr/include/mujoco/mujoco.h || packages+=(libmujoco-dev)
command -v cc >/dev/null 2>&1 || packages+=(gcc libc6-dev)
command -v python3 >/dev/null 2>&1 || packages+=(python3)
if [ "$(uname -m)" = x86_64 ]; then
    command -v qemu-aarch64 >/dev/null 2>&1 || packages+=(qemu-user)
    command -v aarch64-linux-gnu-gcc >/dev/null 2>&1 || packages+=(gcc-aarch64-linux-gnu libc6-dev-arm64-cross)
fi
if [ ${#packages[@]} -gt 0 ]; then
    echo "install-deps: installing ${packages[*]}"
    $SUDO apt-get update -q
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q --no-install-recommends "${packages[@]}"
else
    echo "install-deps: qemu-system-arm, libmujoco-dev, a C compiler (and the AArch64 cross tools) present"
fi

installed_targets="$(rustup target list --installed)"
targets=(thumbv7em-none-eabihf thumbv6m-none-eabi)
if [ "$(uname -m)" = x86_64 ]; then targets+=(aarch64-unknown-linux-gnu); fi
for target in "${targets[@]}"; do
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
