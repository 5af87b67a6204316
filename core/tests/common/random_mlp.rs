//! Deterministic pseudo-random float MLPs for tests and benchmarks (owned buffers + a spec view).
#![allow(dead_code)]

use pucl_core::{Activation, FloatLayer, FloatModelSpec, WeightLayout};

/// SplitMix64: a tiny deterministic generator.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
        let u = (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
        lo + (hi - lo) * u
    }
}

/// A float MLP `state_dim → widths… → 1` reading all state entries, normalised by `1 / half_width`.
pub struct RandomMlp {
    pub state_dim: usize,
    pub inputs: Vec<usize>,
    pub mean: Vec<f32>,
    pub scale: Vec<f32>,
    pub weights: Vec<Vec<f32>>,
    pub biases: Vec<Vec<f32>>,
    pub dims: Vec<(usize, usize)>,
    pub activations: Vec<Activation>,
    pub layout: WeightLayout,
    pub threshold: f32,
    /// States are drawn from [-half_width, half_width]^state_dim.
    pub half_width: f32,
}

impl RandomMlp {
    /// He-style uniform weights, small biases, LeakyReLU(slope) hidden layers.
    pub fn new(seed: u64, state_dim: usize, widths: &[usize], slope: f32, threshold: f32) -> Self {
        let mut rng = Rng(seed);
        let half_width = 10.0;
        let mut dims = Vec::new();
        let mut n = state_dim;
        for &w in widths.iter().chain(std::iter::once(&1)) {
            dims.push((n, w));
            n = w;
        }
        let mut weights = Vec::new();
        let mut biases = Vec::new();
        let mut activations = Vec::new();
        for (k, &(i, o)) in dims.iter().enumerate() {
            let a = (6.0 / i as f32).sqrt();
            weights.push((0..i * o).map(|_| rng.uniform(-a, a)).collect());
            biases.push((0..o).map(|_| rng.uniform(-0.5, 0.5)).collect());
            activations.push(if k + 1 == dims.len() {
                Activation::Identity
            } else {
                Activation::LeakyRelu { slope }
            });
        }
        let layout = if seed.is_multiple_of(2) {
            WeightLayout::OutIn
        } else {
            WeightLayout::InOut
        };
        RandomMlp {
            state_dim,
            inputs: (0..state_dim).collect(),
            mean: (0..state_dim).map(|_| rng.uniform(-1.0, 1.0)).collect(),
            scale: vec![1.0 / half_width; state_dim],
            weights,
            biases,
            dims,
            activations,
            layout,
            threshold,
            half_width,
        }
    }

    pub fn layers(&self) -> Vec<FloatLayer<'_>> {
        self.dims
            .iter()
            .enumerate()
            .map(|(k, &(i, o))| FloatLayer {
                in_dim: i,
                out_dim: o,
                weights: &self.weights[k],
                layout: self.layout,
                bias: &self.biases[k],
                activation: self.activations[k],
            })
            .collect()
    }

    pub fn spec<'a>(&'a self, layers: &'a [FloatLayer<'a>]) -> FloatModelSpec<'a> {
        FloatModelSpec {
            state_dim: self.state_dim,
            inputs: &self.inputs,
            mean: &self.mean,
            scale: &self.scale,
            layers,
            threshold: self.threshold,
        }
    }

    /// Calibration states: the corners of the box plus `n` random states inside it.
    pub fn calibration(&self, seed: u64, n: usize) -> Vec<Vec<f32>> {
        let mut rng = Rng(seed);
        let h = self.half_width;
        let mut v: Vec<Vec<f32>> = vec![vec![-h; self.state_dim], vec![h; self.state_dim]];
        v.extend((0..n).map(|_| (0..self.state_dim).map(|_| rng.uniform(-h, h)).collect()));
        v
    }

    /// Encodes (int8, f32) files.
    pub fn encode(&self, calibration: &[Vec<f32>]) -> (Vec<u8>, Vec<u8>) {
        let layers = self.layers();
        let spec = self.spec(&layers);
        let meta = pucl_core::Metadata::new("random", &[], 1);
        let mut a = vec![0u8; pucl_core::encoded_len_bound(&spec, &meta)];
        let mut b = a.clone();
        let n = pucl_core::encode_int8(&spec, calibration, &meta, &mut a).expect("int8 encodes");
        let m = pucl_core::encode_f32(&spec, &meta, &mut b).expect("f32 encodes");
        a.truncate(n);
        b.truncate(m);
        (a, b)
    }
}
