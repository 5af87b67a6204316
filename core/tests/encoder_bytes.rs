//! The encoder's output, pinned: a fixed set of float models (several shapes, both weight layouts,
//! ReLU / LeakyReLU / identity-slope hidden layers, state names and a verdict record) is encoded to int8
//! and f32, and the CRC-32 and length of every file must equal the values recorded when this test was
//! written (before the encoder was split into modules for issue 14). A refactor of the encoder must
//! leave every byte unchanged; a deliberate format change updates `PINNED` and says why.
//!
//! Format 5 (4-aligned layer sections) only inserted the pads before each layer's `weights` and
//! `channels`: `PINNED` still holds the format-4 files, and each format-5 file must become its pinned
//! format-4 file byte for byte when its pads are removed and its header says version 4.
//!
//! Session 25 changed the int8 quantiser deliberately (no format change): every requantisation
//! multiplier is rounded down to 8 significant bits and every LeakyReLU slope of an int8 file to a
//! short fixed-point slope (`kernel::Short`, FORMAT.md "Exact validation"), so the int8 CRC-32s were
//! re-pinned from the new encoder's output (lengths unchanged); the f32 files are unchanged.

mod common;

use common::files::format_4_of;
use common::random_mlp::RandomMlp;
use pucl_core::format::crc32;
use pucl_core::{encode_f32, encode_int8, encoded_len_bound, Metadata, VerdictInfo};

/// `(seed, state_dim, hidden widths, slope, threshold, calibration states)`.
type Case = (u64, usize, &'static [usize], f32, f32, usize);

const CASES: [Case; 8] = [
    (42, 3, &[16, 16], 0.01, 0.3, 2000), // the benchmark's model
    (1, 2, &[16, 16], 0.1, 0.25, 500),   // the shipped models' shape, InOut layout
    (2, 1, &[5, 7], 0.0, 0.5, 100),      // ReLU, odd widths
    (3, 5, &[3], 1.0, 0.1, 100),         // identity slope, odd input count
    (4, 2, &[32, 24, 8], 0.2, 0.7, 300),
    (5, 3, &[4, 3], 0.1, 0.4, 50),
    (6, 7, &[1], 0.05, 0.9, 20), // one hidden channel
    (7, 4, &[60], 0.3, 0.45, 200),
];

/// `(int8 length, int8 CRC-32, f32 length, f32 CRC-32)` per case, recorded before the refactor (the
/// CRC-32 each file stores, i.e. of all its bytes but the trailer).
const PINNED: [(usize, u32, usize, u32); 8] = [
    (0x446, 0x5a29_86d9, 0x61a, 0x14fa_daca),
    (0x3ea, 0xfc09_151c, 0x5c7, 0x35d4_22c6),
    (0x181, 0x0cec_3eab, 0x15f, 0x99fb_facc),
    (0x132, 0xb05c_556b, 0x109, 0x745e_3b67),
    (0xaad, 0xc746_83ac, 0x11b2, 0x3c66_570c),
    (0x134, 0x9078_da49, 0x120, 0x5d61_6897),
    (0x176, 0xc820_c0e6, 0xff, 0x38dd_5c3c),
    (0x4c2, 0x6ee3_f995, 0x645, 0x5b84_d0c1),
];

fn encode(case: &Case, verdict: bool) -> (Vec<u8>, Vec<u8>) {
    let &(seed, state_dim, widths, slope, threshold, n_cal) = case;
    let mlp = RandomMlp::new(seed, state_dim, widths, slope, threshold);
    let calibration = mlp.calibration(seed + 100, n_cal);
    let layers = mlp.layers();
    let spec = mlp.spec(&layers);
    let names = ["a", "b", "c", "d", "e", "f", "g"];
    let mut meta = Metadata::new("pinned", &names[..state_dim], seed);
    if verdict {
        meta.float_iou = 0.875;
        meta.quant_iou = 0.8125;
        meta.agreement = 0.996;
        meta.verdict = VerdictInfo {
            members: 8,
            calibration: 0.95,
            held_out_feasible: 0.9,
            spread: 0.01,
        };
    }
    let mut a = vec![0u8; encoded_len_bound(&spec, &meta)];
    let mut b = a.clone();
    let n = encode_int8(&spec, &calibration, &meta, &mut a).expect("int8 encodes");
    let m = encode_f32(&spec, &meta, &mut b).expect("f32 encodes");
    a.truncate(n);
    b.truncate(m);
    (a, b)
}

#[test]
fn encoder_output_is_byte_identical_to_the_pinned_files() {
    let mut got = Vec::new();
    for (k, case) in CASES.iter().enumerate() {
        let (a, b) = encode(case, k % 2 == 0);
        let (a, b) = (format_4_of(&a), format_4_of(&b));
        // The CRC-32 of everything before the trailer (a file's CRC over itself is a constant residue).
        let crc = |f: &[u8]| crc32(&f[..f.len() - 4]);
        got.push((a.len(), crc(&a), b.len(), crc(&b)));
    }
    for (k, (g, p)) in got.iter().zip(PINNED).enumerate() {
        assert_eq!(*g, p, "case {k} {:?}: got {got:x?}", CASES[k]);
    }
}

/// The quantiser writes short multipliers and slopes (at most 8 significant bits: what ARMv6-M
/// requantises with 32-bit multiplies): every hidden multiplier and slope of every pinned case, and
/// `has_short_multipliers` says so wherever the file lies.
#[test]
fn the_encoder_writes_short_multipliers() {
    // Session 24's shipped Point-Obstacle model, quantised before multipliers were short.
    let long = include_bytes!("data/point-obstacle-long.pucl");
    let long = pucl_core::ConstraintModel::from_bytes(long).expect("loads");
    assert!(!long.has_short_multipliers());
    let short = |m: u32| m == 0 || (m >> m.trailing_zeros()) < 256;
    for (k, case) in CASES.iter().enumerate() {
        let (a, _) = encode(case, false);
        let mut storage = vec![0u32; a.len().div_ceil(4)];
        let buf: &mut [u8] = bytemuck::cast_slice_mut(&mut storage);
        buf[..a.len()].copy_from_slice(&a);
        let model = pucl_core::ConstraintModel::from_bytes(&buf[..a.len()]).expect("loads");
        for l in 0..model.layer_count() - 1 {
            let (_, _, act) = model.layer_shape(l).expect("layer");
            let sigma = (f64::from(act.negative_slope()) * 2147483648.0).round() as u32;
            assert!(
                short(sigma) || sigma >= 0x7FFF_FFFF,
                "case {k} layer {l}: slope {act:?}"
            );
            let layer = model.layer(l).expect("layer");
            for o in 0..layer.out_dim() {
                let Some(pucl_core::Channel::Int8 { mult, .. }) = layer.channel(o) else {
                    panic!("case {k}: not an int8 channel");
                };
                assert!(
                    short(mult as u32),
                    "case {k} layer {l}: multiplier {mult:#x}"
                );
            }
        }
        assert!(model.has_short_multipliers(), "case {k}");
        // A property of the file, not of where it lies: one byte off, the same answer.
        let mut off = vec![0u8; a.len() + 1];
        off[1..].copy_from_slice(&a);
        let shifted = pucl_core::ConstraintModel::from_bytes(&off[1..]).expect("loads");
        assert!(shifted.has_short_multipliers(), "case {k}");
        let (_, f32_file) = encode(case, false);
        let f32_model = pucl_core::ConstraintModel::from_bytes(&f32_file).expect("loads");
        assert!(!f32_model.has_short_multipliers(), "case {k}: an f32 model");
    }
}
