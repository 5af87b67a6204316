//! pucl firmware example: the constraint models in flash, checked every control cycle.
//!
//! At boot the firmware verifies both embedded, signed `.pucl` models — the Ed25519 signature against the
//! embedded public key (`pucl_core::signed::verify`), then every field (`ConstraintModel::from_bytes`),
//! i.e. `ConstraintModel::from_signed_bytes` in two measured steps — refuses to run if either fails, prints
//! their metadata, makes the measured `is_feasible` calls on the Point-Obstacle model (the larger one,
//! 2→16→16→1), then runs the two closed loops of [`loops`] and exits through semihosting: status 0 when
//! everything loaded and no loop violated the true constraint, 1 otherwise.
//!
//! With the semihosting argument `measure` it stops after the measured calls (`run.sh` traces that run
//! instruction by instruction). With `corrupt-signature` it boots with one bit of the Point-Obstacle
//! model's signature flipped (in a RAM copy of the embedded file) and must refuse it: `run.sh` checks that
//! this boot fails with a signature error and runs nothing. The same source builds for the Cortex-M4F (`thumbv7em-none-eabihf`,
//! QEMU `mps2-an386`) and the Cortex-M0 (`thumbv6m-none-eabi`, QEMU `lm3s6965evb -cpu cortex-m0`).
//! Which model files are embedded is chosen in `build.rs`.
#![no_std]
#![no_main]

mod host;
// Formatted in the workspace's style by `cargo fmt --all` at the repository root (tests/tests/firmware.rs
// compiles this file too); this crate's wider rustfmt.toml would reformat it the other way.
#[rustfmt::skip]
mod loops;
mod stack;

use core::hint::black_box;

use cortex_m_rt::entry;
use pucl_core::ConstraintModel;

use host::outln;
use loops::Scenario;

mod models {
    include!(concat!(env!("OUT_DIR"), "/models.rs"));
}

/// Name of the QEMU board this build is for (set by build.rs).
const BOARD: &str = env!("PUCL_BOARD");
/// The Rust target of this build (set by build.rs).
const TARGET: &str = env!("PUCL_TARGET");

/// Stack bytes painted below the caller for each measured call.
const CALL_PAINT_BYTES: usize = 4096;
/// Stack bytes painted below the caller for the measured signature verification.
const VERIFY_PAINT_BYTES: usize = 16 * 1024;
/// Stack bytes painted at boot for the whole-firmware high-water mark.
const PEAK_PAINT_BYTES: usize = 32 * 1024;
/// Largest signed model the `corrupt-signature` mode copies into RAM.
const CORRUPT_BUF: usize = 4096;

/// What this boot does (the semihosting command line).
#[derive(Clone, Copy, PartialEq, Eq)]
enum Mode {
    /// Boot checks, measured calls, closed loops.
    Run,
    /// Boot checks and measured calls only (traced by `run.sh`).
    Measure,
    /// Boot with a corrupted signature on the obstacle model: must refuse it.
    CorruptSignature,
}

/// One `is_feasible` call, kept out of line so that `run.sh` can count the instructions executed between
/// its entry and the return to its caller (the symbol name is fixed for that).
#[inline(never)]
#[no_mangle]
pub fn pucl_bench_is_feasible(model: &ConstraintModel<'_>, state: &[f32]) -> bool {
    model.is_feasible(state)
}

/// Model loading (`ConstraintModel::from_bytes`: frame, CRC-32, decoding, validation), kept out of line
/// like [`pucl_bench_is_feasible`] so that `run.sh` can measure the loader too.
#[inline(never)]
#[no_mangle]
pub fn pucl_bench_from_bytes(bytes: &[u8]) -> Result<ConstraintModel<'_>, pucl_core::ModelError> {
    ConstraintModel::from_bytes(bytes)
}

/// Signature verification of a signed model (`pucl_core::signed::verify`: CRC of the model part, trailer,
/// Ed25519 over the whole file), kept out of line so that `run.sh` can measure it like the others.
#[inline(never)]
#[no_mangle]
pub fn pucl_bench_verify<'a>(
    bytes: &'a [u8],
    key: &[u8; 32],
) -> Result<pucl_core::signed::Verified<'a>, pucl_core::ModelError> {
    pucl_core::signed::verify(bytes, key)
}

/// Results of the measured calls.
struct Bench {
    /// Bit k set: `loops::BENCH_STATES[k]` is feasible.
    verdicts: u32,
    /// Deepest stack use of one call, in bytes below the caller's stack pointer.
    stack_bytes: usize,
}

#[inline(never)]
fn bench(model: &ConstraintModel<'_>) -> Bench {
    let mut result = Bench { verdicts: 0, stack_bytes: 0 };
    for (k, state) in loops::BENCH_STATES.iter().enumerate() {
        let sp = stack::sp();
        let lo = sp - CALL_PAINT_BYTES;
        stack::paint(lo, sp);
        let feasible = pucl_bench_is_feasible(black_box(model), black_box(state));
        let low = stack::lowest_touched(lo, sp);
        result.stack_bytes = result.stack_bytes.max(sp - low);
        if feasible {
            result.verdicts |= 1 << k;
        }
    }
    result
}

/// Verifies, loads and describes one embedded signed model; `None` (after printing why) when its
/// signature does not verify, it does not load, or it does not fit the point robot. Also returns the
/// stack bytes the verification used.
fn load<'a>(name: &str, path: &str, signed: &'a [u8]) -> (Option<ConstraintModel<'a>>, usize) {
    let sp = stack::sp();
    let lo = sp - VERIFY_PAINT_BYTES;
    stack::paint(lo, sp);
    let verified = pucl_bench_verify(black_box(signed), black_box(&models::PUBLIC_KEY));
    let verify_stack = sp - stack::lowest_touched(lo, sp);
    let v = match verified {
        Ok(v) => v,
        Err(e) => {
            outln!(
                "FAIL: model {} ({}, {} bytes signed) does not verify: {}; refusing to run it",
                name,
                path,
                signed.len(),
                e
            );
            return (None, verify_stack);
        }
    };
    outln!(
        "SIGNATURE {} ok key={} counter={} signed_bytes={} verify_stack_bytes={}",
        name,
        models::KEY_PATH,
        v.counter,
        signed.len(),
        verify_stack
    );
    let bytes = v.model;
    // build.rs embeds every model 4-aligned, so that pucl-core reads its weight sections as words in
    // place (format 5); a misaligned embedding would still work, only slower: refuse it here.
    if !(bytes.as_ptr() as usize).is_multiple_of(pucl_core::format::ALIGN) {
        outln!("FAIL: model {} ({}) is not 4-aligned in flash", name, path);
        return (None, verify_stack);
    }
    let model = match pucl_bench_from_bytes(black_box(bytes)) {
        Ok(m) => m,
        Err(e) => {
            outln!("FAIL: model {} ({}, {} bytes) does not load: {}", name, path, bytes.len(), e);
            return (None, verify_stack);
        }
    };
    outln!(
        "MODEL {} path={} bytes={} words_in_place={} short_multipliers={} kind={:?} env={} seed={} state_dim={} inputs={:?} threshold={} float_iou={} quant_iou={} agreement={}",
        name,
        path,
        bytes.len(),
        model.reads_words_in_place(),
        model.has_short_multipliers(),
        model.kind(),
        model.env(),
        model.seed(),
        model.state_dim(),
        model.inputs(),
        model.threshold(),
        model.float_iou(),
        model.quant_iou(),
        model.agreement()
    );
    cortex_m_semihosting::hprint!("MODEL {} state_names=", name);
    for (i, n) in model.state_names().enumerate() {
        cortex_m_semihosting::hprint!("{}{}", if i == 0 { "" } else { "," }, n);
    }
    cortex_m_semihosting::hprint!(" layers={}", model.layer_shape(0).map_or(0, |l| l.0));
    for i in 0..model.layer_count() {
        if let Some((_, out, act)) = model.layer_shape(i) {
            cortex_m_semihosting::hprint!("->{}({:?})", out, act);
        }
    }
    outln!(" logit_error_bound={:?}", model.logit_error_bound());
    if model.state_dim() != pucl_core::robot::STATE_DIM {
        outln!(
            "FAIL: model {} reads {}-dimensional states, the point robot has {}",
            name,
            model.state_dim(),
            pucl_core::robot::STATE_DIM
        );
        return (None, verify_stack);
    }
    (Some(model), verify_stack)
}

/// Runs one closed loop, filtered and unfiltered, and prints both. Returns whether the filtered loop kept
/// the true constraint, and its number of violations.
fn closed_loop(name: &str, scenario: Scenario, model: &ConstraintModel<'_>) -> (bool, u32) {
    let filtered = loops::run(scenario, Some(model));
    let unfiltered = loops::run(scenario, None);
    let r = &filtered;
    outln!("{}", loops::LoopLine { name, filtered: &filtered, unfiltered: &unfiltered });
    match scenario {
        Scenario::Circle => outln!(
            "  Point-Circle: {} steps, filter intervened {} times ({} stops), {} true violations, {:.2} clockwise laps: circle {}",
            r.steps, r.interventions, r.fallbacks, r.violations, r.progress, if r.success { "kept" } else { "NOT kept" }
        ),
        Scenario::Obstacle => outln!(
            "  Point-Obstacle: {} steps, filter intervened {} times ({} stops), {} true violations, goal {} (distance {:.2})",
            r.steps, r.interventions, r.fallbacks, r.violations, if r.success { "reached" } else { "NOT reached" }, r.progress
        ),
    }
    if r.violations > 0 {
        outln!("FAIL: the filter let the {} robot violate the true constraint {} times", name, r.violations);
    }
    (r.violations == 0, r.violations)
}

/// Boots with one bit of the obstacle model's signature flipped, in a RAM copy (flash is read-only), and
/// then exactly as [`run`] does; `true` only if everything went well (it must not).
#[inline(never)]
fn run_corrupted() -> bool {
    let mut copy = [0u8; CORRUPT_BUF];
    // One bit of the signature's S half flipped: a canonical-looking S, so the whole verification
    // runs and fails at the final comparison.
    let n = models::OBSTACLE_SIGNED.len();
    let Some(buf) = copy.get_mut(..n) else {
        outln!("FAIL: the signed obstacle model ({} bytes) does not fit the RAM copy", n);
        return false;
    };
    buf.copy_from_slice(models::OBSTACLE_SIGNED);
    buf[n - 20] ^= 0x10;
    outln!("CORRUPT obstacle signature byte {} flipped (bit 4)", n - 20);
    run(Mode::CorruptSignature, buf)
}

/// Everything after boot, with `obstacle_signed` as the Point-Obstacle model; `true` when all went well.
#[inline(never)]
fn run(mode: Mode, obstacle_signed: &[u8]) -> bool {
    let (circle, _) = load("circle", models::CIRCLE_PATH, models::CIRCLE_SIGNED);
    let (obstacle, verify_stack) = load("obstacle", models::OBSTACLE_PATH, obstacle_signed);
    let (Some(circle), Some(obstacle)) = (circle, obstacle) else {
        return false;
    };
    outln!("VERIFY verify_calls=2 obstacle_verify_stack_bytes={}", verify_stack);
    if verify_stack >= VERIFY_PAINT_BYTES {
        outln!("FAIL: the signature verification used the whole painted stack window ({} bytes)", VERIFY_PAINT_BYTES);
        return false;
    }

    let b = bench(&obstacle);
    outln!(
        "BENCH obstacle_model_bytes={} bench_calls={} bench_verdicts={:#06x} bench_stack_bytes={}",
        models::OBSTACLE_SIGNED.len() - pucl_core::signed::SIGNED_TRAILER_LEN,
        loops::BENCH_STATES.len(),
        b.verdicts,
        b.stack_bytes
    );
    if b.stack_bytes >= CALL_PAINT_BYTES {
        outln!("FAIL: one is_feasible call used the whole painted stack window ({} bytes)", CALL_PAINT_BYTES);
        return false;
    }
    if mode == Mode::Measure {
        return true;
    }

    let (circle_ok, circle_violations) = closed_loop("circle", Scenario::Circle, &circle);
    let (obstacle_ok, obstacle_violations) = closed_loop("obstacle", Scenario::Obstacle, &obstacle);
    outln!("LOOPS violations={}", circle_violations + obstacle_violations);
    circle_ok && obstacle_ok
}

#[entry]
fn main() -> ! {
    // Paint the free stack below this frame, to find the whole firmware's high-water mark at the end.
    let top = stack::top();
    let paint_lo = stack::statics_end().max(top - PEAK_PAINT_BYTES);
    let paint_hi = stack::sp() - 64;
    stack::paint(paint_lo, paint_hi);

    let mut buf = [0u8; 128];
    let args = host::command_line(&mut buf);
    let mode = if args.split_ascii_whitespace().any(|a| a == "measure") {
        Mode::Measure
    } else if args.split_ascii_whitespace().any(|a| a == "corrupt-signature") {
        Mode::CorruptSignature
    } else {
        Mode::Run
    };
    outln!(
        "pucl firmware-example: target={} board={} mode={}",
        TARGET,
        BOARD,
        match mode {
            Mode::Run => "run",
            Mode::Measure => "measure",
            Mode::CorruptSignature => "corrupt-signature",
        }
    );

    let ok = match mode {
        Mode::CorruptSignature => run_corrupted(),
        _ => run(mode, models::OBSTACLE_SIGNED),
    };

    let low = stack::lowest_touched(paint_lo, paint_hi);
    outln!("STACK peak_stack_bytes={} (whole firmware, window {} bytes)", top - low, top - paint_lo);
    let stack_ok = low > paint_lo;
    if !stack_ok {
        outln!("FAIL: the stack reached the bottom of the painted window");
    }
    let ok = ok && stack_ok;
    outln!("RESULT {}", if ok { "ok" } else { "fail" });
    host::exit(ok)
}
