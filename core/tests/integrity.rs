//! Issue 13: exact validation. Every reproducer of the issue as a test, and a differential test of the
//! int8 kernel against the independent reference evaluator of `common/reference.rs` (written from
//! FORMAT.md) over random valid files.

mod common;

use common::circle;
use common::random_mlp::{RandomMlp, Rng};
use common::reference::{self, random_invalid_verdict, random_model, random_state, Model, Verdict};
use pucl_core::format::{crc32, HEADER_LEN};
use pucl_core::{
    encode_f32, encode_int8, encoded_len_bound, Activation, ConstraintModel, FloatLayer,
    FloatModelSpec, Metadata, ModelError, ModelKind, StateError, WeightLayout,
};

const FILES: usize = 28_000;
const STATES_PER_FILE: usize = 16;

/// ≥ 20,000 random valid files: every one loads, its metadata (the v4 verdict record included) reads
/// back as written, the kernel's accumulator equals the reference's, its verdict equals the format's
/// definition `A·ℓ > λ`, and the neighbours `T ± 1` of the integer threshold and an invalid verdict
/// record are rejected.
#[test]
fn differential_kernel_vs_reference_over_random_valid_files() {
    let mut g = Rng(0x13_13_13);
    let (mut states, mut feasible, mut contradictions, mut clamped, mut plain) =
        (0usize, 0usize, 0usize, 0usize, 0usize);
    for f in 0..FILES {
        let m = random_model(&mut g);
        let file = m.file();
        let model = match ConstraintModel::from_bytes(&file) {
            Ok(model) => model,
            Err(e) => panic!("file {f}: a valid file is rejected ({e:?}): {m:?}"),
        };
        assert_eq!(model.kind(), ModelKind::Int8);
        assert_eq!(model.threshold_int(), Some(m.threshold_int));
        // The metadata as written, bit for bit (fields 16–22).
        let figures = [model.float_iou(), model.quant_iou(), model.agreement()];
        assert_eq!(figures.map(f32::to_bits), m.figures.map(f32::to_bits));
        let v = model.verdict();
        assert_eq!(
            (
                u64::from(v.members),
                [v.calibration, v.held_out_feasible, v.spread].map(f32::to_bits)
            ),
            (
                m.verdict.members,
                [
                    m.verdict.calibration,
                    m.verdict.held_out_feasible,
                    m.verdict.spread
                ]
                .map(f32::to_bits)
            ),
            "file {f}: verdict record"
        );
        plain += usize::from(v.members == 0);
        let step = model.input_scale().unwrap();
        assert!(
            step.is_finite() && step > 0.0,
            "file {f}: input_scale {step}"
        );
        if m.threshold_int.unsigned_abs() == 1 << 23 {
            clamped += 1;
        }
        for _ in 0..STATES_PER_FILE {
            let s = random_state(&mut g, &m);
            let want = m.feasible(&s);
            let acc = model.accumulator(&s).unwrap().unwrap();
            assert_eq!(
                acc as i64,
                m.accumulator(&s),
                "file {f} state {s:?}: accumulator"
            );
            let got = model.is_feasible(&s);
            contradictions += usize::from(got != want);
            assert_eq!(model.check(&s), Ok(got));
            let l = model.logit(&s).unwrap();
            assert!(l.is_finite());
            let z = model.feasibility(&s).unwrap();
            assert!((0.0..=1.0).contains(&z));
            states += 1;
            feasible += usize::from(want);
        }
        // An invalid verdict record makes the same file malformed.
        let bad = Model {
            verdict: random_invalid_verdict(&mut g),
            ..m.clone()
        };
        assert_eq!(
            ConstraintModel::from_bytes(&bad.file()).err(),
            Some(ModelError::Malformed),
            "file {f}: invalid verdict record {:?} accepted",
            bad.verdict
        );
        // Exactness: the neighbours of T are other models, and not this file's.
        for t in [
            m.threshold_int.wrapping_sub(1),
            m.threshold_int.wrapping_add(1),
        ] {
            let bad = Model {
                threshold_int: t,
                ..m.clone()
            };
            assert_eq!(
                ConstraintModel::from_bytes(&bad.file()).err(),
                Some(ModelError::Malformed),
                "file {f}: T = {t} accepted instead of {}",
                m.threshold_int
            );
        }
    }
    eprintln!(
        "differential: {FILES} files ({plain} with a plain verdict record), {states} states \
         ({feasible} feasible), {clamped} files with a clamped T, {contradictions} contradicting verdicts"
    );
    assert_eq!(contradictions, 0);
}

/// The same comparison for random models of the point robots' shape (one or two inputs, two hidden
/// layers of sixteen channels), which `pucl-core` evaluates with its fixed-length kernel
/// (`kernel::net_2x16`) instead of the general one when the file lies 4-aligned: accumulators equal
/// the reference's, and the general loop's on the same file one byte off.
#[test]
fn differential_fixed_shape_kernel_vs_reference() {
    let mut g = Rng(0x0216_1616);
    let mut states = 0usize;
    for f in 0..2_000 {
        let n_in = 1 + f % 2;
        let m = reference::random_model_shaped(&mut g, n_in, &[16, 16]);
        let file = m.file();
        // The file at a 4-aligned address (the fixed kernel reads its words in place) and one byte
        // further (the general layer loop reads its bytes): both must give the reference's answers.
        let mut storage = vec![0u32; file.len().div_ceil(4) + 1];
        let buf: &mut [u8] = bytemuck::cast_slice_mut(&mut storage);
        buf[..file.len()].copy_from_slice(&file);
        let model = ConstraintModel::from_bytes(&buf[..file.len()])
            .unwrap_or_else(|e| panic!("file {f}: a valid file is rejected ({e:?})"));
        assert!(model.reads_words_in_place(), "file {f}");
        let mut shifted = vec![0u32; file.len().div_ceil(4) + 1];
        let sbuf: &mut [u8] = bytemuck::cast_slice_mut(&mut shifted);
        sbuf[1..=file.len()].copy_from_slice(&file);
        let off = ConstraintModel::from_bytes(&sbuf[1..=file.len()]).unwrap();
        assert!(!off.reads_words_in_place(), "file {f}");
        for _ in 0..STATES_PER_FILE {
            let s = random_state(&mut g, &m);
            let acc = model.accumulator(&s).unwrap().unwrap();
            assert_eq!(acc as i64, m.accumulator(&s), "file {f} state {s:?}");
            assert_eq!(off.accumulator(&s), Ok(Some(acc)), "file {f} state {s:?}");
            assert_eq!(
                model.is_feasible(&s),
                m.feasible(&s),
                "file {f} state {s:?}"
            );
            assert_eq!(off.is_feasible(&s), model.is_feasible(&s));
            states += 1;
        }
    }
    assert_eq!(states, 2_000 * STATES_PER_FILE);
}

/// A hand-built one-layer model: `A = bias + w·q` with the given logit scale, threshold and T.
fn one_layer(logit_scale: f32, d: f32, t: i32, bias: i32, w: i32) -> Model {
    let (mean, scale, lo, hi) = (0.0, 1.0, -10.0, 10.0);
    Model {
        state_dim: 3,
        inputs: vec![0],
        norm: vec![(mean, scale)],
        range: vec![(lo, hi)],
        quant: vec![reference::input_map(mean, scale, lo, hi).unwrap()],
        logit_scale,
        layers: vec![reference::Layer {
            out_dim: 1,
            slope: None,
            w: vec![vec![w]],
            bias: vec![bias],
            mult: vec![],
        }],
        threshold: d,
        threshold_int: t,
        bound: 0.5,
        env: "repro".into(),
        state_names: vec![],
        seed: 0,
        figures: [f32::NAN; 3],
        verdict: Verdict::PLAIN,
    }
}

/// Issue 13 item 1: with a tiny logit scale `λ/ℓ` overflowed f32 and any `T` was accepted
/// (`T = i32::MIN`, then `is_feasible([12, 0, 0])` although `ζ = 0.5 < d`).
#[test]
fn reproducer_1_tiny_logit_scale_no_longer_bypasses_the_threshold() {
    for (ls, d) in [
        (1e-39f32, 0.6f32),
        (1e-37, 1e-30),
        (1e-37, 0.9),
        (1e-45, 0.7),
    ] {
        let bad = one_layer(ls, d, i32::MIN, 0, 127);
        assert_eq!(
            ConstraintModel::from_bytes(&bad.file()).err(),
            Some(ModelError::Malformed),
            "{ls} {d}"
        );
        // The exact T is clamped to ±2^23 (every accumulator is inside): it loads and agrees.
        let t = reference::threshold_int(d, ls);
        assert_eq!(t.unsigned_abs(), 1 << 23);
        let good = one_layer(ls, d, t, 0, 127);
        let file = good.file();
        let m = ConstraintModel::from_bytes(&file).unwrap();
        for s in [[12.0f32, 0.0, 0.0], [-12.0, 0.0, 0.0], [0.0; 3]] {
            assert_eq!(m.is_feasible(&s), good.feasible(&s), "{ls} {d} {s:?}");
            // d < 1/2 (λ < 0): everything is feasible; d > 1/2: nothing is.
            assert_eq!(m.is_feasible(&s), d < 0.5);
        }
    }
}

/// Issue 13 item 2: the old tolerance `1 + 1e-5·|T|` admitted `T ± 1` always and up to ± 50 at
/// |T| ≈ 5e6. Now only the exact `T` loads.
#[test]
fn reproducer_2_threshold_check_is_exact() {
    // |T| ≈ 5e6: ℓ = 1e-7, λ(d) ≈ 0.5.
    let d = 0.622_459_3f32;
    let t = reference::threshold_int(d, 1e-7);
    assert!(t > 4_000_000 && t < 6_000_000, "{t}");
    for off in -50i32..=50 {
        let m = one_layer(1e-7, d, t + off, 0, 1);
        assert_eq!(
            ConstraintModel::from_bytes(&m.file()).is_ok(),
            off == 0,
            "offset {off}"
        );
    }
    // The golden Point-Circle file with T ± 1 (re-framed with a valid CRC).
    let golden = circle::encode_int8();
    let model = ConstraintModel::from_bytes(&golden).unwrap();
    let t = model.threshold_int().unwrap();
    let body = &golden[HEADER_LEN..golden.len() - 4];
    let zz = |t: i32| ((t << 1) ^ (t >> 31)) as u32;
    let mut varint = Vec::new();
    let mut v = zz(t);
    while v >= 0x80 {
        varint.push(v as u8 | 0x80);
        v >>= 7;
    }
    varint.push(v as u8);
    let at = body.windows(varint.len() + 4).rposition(|w| {
        w[..varint.len()] == varint[..]
            && f32::from_le_bytes(w[varint.len()..].try_into().unwrap())
                == model.logit_error_bound().unwrap()
    });
    let at = at.expect("threshold_int followed by the bound in the body");
    for t2 in [t - 1, t + 1] {
        let mut enc = Vec::new();
        let mut v = zz(t2);
        while v >= 0x80 {
            enc.push(v as u8 | 0x80);
            v >>= 7;
        }
        enc.push(v as u8);
        let mut b = body[..at].to_vec();
        b.extend_from_slice(&enc);
        b.extend_from_slice(&body[at + varint.len()..]);
        assert_eq!(
            ConstraintModel::from_bytes(&reference::frame(&b)).err(),
            Some(ModelError::Malformed),
            "T = {t2}"
        );
    }
}

/// Issue 13 item 3: encoder outputs near d = 0.5 with a tiny output scale were rejected (the loader
/// recomputed `logf` in f32). 160 encoder outputs (16 weights × 10 thresholds) must all load.
#[test]
fn reproducer_3_encoder_output_near_one_half_with_tiny_scale_loads() {
    let mut loaded = 0;
    for k in 0..16 {
        let w = 1e-3f32 * (1.0 + k as f32 * 0.37) * if k % 2 == 0 { 1.0 } else { -1.0 };
        for d in [
            0.4999f32, 0.49999, 0.499_999, 0.5, 0.500_001, 0.50001, 0.5001, 0.4995, 0.5005, 0.49,
        ] {
            let hidden = FloatLayer {
                in_dim: 1,
                out_dim: 1,
                weights: &[1.0],
                layout: WeightLayout::OutIn,
                bias: &[0.0],
                activation: Activation::Identity,
            };
            let out = [w];
            let output = FloatLayer {
                in_dim: 1,
                out_dim: 1,
                weights: &out,
                layout: WeightLayout::OutIn,
                bias: &[0.0],
                activation: Activation::Identity,
            };
            let layers = [hidden, output];
            let spec = FloatModelSpec {
                state_dim: 1,
                inputs: &[0],
                mean: &[0.0],
                scale: &[0.25],
                layers: &layers,
                threshold: d,
            };
            let mut buf = [0u8; 512];
            let n = encode_int8(
                &spec,
                [[-4.0f32], [4.0]],
                &Metadata::new("near-half", &[], 1),
                &mut buf,
            )
            .unwrap_or_else(|e| panic!("w {w} d {d}: {e:?}"));
            let m = ConstraintModel::from_bytes(&buf[..n])
                .unwrap_or_else(|e| panic!("w {w} d {d}: {e:?}"));
            // And the verdict is the format's: A·ℓ > λ.
            for x in [-4.0f32, -1.0, 0.0, 0.001, 1.0, 4.0] {
                let a = m.accumulator(&[x]).unwrap().unwrap();
                let want = (a as f64) * (m.logit_scale().unwrap() as f64) > reference::lambda(d);
                assert_eq!(m.is_feasible(&[x]), want);
            }
            loaded += 1;
        }
    }
    assert_eq!(loaded, 160);
}

/// Issue 13 item 4: finite f32 weights (±f32::MAX) gave `feasibility() = Ok(NaN)`. Now an overflow is
/// `StateError::Overflow` (infeasible), and nothing returns NaN.
#[test]
fn reproducer_4_f32_overflow_is_an_error_never_nan() {
    let w1 = [f32::MAX, -f32::MAX];
    let hidden = FloatLayer {
        in_dim: 1,
        out_dim: 2,
        weights: &w1,
        layout: WeightLayout::OutIn,
        bias: &[0.0, 0.0],
        activation: Activation::Identity,
    };
    let w2 = [f32::MAX, f32::MAX];
    let output = FloatLayer {
        in_dim: 2,
        out_dim: 1,
        weights: &w2,
        layout: WeightLayout::OutIn,
        bias: &[0.0],
        activation: Activation::Identity,
    };
    let layers = [hidden, output];
    let spec = FloatModelSpec {
        state_dim: 1,
        inputs: &[0],
        mean: &[0.0],
        scale: &[1.0],
        layers: &layers,
        threshold: 0.5,
    };
    let mut buf = vec![0u8; encoded_len_bound(&spec, &Metadata::new("nan", &[], 0))];
    let n = encode_f32(&spec, &Metadata::new("nan", &[], 0), &mut buf).unwrap();
    let m = ConstraintModel::from_bytes(&buf[..n]).unwrap();
    for x in [1.0f32, -1.0, 2.0, 1e-30, 1e30] {
        // (+∞) + (−∞) = NaN before the fix.
        assert_eq!(m.feasibility(&[x]), Err(StateError::Overflow), "{x}");
        assert_eq!(m.logit(&[x]), Err(StateError::Overflow));
        assert_eq!(m.check(&[x]), Err(StateError::Overflow));
        assert!(!m.is_feasible(&[x]));
    }
    // x = 0 gives 0·MAX = 0: finite, evaluated normally.
    assert_eq!(m.logit(&[0.0]), Ok(0.0));
    assert_eq!(m.feasibility(&[0.0]), Ok(0.5));
    // Random f32 models with huge weights: never NaN.
    let mut g = Rng(4);
    for seed in 0..200 {
        let mut mlp = RandomMlp::new(seed, 2, &[3], 0.1, 0.5);
        for w in mlp.weights.iter_mut().flatten() {
            *w *= 10f32.powf(g.uniform(0.0, 38.0));
        }
        let layers = mlp.layers();
        let spec = mlp.spec(&layers);
        let meta = Metadata::new("huge", &[], 0);
        let mut buf = vec![0u8; encoded_len_bound(&spec, &meta)];
        let n = encode_f32(&spec, &meta, &mut buf).unwrap();
        let m = ConstraintModel::from_bytes(&buf[..n]).unwrap();
        for _ in 0..20 {
            let s = [g.uniform(-1e6, 1e6), g.uniform(-1e6, 1e6)];
            match m.feasibility(&s) {
                Ok(z) => assert!((0.0..=1.0).contains(&z)),
                Err(e) => assert_eq!(e, StateError::Overflow),
            }
        }
    }
}

/// Issue 13 item 6: `a = 0` was accepted (`input_scale()` = ∞), and `(a, b)` were not checked against
/// the normalisation and range. Now `(a, b)` must equal what the encoder computes; `logit_error_bound`
/// must be finite and at least the encoder's floor term.
#[test]
fn reproducer_6_input_quantisation_range_and_bound_are_checked() {
    let good = one_layer(0.01, 0.5, reference::threshold_int(0.5, 0.01), 3, 5);
    assert!(ConstraintModel::from_bytes(&good.file()).is_ok());
    let (a, b) = good.quant[0];
    for (a2, b2) in [
        (0.0, b),
        (-0.0, b),
        (f32::from_bits(a.to_bits() + 1), b),
        (a, f32::from_bits(b.to_bits() + 1)),
        (a, b + 1.0),
        (f32::INFINITY, b),
        (a, f32::NAN),
    ] {
        let m = Model {
            quant: vec![(a2, b2)],
            ..good.clone()
        };
        assert_eq!(
            ConstraintModel::from_bytes(&m.file()).err(),
            Some(ModelError::Malformed),
            "a {a2} b {b2}"
        );
    }
    // (a = 1/1022·… is never 0 for a finite normalised range: a ≈ 1022/(hi − lo) ≥ 1.5e-36, so an
    // `a = 0` can only come from a crafted file, which the equality check above rejects.) A range
    // whose normalised interval overflows f32 is rejected whatever (a, b) say.
    let m = Model {
        norm: vec![(0.0, 1e30)],
        range: vec![(-3e38, 3e38)],
        quant: vec![(0.0, 1024.5)],
        ..good.clone()
    };
    assert!(reference::input_map(0.0, 1e30, -3e38, 3e38).is_none());
    assert_eq!(
        ConstraintModel::from_bytes(&m.file()).err(),
        Some(ModelError::Malformed)
    );
    // Another range with the old (a, b): rejected.
    let m = Model {
        range: vec![(-9.0, 10.0)],
        ..good.clone()
    };
    assert_eq!(
        ConstraintModel::from_bytes(&m.file()).err(),
        Some(ModelError::Malformed)
    );
    for bound in [-1.0f32, f32::NAN, f32::INFINITY, 0.0, 1e-7] {
        let m = Model {
            bound,
            ..good.clone()
        };
        assert_eq!(
            ConstraintModel::from_bytes(&m.file()).err(),
            Some(ModelError::Malformed),
            "bound {bound}"
        );
    }
    // A logit scale whose logits A·ℓ could overflow f32.
    for ls in [1e32f32, f32::MAX] {
        let m = Model {
            logit_scale: ls,
            threshold_int: 0,
            ..good.clone()
        };
        assert_eq!(
            ConstraintModel::from_bytes(&m.file()).err(),
            Some(ModelError::Malformed)
        );
    }
}

/// Issue 13 item 7: a CRC stops accidents, not attackers. Patching the golden Point-Circle model's output
/// bias and recomputing the CRC gives a file that `from_bytes` loads and that calls x = 100 feasible
/// (that is what the CRC can do); the signature is what refuses it (see `signed.rs`).
#[test]
fn reproducer_7_a_recomputed_crc_passes_from_bytes() {
    let golden = circle::encode_int8();
    let m = ConstraintModel::from_bytes(&golden).unwrap();
    assert!(!m.is_feasible(&[100.0, 0.0, 0.0]));
    let patched = common::signed::patch_output_bias(&golden);
    let p = ConstraintModel::from_bytes(&patched).unwrap();
    assert!(p.is_feasible(&[100.0, 0.0, 0.0]));
    assert_eq!(
        crc32(&patched[..patched.len() - 4]).to_le_bytes(),
        patched[patched.len() - 4..]
    );
}
