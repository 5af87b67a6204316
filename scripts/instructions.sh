#!/usr/bin/env bash
# Instructions per verdict on the host architectures, counted under QEMU user-mode emulation with a
# plugin of our own (benchmarks/qemu_insn.c): the shipped models' int8 verdict through HostModel (one
# state; batch of 4,096, per state) and through ConstraintModel (one state) on AArch64 (NEON lanes)
# and on x86-64 with SSE2 only (-cpu Nehalem) and with AVX2 (-cpu max; QEMU 7.2 emulates no
# AVX-512). Counts, not times: exact and repeatable, but an emulator says nothing about cycles.
# Needs qemu-user, gcc, gcc-aarch64-linux-gnu and the aarch64-unknown-linux-gnu target
# (scripts/install-deps.sh installs them on x86-64).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=target/instructions
mkdir -p "$OUT"
gcc -shared -fPIC -O2 -o "$OUT/libqemu_insn.so" benchmarks/qemu_insn.c
CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc \
    cargo build -q --release -p pucl-core --example count_calls --target aarch64-unknown-linux-gnu
cargo build -q --release -p pucl-core --example count_calls --target x86_64-unknown-linux-gnu
count() { # command...: the instruction count the plugin prints
    "$@" 2>&1 >/dev/null | sed -n 's/^insns=//p'
}
per_call() { # label, qemu prefix (quoted), binary, model, mode, N, calls per N
    local zero full
    zero="$(count $2 -plugin "$OUT/libqemu_insn.so" "$3" "$4" "$5" 0)"
    full="$(count $2 -plugin "$OUT/libqemu_insn.so" "$3" "$4" "$5" "$6")"
    awk -v z="$zero" -v f="$full" -v n="$6" -v k="$7" -v l="$1" -v m="$4" -v d="$5" \
        'BEGIN { printf "%s %s %s: %.1f instructions per %s\n", l, m, d, (f - z) / (n * k), (d == "batch" ? "state" : "call") }'
}
A64=target/aarch64-unknown-linux-gnu/release/examples/count_calls
X64=target/x86_64-unknown-linux-gnu/release/examples/count_calls
for model in pc po; do
    per_call aarch64 "qemu-aarch64 -L /usr/aarch64-linux-gnu" "$A64" "$model" one 100000 1
    per_call aarch64 "qemu-aarch64 -L /usr/aarch64-linux-gnu" "$A64" "$model" core 100000 1
    per_call aarch64 "qemu-aarch64 -L /usr/aarch64-linux-gnu" "$A64" "$model" batch 20 4096
    per_call x86-64-sse2 "qemu-x86_64 -cpu Nehalem" "$X64" "$model" one 100000 1
    per_call x86-64-sse2 "qemu-x86_64 -cpu Nehalem" "$X64" "$model" batch 20 4096
    per_call x86-64-avx2 "qemu-x86_64 -cpu max" "$X64" "$model" one 100000 1
    per_call x86-64-avx2 "qemu-x86_64 -cpu max" "$X64" "$model" batch 20 4096
done
