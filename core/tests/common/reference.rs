//! An independent reference for int8 `.pucl` models, written from `core/FORMAT.md` only (it uses
//! nothing of `pucl-core` but the CRC-32, and none of the crate's arithmetic): a body writer, a
//! generator of random valid int8 files, and an evaluator of the format's definition of the verdict,
//! `A ≥ T ⇔ A·ℓ > λ`, with `A` computed in plain i64 arithmetic from the unpacked weights.
#![allow(dead_code)]

use super::random_mlp::Rng;

/// One layer of an int8 model, unpacked (what FORMAT.md's words and records stand for).
#[derive(Clone, Debug)]
pub struct Layer {
    pub out_dim: usize,
    /// `None` = Identity, `Some(slope)` = LeakyReLU.
    pub slope: Option<f32>,
    /// `w[o][i]`, each in `[-127, 127]`.
    pub w: Vec<Vec<i32>>,
    pub bias: Vec<i32>,
    /// Hidden layers: multipliers `m[o] ≥ 0` (units of 2^-32).
    pub mult: Vec<i32>,
}

/// An int8 model, field by field (FORMAT.md "Body").
#[derive(Clone, Debug)]
pub struct Model {
    pub state_dim: usize,
    pub inputs: Vec<u8>,
    pub norm: Vec<(f32, f32)>,
    pub range: Vec<(f32, f32)>,
    pub quant: Vec<(f32, f32)>,
    pub logit_scale: f32,
    pub layers: Vec<Layer>,
    pub threshold: f32,
    pub threshold_int: i32,
    pub bound: f32,
    pub env: String,
    pub state_names: Vec<String>,
    pub seed: u64,
    /// Fields 16–18: `float_iou`, `quant_iou`, `agreement`.
    pub figures: [f32; 3],
    /// Fields 19–22 (format v4): the conservative-verdict record.
    pub verdict: Verdict,
}

/// FORMAT.md fields 19–22: how the verdict was made conservative. `members` is written as a varint of
/// any width (the format's type is u16, so a value ≥ 2^16 must be refused as undecodable).
#[derive(Clone, Copy, Debug)]
pub struct Verdict {
    pub members: u64,
    pub calibration: f32,
    pub held_out_feasible: f32,
    pub spread: f32,
}

impl Verdict {
    /// A plain model: no ensemble, nothing measured.
    pub const PLAIN: Verdict = Verdict {
        members: 0,
        calibration: f32::NAN,
        held_out_feasible: f32::NAN,
        spread: f32::NAN,
    };

    /// FORMAT.md's validation of fields 19–22, written from its table: `members ≤ 1024`; `members = 0`
    /// requires fields 20–22 NaN; `calibration ∈ (0, 1]` or NaN; the two ratios in `[0, 1]` or NaN.
    pub fn valid(&self) -> bool {
        let unknown = |x: f32| x.is_nan();
        let in_unit = |x: f32| unknown(x) || (0.0..=1.0).contains(&x);
        let cal = unknown(self.calibration) || (self.calibration > 0.0 && self.calibration <= 1.0);
        let plain_ok = self.members > 0
            || (unknown(self.calibration)
                && unknown(self.held_out_feasible)
                && unknown(self.spread));
        self.members <= 1024
            && plain_ok
            && cal
            && in_unit(self.held_out_feasible)
            && in_unit(self.spread)
    }

    /// The body bytes of fields 19–22.
    pub fn bytes(&self) -> Vec<u8> {
        let mut b = Vec::new();
        varint(&mut b, self.members);
        for x in [self.calibration, self.held_out_feasible, self.spread] {
            b.extend_from_slice(&x.to_le_bytes());
        }
        b
    }
}

/// FORMAT.md fields 16–18: each ratio in `[0, 1]` or NaN.
pub fn figure_valid(x: f32) -> bool {
    x.is_nan() || (0.0..=1.0).contains(&x)
}

/// A random verdict record: valid (plain, or an ensemble with figures in range or unknown) most of the
/// time, otherwise one of the invalid kinds FORMAT.md names.
pub fn random_verdict(g: &mut Rng) -> Verdict {
    let ratio = |g: &mut Rng| match below(g, 5) {
        0 => f32::NAN,
        1 => pick(g, &[0.0, 1.0, -0.0]),
        _ => g.uniform(0.0, 1.0),
    };
    let members = match below(g, 3) {
        0 => 0,
        1 => pick(g, &[1, 2, 5, 1023, 1024]),
        _ => 1 + below(g, 1024),
    };
    if members == 0 {
        return Verdict::PLAIN;
    }
    let calibration = match below(g, 5) {
        0 => f32::NAN,
        1 => 1.0,
        _ => g.uniform(f32::MIN_POSITIVE, 1.0),
    };
    Verdict {
        members,
        calibration,
        held_out_feasible: ratio(g),
        spread: ratio(g),
    }
}

/// A random *invalid* verdict record (one field out of range, or figures on a plain record).
pub fn random_invalid_verdict(g: &mut Rng) -> Verdict {
    let bad_unit = |g: &mut Rng| {
        pick(
            g,
            &[
                f32::INFINITY,
                f32::NEG_INFINITY,
                -f32::MIN_POSITIVE,
                -1e-45,
                1.0 + f32::EPSILON,
                2.0,
                -0.5,
                f32::MAX,
            ],
        )
    };
    let mut v = random_verdict(g);
    if v.members == 0 {
        v.members = 1 + below(g, 1024);
    }
    match below(g, 6) {
        0 => v.members = pick(g, &[1025, 4096, 65535, 65536, 1 << 32, u64::MAX]),
        1 => {
            v.members = 0;
            match below(g, 3) {
                0 => v.calibration = g.uniform(0.01, 1.0),
                1 => v.held_out_feasible = g.uniform(0.0, 1.0),
                _ => v.spread = pick(g, &[0.0, 1.0]),
            }
        }
        2 => v.calibration = pick(g, &[0.0, -0.0, f32::INFINITY, 1.0 + f32::EPSILON, -1.0]),
        3 => v.held_out_feasible = bad_unit(g),
        4 => v.spread = bad_unit(g),
        _ => v.calibration = bad_unit(g),
    }
    assert!(!v.valid(), "{v:?}");
    v
}

fn varint(out: &mut Vec<u8>, mut v: u64) {
    loop {
        let b = (v & 0x7F) as u8;
        v >>= 7;
        if v == 0 {
            out.push(b);
            return;
        }
        out.push(b | 0x80);
    }
}

fn bytes(out: &mut Vec<u8>, b: &[u8]) {
    varint(out, b.len() as u64);
    out.extend_from_slice(b);
}

/// FORMAT.md "Layer" (v5): a layer's byte string behind the `pad` of zeros that puts its first byte at
/// a file offset that is a multiple of 4 (the body starts at offset 10).
fn aligned(out: &mut Vec<u8>, b: &[u8]) {
    let mut len = Vec::new();
    varint(&mut len, b.len() as u64);
    let pad = (4 - (10 + out.len() + 1 + len.len()) % 4) % 4;
    bytes(out, &vec![0; pad]);
    bytes(out, b);
}

fn f32s(out: &mut Vec<u8>, v: impl IntoIterator<Item = f32>) {
    let b: Vec<u8> = v.into_iter().flat_map(f32::to_le_bytes).collect();
    bytes(out, &b);
}

/// The header, body and CRC of FORMAT.md "Frame".
pub fn frame(body: &[u8]) -> Vec<u8> {
    let mut v = b"PUCL".to_vec();
    v.extend_from_slice(&5u16.to_le_bytes());
    v.extend_from_slice(&(body.len() as u32).to_le_bytes());
    v.extend_from_slice(body);
    let crc = pucl_core::format::crc32(&v);
    v.extend_from_slice(&crc.to_le_bytes());
    v
}

/// FORMAT.md's `λ = ln(d/(1−d))`: `d` widened to f64, one f64 division, `libm::log`.
pub fn lambda(d: f32) -> f64 {
    let d = d as f64;
    libm::log(d / (1.0 - d))
}

/// FORMAT.md's `T`: the smallest integer `t` with `t·ℓ > λ` (exact f64 products), clamped to
/// `[−2^23, 2^23]`; found by bisection (no division, unlike the crate).
pub fn threshold_int(d: f32, ls: f32) -> i32 {
    let (l, s) = (lambda(d), ls as f64);
    let (mut lo, mut hi) = (-(1i64 << 23) - 1, (1i64 << 23) + 1); // lo·s ≤ l < hi·s, or clamped
    if (lo as f64) * s > l {
        return -(1 << 23);
    }
    if (hi as f64) * s <= l {
        return 1 << 23;
    }
    while hi - lo > 1 {
        let mid = (lo + hi) / 2;
        if (mid as f64) * s > l {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    hi.clamp(-(1 << 23), 1 << 23) as i32
}

/// FORMAT.md's input map `(a, b)` from `mean`, `scale` and the calibrated range, or `None` when the
/// format calls it invalid.
pub fn input_map(mean: f32, scale: f32, lo: f32, hi: f32) -> Option<(f32, f32)> {
    let u0 = ((lo - mean) * scale) as f64;
    let u1 = ((hi - mean) * scale) as f64;
    if !(u0.is_finite() && u1.is_finite()) {
        return None;
    }
    let (l, h) = (u0.min(u1), u0.max(u1));
    let (c, half) = (0.5 * (l + h), 0.5 * (h - l));
    let step = if half > 0.0 {
        half / 1022.0
    } else {
        1.0 / 1022.0
    };
    let a = (scale as f64 / step) as f32;
    let b = ((-(mean as f64) * scale as f64 - c) / step + 1024.5) as f32;
    (a.is_finite() && b.is_finite() && a != 0.0 && (scale / a).is_finite()).then_some((a, b))
}

impl Model {
    /// The `.pucl` file of this model (FORMAT.md "Body", int8 layers as words and records).
    pub fn file(&self) -> Vec<u8> {
        let mut b = vec![0u8]; // kind int8
        varint(&mut b, self.state_dim as u64);
        bytes(&mut b, &self.inputs);
        f32s(&mut b, self.norm.iter().flat_map(|&(m, s)| [m, s]));
        f32s(&mut b, self.range.iter().flat_map(|&(l, h)| [l, h]));
        f32s(&mut b, self.quant.iter().flat_map(|&(a, c)| [a, c]));
        b.extend_from_slice(&self.logit_scale.to_le_bytes());
        varint(&mut b, self.layers.len() as u64);
        let mut in_dim = self.inputs.len();
        for (k, l) in self.layers.iter().enumerate() {
            let last = k + 1 == self.layers.len();
            varint(&mut b, l.out_dim as u64);
            match l.slope {
                None => varint(&mut b, 0),
                Some(s) => {
                    varint(&mut b, 1);
                    b.extend_from_slice(&s.to_le_bytes());
                }
            }
            if last {
                let w: Vec<u8> = l.w[0].iter().map(|&w| w as i8 as u8).collect();
                aligned(&mut b, &w);
                aligned(&mut b, &l.bias[0].to_le_bytes());
                b.push(0);
            } else {
                let groups = l.out_dim.div_ceil(4);
                let n2 = in_dim.next_multiple_of(2);
                let w = |o: usize, i: usize| {
                    if o < l.out_dim && i < in_dim {
                        l.w[o][i]
                    } else {
                        0
                    }
                };
                let word = |c: usize, d: usize, i: usize| w(c, i).wrapping_add(w(d, i) << 24);
                let mut words = Vec::new();
                for g in 0..groups {
                    for i in (0..n2).step_by(2) {
                        for (ii, pair) in [(i, 0), (i, 2), (i + 1, 0), (i + 1, 2)] {
                            let c = 4 * g + pair;
                            words.extend_from_slice(&word(c, c + 1, ii).to_le_bytes());
                        }
                    }
                }
                aligned(&mut b, &words);
                let bias = |o: usize| i64::from(if o < l.out_dim { l.bias[o] } else { 0 });
                let mult = |o: usize| if o < l.out_dim { l.mult[o] } else { 0 };
                let mut recs = Vec::new();
                for g in 0..groups {
                    for p in 0..2 {
                        let c = 4 * g + 2 * p;
                        let init = (bias(c) + (1 << 23)) + (bias(c + 1) << 24);
                        recs.extend_from_slice(&init.to_le_bytes());
                    }
                    for k in 0..4 {
                        recs.extend_from_slice(&mult(4 * g + k).to_le_bytes());
                    }
                }
                aligned(&mut b, &recs);
                b.push(32);
            }
            in_dim = l.out_dim;
        }
        b.extend_from_slice(&self.threshold.to_le_bytes());
        varint(
            &mut b,
            ((self.threshold_int << 1) ^ (self.threshold_int >> 31)) as u32 as u64,
        );
        b.extend_from_slice(&self.bound.to_le_bytes());
        bytes(&mut b, self.env.as_bytes());
        varint(&mut b, self.state_names.len() as u64);
        for n in &self.state_names {
            bytes(&mut b, n.as_bytes());
        }
        varint(&mut b, self.seed);
        for x in self.figures {
            b.extend_from_slice(&x.to_le_bytes());
        }
        b.extend_from_slice(&self.verdict.bytes());
        frame(&b)
    }

    /// FORMAT.md "Evaluation", int8 steps 1–3: the output accumulator `A` for a finite state.
    pub fn accumulator(&self, state: &[f32]) -> i64 {
        let mut q: Vec<i64> = self
            .inputs
            .iter()
            .zip(&self.quant)
            .map(|(&i, &(a, b))| {
                let t = state[i as usize] * a + b; // f32: one rounded product, one rounded sum
                let t = if t.is_nan() {
                    0
                } else {
                    (t.trunc() as i64).clamp(0, 2047)
                };
                t - 1024
            })
            .collect();
        let n = self.layers.len();
        for l in &self.layers[..n - 1] {
            let sigma = match l.slope {
                None => (1i64 << 31) - 1,
                Some(s) => ((s as f64 * 2147483648.0).round() as i64).min((1 << 31) - 1),
            };
            q = (0..l.out_dim)
                .map(|o| {
                    let acc: i64 = l.bias[o] as i64
                        + l.w[o]
                            .iter()
                            .zip(&q)
                            .map(|(&w, &x)| w as i64 * x)
                            .sum::<i64>();
                    let floor_div = |p: i64| p.div_euclid(1 << 32);
                    let mut t = floor_div(acc * l.mult[o] as i64 + (1 << 31));
                    if acc < 0 {
                        t = floor_div(2 * t * sigma + (1 << 31));
                    }
                    t.clamp(-1024, 1023)
                })
                .collect();
        }
        let out = &self.layers[n - 1];
        out.bias[0] as i64
            + out.w[0]
                .iter()
                .zip(&q)
                .map(|(&w, &x)| w as i64 * x)
                .sum::<i64>()
    }

    /// The format's verdict: feasible iff `A·ℓ > λ` (exact in f64: |A| < 2^23, ℓ has 24 bits).
    pub fn feasible(&self, state: &[f32]) -> bool {
        (self.accumulator(state) as f64) * (self.logit_scale as f64) > lambda(self.threshold)
    }
}

fn pick<T: Copy>(g: &mut Rng, v: &[T]) -> T {
    v[(g.next_u64() % v.len() as u64) as usize]
}

fn below(g: &mut Rng, n: u64) -> u64 {
    g.next_u64() % n
}

/// A random valid int8 model: small dimensions, weights within the lane limit, random multipliers
/// (often saturating, so the clamps are exercised), logit scales from subnormal to large, thresholds
/// from 1e-30 to 1 − 2^-24 and the exact integer threshold.
pub fn random_model(g: &mut Rng) -> Model {
    random_model_of(g, None)
}

/// [`random_model`] with `n_in` inputs and hidden layers of the widths `hidden` (e.g. the point
/// robots' two of sixteen channels, which the kernel evaluates with every length fixed).
#[allow(dead_code)] // not every test binary that includes this module uses it
pub fn random_model_shaped(g: &mut Rng, n_in: usize, hidden: &[usize]) -> Model {
    random_model_of(g, Some((n_in, hidden)))
}

/// A random valid model, of a random shape or of `shape = (n_in, hidden widths)` (the random stream
/// of `None` is the one `random_model` always drew).
fn random_model_of(g: &mut Rng, shape: Option<(usize, &[usize])>) -> Model {
    let state_dim = 1 + below(g, 5) as usize;
    let n_in = match shape {
        Some((n, _)) => n,
        None => 1 + below(g, 4) as usize,
    };
    let inputs: Vec<u8> = (0..n_in)
        .map(|_| below(g, state_dim as u64) as u8)
        .collect();
    let (mut norm, mut range, mut quant) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..n_in {
        loop {
            let mean = g.uniform(-3.0, 3.0);
            let scale = 10f32.powf(g.uniform(-2.0, 1.5)) * pick(g, &[1.0, -1.0]);
            let a = g.uniform(-10.0, 10.0);
            let b = if below(g, 8) == 0 {
                a
            } else {
                a + g.uniform(0.0, 15.0)
            };
            if let Some(ab) = input_map(mean, scale, a, b) {
                norm.push((mean, scale));
                range.push((a, b));
                quant.push(ab);
                break;
            }
        }
    }
    let logit_scale = match below(g, 6) {
        0 => 10f32.powf(g.uniform(-44.0, -36.0)), // subnormal and tiny: λ/ℓ overflows f32
        1 => 10f32.powf(g.uniform(-8.0, -5.0)),   // |T| in the millions
        _ => 10f32.powf(g.uniform(-4.0, 0.5)),
    };
    let threshold = match below(g, 5) {
        0 => 0.5 + g.uniform(-1e-3, 1e-3),
        1 => 10f32.powf(g.uniform(-30.0, -1.0)),
        2 => 1.0 - 10f32.powf(g.uniform(-7.0, -1.0)),
        _ => g.uniform(0.01, 0.99),
    };
    let threshold = threshold.clamp(f32::MIN_POSITIVE, 1.0 - f32::EPSILON / 2.0);
    let n_layers = match shape {
        Some((_, hidden)) => hidden.len() + 1,
        None => 1 + below(g, 3) as usize,
    };
    let mut layers = Vec::new();
    let mut in_dim = n_in;
    for k in 0..n_layers {
        let last = k + 1 == n_layers;
        let out_dim = match (last, shape) {
            (true, _) => 1,
            (false, Some((_, hidden))) => hidden[k],
            (false, None) => 1 + below(g, 8) as usize,
        };
        let slope = if last {
            None
        } else {
            match below(g, 4) {
                0 => None,
                1 => Some(0.0),
                2 => Some(1.0),
                _ => Some(g.uniform(0.0, 1.0)),
            }
        };
        let wmax = pick(g, &[1i64, 8, 127]);
        let w: Vec<Vec<i32>> = (0..out_dim)
            .map(|_| {
                (0..in_dim)
                    .map(|_| (below(g, 2 * wmax as u64 + 1) as i64 - wmax) as i32)
                    .collect()
            })
            .collect();
        let bias: Vec<i32> = w
            .iter()
            .map(|row| {
                let room =
                    (1i64 << 23) - 1 - 1024 * row.iter().map(|w| w.abs() as i64).sum::<i64>();
                let span = room.min(pick(g, &[100i64, 100_000, 1 << 23]));
                (below(g, 2 * span as u64 + 1) as i64 - span) as i32
            })
            .collect();
        let mult: Vec<i32> = (0..out_dim)
            .map(|_| match below(g, 3) {
                0 => (g.next_u64() & 0x7FFF_FFFF) as i32,
                1 => (g.next_u64() % (1 << 22)) as i32,
                _ => (g.next_u64() % (1 << 26)) as i32,
            })
            .collect();
        layers.push(Layer {
            out_dim,
            slope,
            w,
            bias,
            mult: if last { vec![] } else { mult },
        });
        in_dim = out_dim;
    }
    let mut m = Model {
        state_dim,
        inputs,
        norm,
        range,
        quant,
        logit_scale,
        layers,
        threshold,
        threshold_int: threshold_int(threshold, logit_scale),
        bound: 0.0,
        env: "random".into(),
        state_names: vec![],
        seed: g.next_u64(),
        figures: [0; 3].map(|_| match below(g, 3) {
            0 => f32::NAN,
            _ => g.uniform(0.0, 1.0),
        }),
        verdict: random_verdict(g),
    };
    m.bound = (1e-6 * (1.0 + lambda(threshold).abs()) * 1.01) as f32 + g.uniform(0.0, 1.0);
    m
}

/// A random state for `m`: inside the calibrated box, outside it, or at its edges.
pub fn random_state(g: &mut Rng, m: &Model) -> Vec<f32> {
    let mut s: Vec<f32> = (0..m.state_dim).map(|_| g.uniform(-20.0, 20.0)).collect();
    for (&i, &(lo, hi)) in m.inputs.iter().zip(&m.range) {
        s[i as usize] = match below(g, 4) {
            0 => pick(g, &[lo, hi]),
            1 => g.uniform(-1e4, 1e4),
            _ => lo + (hi - lo) * g.uniform(0.0, 1.0),
        };
    }
    s
}
