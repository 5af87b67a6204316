//! `is_feasible_batch` gives, state for state, exactly the verdict of `is_feasible` (and so do
//! [`HostModel`]'s `is_feasible`, `check` and `is_feasible_batch`, on the host): on the shipped
//! models (int8 and f32), the hand-made circle model and random MLPs, over states inside and far
//! outside the calibrated range, with NaN, infinite, subnormal and extreme entries; wrong lengths are
//! a typed error that leaves `out` untouched.

mod common;

use common::random_mlp::RandomMlp;
use proptest::prelude::*;
use pucl_core::{ConstraintModel, HostLanes, HostModel, StateError};

static SHIPPED: [(&str, &[u8]); 4] = [
    (
        "point-obstacle",
        include_bytes!("../../models/point-obstacle.pucl"),
    ),
    (
        "point-circle",
        include_bytes!("../../models/point-circle.pucl"),
    ),
    (
        "point-obstacle-f32",
        include_bytes!("../../models/point-obstacle-f32.pucl"),
    ),
    (
        "point-circle-f32",
        include_bytes!("../../models/point-circle-f32.pucl"),
    ),
];

/// Every model the tests compare on: the shipped ones, the hand-made circle (int8, f32) and random
/// MLPs (odd input count, the widest layer the int8 scratch allows, three hidden layers).
fn models() -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = SHIPPED
        .iter()
        .map(|(n, b)| (n.to_string(), b.to_vec()))
        .collect();
    v.push(("circle-handmade".into(), common::circle::encode_int8()));
    v.push(("circle-handmade-f32".into(), common::circle::encode_f32()));
    for (seed, dim, widths, slope) in [
        (11u64, 3usize, &[16usize, 16][..], 0.01f32),
        (12, 3, &[60][..], 0.0),
        (14, 5, &[7, 5][..], 0.1),
        (13, 4, &[32, 16, 8][..], 0.2),
        // The AVX-512 batch's other unrolled shapes: four entries per state, layers of 8 and 16
        // channels on 2, 4 and 8 input pairs; one entry per state.
        (15, 4, &[8, 16, 8][..], 0.05),
        (16, 1, &[16][..], 0.0),
        // A slope of ½ or more (the AVX-512 batch leaves it to AVX2's).
        (17, 2, &[16, 16][..], 0.75),
        // The point robots' shape on two inputs (the model's own fixed-length kernel).
        (18, 2, &[16, 16][..], 0.01),
    ] {
        let mlp = RandomMlp::new(seed, dim, widths, slope, 0.5);
        let (int8, f32) = mlp.encode(&mlp.calibration(seed, 300));
        v.push((format!("random {seed} int8"), int8));
        v.push((format!("random {seed} f32"), f32));
    }
    // Files with arbitrary (long) multipliers and slopes, as earlier encoders wrote them: the
    // general requantisation of every lane kind (the quantiser's short ones take the AVX-512
    // batch's short path).
    v.push((
        "point-obstacle-long".into(),
        // Session 24's shipped Point-Obstacle model, quantised before multipliers were short.
        include_bytes!("data/point-obstacle-long.pucl").to_vec(),
    ));
    let mut g = common::random_mlp::Rng(0x1616);
    for (k, hidden) in [&[16usize, 16][..], &[8][..], &[16, 8][..]]
        .iter()
        .enumerate()
    {
        let m = common::reference::random_model_shaped(&mut g, 1 + k % 2, hidden);
        v.push((format!("reference {k} int8"), m.file()));
    }
    v
}

/// A `HostModel` of `m` for every kind of lanes this processor has (the portable ones always; AVX2
/// and AVX-512 where found on x86-64, NEON on AArch64), so that each kernel is compared, not only
/// the widest.
fn hosts<'a>(m: &ConstraintModel<'a>) -> Vec<HostModel<'a>> {
    let hosts: Vec<HostModel<'a>> = HostLanes::ALL
        .iter()
        .filter_map(|&k| HostModel::with_host_lanes(m, k))
        .collect();
    assert_eq!(
        hosts.last().map(HostModel::lanes),
        Some(HostModel::new(m).lanes()),
        "HostModel::new takes the widest lanes"
    );
    hosts
}

/// Batch and one-by-one verdicts of `states` (row-major) agree.
fn assert_agree(name: &str, m: &ConstraintModel<'_>, states: &[f32]) {
    let n = m.state_dim();
    let mut out = vec![true; states.len() / n];
    m.is_feasible_batch(states, &mut out)
        .expect("lengths match");
    for (k, (s, &b)) in states.chunks_exact(n).zip(&out).enumerate() {
        assert_eq!(b, m.is_feasible(s), "{name}: state {k} = {s:?}");
        // `is_feasible` is `check`'s verdict, a state `check` rejects (non-finite) infeasible.
        assert_eq!(
            b,
            matches!(m.check(s), Ok(true)),
            "{name}: check, state {k}"
        );
    }
    // A state of the wrong length is infeasible, and `check` says why.
    for wrong in [vec![0.0f32; n - 1], vec![0.0f32; n + 1]] {
        assert!(!m.is_feasible(&wrong), "{name}: {} entries", wrong.len());
        assert!(
            matches!(m.check(&wrong), Err(StateError::WrongLength { .. })),
            "{name}: check of {} entries",
            wrong.len()
        );
    }
    for host in hosts(m) {
        let lanes = host.lanes();
        let mut host_out = vec![true; states.len() / n];
        host.is_feasible_batch(states, &mut host_out)
            .expect("lengths match");
        for (k, (s, &b)) in states.chunks_exact(n).zip(&out).enumerate() {
            assert_eq!(
                host.check(s),
                m.check(s),
                "{name}: HostModel ({lanes:?}), state {k} = {s:?}"
            );
            // The logit too, bit for bit: the f32 lanes sum in the model's order.
            assert_eq!(
                host.logit(s).map(f32::to_bits),
                m.logit(s).map(f32::to_bits),
                "{name}: HostModel ({lanes:?}) logit, state {k} = {s:?}"
            );
            assert_eq!(
                host_out[k], b,
                "{name}: HostModel ({lanes:?}) batch, state {k} = {s:?}"
            );
        }
    }
}

/// One state entry: mostly near the models' boxes, also far outside, extreme and non-finite.
fn entry() -> impl Strategy<Value = f32> {
    prop_oneof![
        6 => -15.0f32..15.0,
        2 => -1e6f32..1e6,
        1 => any::<f32>(),
        1 => prop::sample::select(vec![
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::MAX,
            f32::MIN,
            f32::MIN_POSITIVE,
            -0.0,
            1e-40,
        ]),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn batch_verdicts_equal_single_verdicts(entries in prop::collection::vec(entry(), 0..2000)) {
        for (name, bytes) in models() {
            let m = ConstraintModel::from_bytes(&bytes).unwrap();
            let n = m.state_dim();
            let whole = entries.len() / n * n;
            assert_agree(&name, &m, &entries[..whole]);
        }
    }
}

#[test]
fn batch_equals_single_on_a_grid_beyond_the_calibrated_range() {
    for (name, bytes) in SHIPPED {
        let m = ConstraintModel::from_bytes(bytes).unwrap();
        assert_eq!(m.state_dim(), 3, "{name}");
        // 201 × 201 points over (x, y) ∈ [-20, 20]², ψ varying: the boundary and far outside the box.
        let at = |k: usize| -20.0 + 40.0 * k as f32 / 200.0;
        let states: Vec<f32> = (0..201 * 201)
            .flat_map(|k| [at(k % 201), at(k / 201), (k % 7) as f32 - 3.0])
            .collect();
        assert_agree(name, &m, &states);
        let mut out = vec![false; 201 * 201];
        m.is_feasible_batch(&states, &mut out).unwrap();
        let feasible = out.iter().filter(|&&b| b).count();
        assert!(
            feasible > 0 && feasible < out.len(),
            "{name}: the grid crosses the boundary"
        );
    }
}

#[test]
fn wrong_lengths_are_an_error_and_leave_out_untouched() {
    for (name, bytes) in models() {
        let m = ConstraintModel::from_bytes(&bytes).unwrap();
        let n = m.state_dim();
        let states = vec![0.5f32; 4 * n];
        for (len, out_len) in [(4 * n, 3), (4 * n, 5), (4 * n - 1, 4), (0, 1), (n, 0)] {
            let mut out = vec![true; out_len];
            assert_eq!(
                m.is_feasible_batch(&states[..len], &mut out),
                Err(StateError::WrongLength {
                    expected: out_len * n,
                    found: len,
                }),
                "{name}: {len} entries, {out_len} verdicts"
            );
            assert!(out.iter().all(|&b| b), "{name}: out written on error");
            for host in hosts(&m) {
                assert_eq!(
                    host.is_feasible_batch(&states[..len], &mut out),
                    m.is_feasible_batch(&states[..len], &mut out),
                    "{name}: HostModel ({:?}), {len} entries, {out_len} verdicts",
                    host.lanes()
                );
                assert!(
                    out.iter().all(|&b| b),
                    "{name}: HostModel wrote out on error"
                );
            }
        }
        let mut none: [bool; 0] = [];
        assert_eq!(m.is_feasible_batch(&[], &mut none), Ok(()), "{name}");
    }
}

/// An f32 network larger than a `HostModel` decodes (3 → 64 → 64 → 64 → 1: 8,448 weights) is evaluated
/// by the model itself, with the same verdicts.
#[test]
fn host_model_of_an_f32_network_beyond_its_capacity_agrees() {
    let mlp = RandomMlp::new(21, 3, &[64, 64, 64], 0.1, 0.5);
    let layers = mlp.layers();
    let spec = mlp.spec(&layers);
    let weights: usize = layers
        .iter()
        .map(|l| l.in_dim * l.out_dim.next_multiple_of(8))
        .sum();
    assert!(weights > pucl_core::HOST_F32_CAPACITY, "{weights} weights");
    let meta = pucl_core::Metadata::new("large", &[], 1);
    let mut bytes = vec![0u8; pucl_core::encoded_len_bound(&spec, &meta)];
    let n = pucl_core::encode_f32(&spec, &meta, &mut bytes).expect("f32 encodes");
    let m = ConstraintModel::from_bytes(&bytes[..n]).unwrap();
    let at = |k: usize| -12.0 + 24.0 * k as f32 / 40.0;
    let states: Vec<f32> = (0..41 * 41)
        .flat_map(|k| [at(k % 41), at(k / 41), (k % 5) as f32])
        .collect();
    assert_agree("f32 3-64-64-64-1", &m, &states);
}
