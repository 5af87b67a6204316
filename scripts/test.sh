#!/usr/bin/env bash
# The whole test suite, as README.md's second command: installs what the tests need (scripts/install-deps.sh:
# libmujoco-dev, qemu-system-arm, the Cortex-M targets, on x86-64 the AArch64 cross tools), then runs
# every test, Ant-Wall and the firmware under QEMU included, and on an x86-64 machine pucl-core's tests
# once more built for AArch64 and run under QEMU user-mode emulation (its NEON lanes: the same verdicts
# on both host architectures; emulated, so nothing is timed). On a machine without apt, install those by
# hand and run the cargo lines below.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
cargo test --workspace --features pucl-trainer/mujoco "$@"
# (Not when arguments select tests of the workspace run: they may name targets pucl-core lacks.)
if [ "$(uname -m)" = x86_64 ] && [ $# -eq 0 ]; then
    CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc \
    CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER="qemu-aarch64 -L /usr/aarch64-linux-gnu" \
        cargo test -p pucl-core --release --target aarch64-unknown-linux-gnu
fi
