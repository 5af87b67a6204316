#!/usr/bin/env bash
# Builds the firmware example for the Cortex-M4F and the Cortex-M0, runs both under QEMU, measures the
# constraint-model inference, and ends by printing one line per core:
#   m4: instructions_per_call=N inference_flash_bytes=N model_bytes=N stack_bytes=N violations=N
#   m0: instructions_per_call=N inference_flash_bytes=N model_bytes=N stack_bytes=N violations=N
# preceded by one line per core with the boot-time signature verification's cost:
#   m4: verify_instructions=N verify_code_bytes=N verify_stack_bytes=N corrupted_signature=refused
# Exits non-zero on any failure (missing tool, build, model load, a true-constraint violation, a
# measurement that cannot be made).
#
# Per core it runs QEMU three times on the same ELF:
#   1. the full run: boot check (signature, then every field) of both models, the measured calls, both
#      closed loops;
#   2. a boot with one bit of the obstacle model's signature flipped, which must be refused;
#   3. the measurement run (semihosting argument `measure`: boot check and measured calls only) with
#      `-singlestep -d exec,nochain`, whose trace gives the exact instruction count of every call of the
#      marked function `pucl_bench_is_feasible` (one `is_feasible` call on the Point-Obstacle model).
#
# Environment: PUCL_RUN_TIMEOUT (seconds per QEMU run, default 600), PUCL_KEEP_TRACE=1 keeps the traces,
# PUCL_ENFORCE_TARGETS=1 also fails when the M4 figures miss the targets of issue 5 (issue 15's, M4 <= 800
# and M0 <= 4,000 instructions per call, are reported in one line, not enforced),
# PUCL_CIRCLE_MODEL / PUCL_OBSTACLE_MODEL choose other model files (see build.rs).
set -euo pipefail

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
TARGET_DIR="$HERE/target"
OUT="$TARGET_DIR/run"
TIMEOUT="${PUCL_RUN_TIMEOUT:-600}"
MEASURED_FN="pucl_bench_is_feasible"
LOADER_FN="pucl_bench_from_bytes"
VERIFY_FN="pucl_bench_verify"

fail() {
    echo "run.sh: FAIL: $*" >&2
    exit 1
}

# --- tools -------------------------------------------------------------------------------------------
command -v cargo >/dev/null || fail "cargo not found"
command -v rustc >/dev/null || fail "rustc not found"
command -v qemu-system-arm >/dev/null ||
    fail "qemu-system-arm not found (install it with scripts/install-deps.sh or: apt-get install -y qemu-system-arm)"
if command -v rustup >/dev/null; then
    installed="$(rustup target list --installed)"
    for t in thumbv7em-none-eabihf thumbv6m-none-eabi; do
        grep -qx "$t" <<<"$installed" || fail "rustup target $t missing (run scripts/install-deps.sh or: rustup target add $t)"
    done
fi

mkdir -p "$OUT"
HOST="$(rustc -vV | sed -n 's/^host: //p')"
rustc --edition 2021 -O --target "$HOST" "$HERE/tools/measure.rs" -o "$OUT/measure" ||
    fail "cannot build tools/measure.rs"
MEASURE="$OUT/measure"

# value KEY FILE: the value of the first `KEY=value` token in FILE.
value() {
    local v
    v="$(grep -o "\\b$1=[^ ]*" "$2" | head -n 1 | cut -d= -f2-)"
    [ -n "$v" ] || fail "no '$1=' in $2"
    printf '%s' "$v"
}

# run_qemu CPU MACHINE ELF LOG MODE [extra qemu args...]: runs the firmware, output to LOG; returns QEMU's status.
run_qemu() {
    local cpu="$1" machine="$2" elf="$3" log="$4" mode="$5"
    shift 5
    local status=0
    timeout --foreground -k 10 "$TIMEOUT" qemu-system-arm -cpu "$cpu" -machine "$machine" -nographic \
        -monitor none -serial none \
        -semihosting-config "enable=on,target=native,arg=pucl-firmware,arg=$mode" \
        "$@" -kernel "$elf" >"$log" 2>&1 </dev/null || status=$?
    return "$status"
}

declare -A SUMMARY VERIFY
for core in m4 m0; do
    case "$core" in
        m4) target=thumbv7em-none-eabihf cpu=cortex-m4 machine=mps2-an386 ;;
        m0) target=thumbv6m-none-eabi cpu=cortex-m0 machine=lm3s6965evb ;;
    esac
    echo "=== $core: $target on QEMU $machine (-cpu $cpu) ==="
    (cd "$HERE" && cargo build --release --target "$target" --target-dir "$TARGET_DIR") ||
        fail "$core: firmware build failed"
    elf="$TARGET_DIR/$target/release/pucl-firmware-example"
    [ -f "$elf" ] || fail "$core: $elf not built"

    log="$OUT/$core-run.log"
    status=0
    run_qemu "$cpu" "$machine" "$elf" "$log" run || status=$?
    sed "s/^/  $core | /" "$log"
    [ "$status" -eq 0 ] || fail "$core: firmware run exited with status $status (log: $log)"
    grep -q '^RESULT ok' "$log" || fail "$core: firmware did not report 'RESULT ok' (log: $log)"

    # Boot with one bit of the obstacle model's signature flipped: the firmware must refuse the model
    # (a signature error, exit status 1) and run nothing.
    clog="$OUT/$core-corrupt.log"
    status=0
    run_qemu "$cpu" "$machine" "$elf" "$clog" corrupt-signature || status=$?
    sed "s/^/  $core | corrupt-signature | /" "$clog"
    [ "$status" -ne 0 ] || fail "$core: the firmware booted with a corrupted signature (exit status 0; log: $clog)"
    grep -q '^FAIL: model obstacle .* does not verify: signature check failed' "$clog" ||
        fail "$core: no signature refusal in the corrupt-signature boot (log: $clog)"
    ! grep -qE '^(BENCH|LOOP|MODEL obstacle) ' "$clog" || fail "$core: the corrupt-signature boot used the model (log: $clog)"
    echo "  $core | corrupted signature: refused, exit status $status"

    # The trace goes through a FIFO into the counter (no trace file: the signature verifications make
    # it tens of millions of lines on the M0). PUCL_KEEP_TRACE=1 writes it to a file instead.
    mlog="$OUT/$core-measure.log"
    calls="$OUT/$core-calls.txt"
    loader="$OUT/$core-loader.txt"
    verifier="$OUT/$core-verify.txt"
    trace="$OUT/$core-trace.fifo"
    rm -f "$trace"
    if [ "${PUCL_KEEP_TRACE:-0}" = 1 ]; then trace="$OUT/$core-trace.log"; else mkfifo "$trace"; fi
    counter_status=0
    if [ "${PUCL_KEEP_TRACE:-0}" != 1 ]; then
        "$MEASURE" calls "$elf" "$trace" "$MEASURED_FN=$calls" "$LOADER_FN=$loader" "$VERIFY_FN=$verifier" &
        counter=$!
    fi
    status=0
    run_qemu "$cpu" "$machine" "$elf" "$mlog" measure -singlestep -d exec,nochain -D "$trace" || status=$?
    if [ "${PUCL_KEEP_TRACE:-0}" != 1 ]; then
        wait "$counter" || counter_status=$?
        rm -f "$trace"
    else
        "$MEASURE" calls "$elf" "$trace" "$MEASURED_FN=$calls" "$LOADER_FN=$loader" "$VERIFY_FN=$verifier" ||
            counter_status=$?
    fi
    [ "$status" -eq 0 ] || fail "$core: measurement run exited with status $status (log: $mlog)"
    grep -q '^RESULT ok' "$mlog" || fail "$core: measurement run did not report 'RESULT ok' (log: $mlog)"
    [ "$counter_status" -eq 0 ] || fail "$core: instruction count failed"
    sizes="$OUT/$core-sizes.txt"
    "$MEASURE" sizes "$elf" >"$sizes" || fail "$core: ELF size measurement failed"

    expected_calls="$(value bench_calls "$mlog")"
    traced_calls="$(value calls "$calls")"
    [ "$traced_calls" = "$expected_calls" ] ||
        fail "$core: the trace has $traced_calls calls of $MEASURED_FN, the firmware made $expected_calls"
    instr="$(value instructions_max "$calls")"
    instr_min="$(value instructions_min "$calls")"
    instr_mean="$(value instructions_mean "$calls")"
    code_bytes="$(value inference_flash_bytes "$calls")"
    flash="$(value flash_bytes "$sizes")"
    ram="$(value static_ram_bytes "$sizes")"
    allocators="$(value allocator_symbols "$sizes")"
    model_bytes="$(value obstacle_model_bytes "$log")"
    stack_bytes="$(value bench_stack_bytes "$log")"
    peak_stack="$(value peak_stack_bytes "$log")"
    violations="$(value violations "$log")"
    [ "$allocators" = 0 ] || fail "$core: the ELF links a heap allocator"

    echo "  $core | instructions per is_feasible call: max $instr, min $instr_min, mean $instr_mean over $expected_calls states"
    echo "  $core | code executed by the calls ($code_bytes B):"
    grep '^function ' "$calls" | sed "s/^/  $core |   /"
    loader_each="$(value instructions_each "$loader")"
    loader_bytes="$(value inference_flash_bytes "$loader")"
    echo "  $core | from_bytes (circle, obstacle model): $loader_each instructions; code executed by it: $loader_bytes B"
    verify_each="$(value instructions_each "$verifier")"
    verify_instr="$(value instructions_max "$verifier")"
    verify_bytes="$(value inference_flash_bytes "$verifier")"
    verify_calls="$(value calls "$verifier")"
    [ "$verify_calls" = 2 ] || fail "$core: the trace has $verify_calls signature verifications, the firmware made 2"
    verify_stack="$(value obstacle_verify_stack_bytes "$log")"
    echo "  $core | signature verification (circle 262 B, obstacle signed file): $verify_each instructions; code executed by it: $verify_bytes B; stack $verify_stack B"
    echo "  $core | ELF: flash $flash B, static RAM $ram B, no heap; peak stack of the whole firmware $peak_stack B"
    echo "  $core | sections: $(grep '^section_' "$sizes" | tr '\n' ' ')"
    SUMMARY[$core]="$core: instructions_per_call=$instr inference_flash_bytes=$code_bytes model_bytes=$model_bytes stack_bytes=$stack_bytes violations=$violations"
    VERIFY[$core]="$core: verify_instructions=$verify_instr verify_code_bytes=$verify_bytes verify_stack_bytes=$verify_stack corrupted_signature=refused"
    [ "$core" != m4 ] || { m4_instr=$instr; m4_flash=$code_bytes; m4_model=$model_bytes; m4_stack=$stack_bytes; }
    [ "$core" != m0 ] || m0_instr=$instr
done

misses=""
[ "$m4_instr" -le 1000 ] || misses+=" instructions_per_call=$m4_instr>1000"
[ $((m4_flash + m4_model)) -le 2048 ] || misses+=" inference_flash+model=$((m4_flash + m4_model))>2048"
[ "$m4_stack" -le 256 ] || misses+=" stack_bytes=$m4_stack>256"
if [ -n "$misses" ]; then
    echo "M4 targets missed:$misses"
    [ "${PUCL_ENFORCE_TARGETS:-0}" != 1 ] || fail "M4 targets missed:$misses"
else
    echo "M4 targets met (<= 1000 instructions/call, inference code + model <= 2048 B flash, <= 256 B stack, no heap)"
fi
# Issue 15's speed targets, reported (not enforced): M4 <= 800 and M0 <= 4,000 instructions per call.
verdict() { if [ "$1" -le "$2" ]; then echo "met"; else echo "missed"; fi; }
echo "issue 15 targets: m4 instructions_per_call=$m4_instr (<= 800: $(verdict "$m4_instr" 800)), m0 instructions_per_call=$m0_instr (<= 4000: $(verdict "$m0_instr" 4000))"
echo "signature verification at boot (pucl_core::signed::verify, Ed25519; reported apart from inference):"
echo "${VERIFY[m4]}"
echo "${VERIFY[m0]}"
echo "${SUMMARY[m4]}"
echo "${SUMMARY[m0]}"
