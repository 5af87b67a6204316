#!/usr/bin/env bash
# The whole test suite, as README.md's second command: installs what the tests need (scripts/install-deps.sh:
# libmujoco-dev, qemu-system-arm, the Cortex-M targets), then runs every test, Ant-Wall and the firmware
# under QEMU included. On a machine without apt, install those by hand and run the cargo line below.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
cargo test --workspace --features pucl-trainer/mujoco "$@"
